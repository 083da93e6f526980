import numpy as np
import pytest
from absl.testing import absltest
from dm_env import specs, test_utils
from planner import plan_episode

from snn_arm import suite
from snn_arm.suite import navigate, reach

# --- dm_env conformance ----------------------------------------------------------------

def _conformance_case(domain, task):
    kwargs = {"random": 0}
    if domain == "navigate":
        kwargs["max_steps"] = 15  # so the random sequence reaches LAST by the cut-off at the latest

    class Case(test_utils.EnvironmentTestMixin):
        def make_object_under_test(self):
            return suite.load(domain, task, task_kwargs=kwargs)

        def make_action_sequence(self):
            rng = np.random.default_rng(1)
            for _ in range(40):
                yield rng.integers(0, 2, size=self.environment.action_spec().shape).astype(np.int8)

    name = f"Conformance_{domain}_{task}"
    return type(name, (Case, absltest.TestCase), {})


# One TestCase class per task, bound to its own name only (a loop variable left behind would be
# collected a second time).
globals().update({case.__name__: case for case in (_conformance_case(d, t) for d, t in suite.ALL_TASKS)})


ARM_TASKS = [(d, t) for d, t in suite.ALL_TASKS if d in ("reach", "navigate")]  # dm_control's own: test_control


@pytest.mark.parametrize("domain, task", ARM_TASKS)
def test_every_arm_task_reaches_last_with_valid_specs(domain, task):
    kwargs = {"random": 0, **({"max_steps": 15} if domain == "navigate" else {})}
    env = suite.load(domain, task, task_kwargs=kwargs)
    assert env.action_spec() == specs.BoundedArray((20,), np.int8, 0, 1)
    state_spec = env.observation_spec()["state"]
    assert isinstance(state_spec, specs.DiscreteArray) or (
        state_spec.dtype == np.int8 and state_spec.minimum == 0 and state_spec.maximum == 1)
    step = env.reset()
    rng = np.random.default_rng(0)
    n = 0
    while not step.last():
        step = env.step(rng.integers(0, 2, 20).astype(np.int8))
        n += 1
        assert isinstance(step.reward, float) and np.asarray(step.reward).dtype == np.float64
    assert step.last() and n <= 15


# --- reach ---------------------------------------------------------------------------

def _bits(joint_indices):
    """Action bits that make joint i take VALUES[joint_indices[i]]."""
    idx = np.asarray(joint_indices)
    return np.stack([idx // 2, idx % 2], axis=1).reshape(-1).astype(np.int8)


def _optimal_action(env, state):
    # All joints 2*pi (= straight) reaches (+R, 0); base at pi flips it to (-R, 0).
    idx = np.full(env.physics.model.nu, 3)
    if env.task.target_of(state)[0] < 0:
        idx[0] = 1
    return _bits(idx)


@pytest.mark.parametrize("task", [t for d, t in suite.ALL_TASKS if d == "reach"])
def test_reach_rewards(task, fk):
    env = suite.load("reach", task, task_kwargs={"random": 3})
    rng = np.random.default_rng(0)
    seen_targets = set()
    for _ in range(12):
        step = env.reset()
        state = step.observation["state"]
        target = env.task.target_of(state)
        seen_targets.add(target[0])
        step = env.step(_optimal_action(env, state))
        assert step.last() and step.discount == 0.0
        assert abs(step.reward) < 1e-3
        # A wrong action earns minus the distance of its (kinematic) end point to the target.
        env.reset()
        idx = rng.integers(0, 4, 10)
        step = env.step(_bits(idx))
        expected = -np.linalg.norm(fk(np.array(reach.VALUES)[idx]) - env.task.target)
        assert step.reward == pytest.approx(expected, abs=1e-3)
    assert seen_targets == ({10.0} if "constant" in task else {10.0, -10.0})


@pytest.mark.parametrize("task, rule", [
    ("complex_bit", lambda b: b[0]), ("complex_or", lambda b: b[0] | b[1]), ("complex_xor", lambda b: b[0] ^ b[1]),
    ("complex_parity", lambda b: b[0] ^ b[1] ^ b[2]),
])
def test_complex_targets_follow_the_rule(task, rule):
    env = suite.load("reach", task, task_kwargs={"random": 0})
    for _ in range(30):
        bits = env.reset().observation["state"]
        assert bits.dtype == np.int8 and bits.shape == (20,)
        assert env.task.target[0] == (-10.0 if rule(bits) else 10.0)


def test_reach_scales_with_the_arm():
    env = suite.load("reach", "constant", task_kwargs={"n_links": 4, "link_length": 0.5})
    env.reset()
    step = env.step(_bits([3, 3, 3, 3]))
    assert env.task.target.tolist() == [2.0, 0.0] and abs(step.reward) < 1e-3


# --- navigate ------------------------------------------------------------------------

def _base_turn(n_links, sign=1):
    bits = np.zeros((n_links, 2), np.int8)
    bits[0] = (1, 0) if sign > 0 else (0, 1)
    return bits.reshape(-1)


def test_navigate_reward_is_the_drop_in_distance():
    env = suite.load("navigate", "default")
    step = env.reset()
    assert env.task.distance_to_target() == 13
    d_prev = env.task.distance_to_target()
    for _ in range(8):
        step = env.step(_base_turn(10))
        cell = env.physics.cell(env.task.grid)
        assert step.observation["state"] == env.task.grid.index(cell)
        assert step.reward == d_prev - env.task.distances[cell]
        d_prev = env.task.distances[cell]


def test_wall_touched_between_two_decisions_ends_the_episode():
    # 30 links: one base step moves the EE ~1.9 cells, across the one-cell wall above it.
    n = 30
    rows = ["." * 61, "." * 61, "T" + "." * 29 + "B" + "." * 30, "." * 61]
    open_map = "\n".join(rows)
    rows[1] = "." * 60 + "#"
    walled_map = "\n".join(rows)
    # Without the wall the same decision ends in a free cell beyond it: a check at
    # decisions only would never see the wall...
    env = suite.load("navigate", "default", task_kwargs={"n_links": n, "grid": open_map})
    env.reset()
    step = env.step(_base_turn(n))
    assert not step.last() and env.physics.cell(env.task.grid) == (0, 60)
    # ...but the touch on the way is seen, and ends the episode.
    env = suite.load("navigate", "default", task_kwargs={"n_links": n, "grid": walled_map})
    env.reset()
    step = env.step(_base_turn(n))
    assert step.last() and step.reward == -10.0 and step.discount == 0.0
    assert env.task.hit_wall


def test_leaving_the_map_ends_the_episode():
    env = suite.load("navigate", "default", task_kwargs={"n_links": 2, "grid": ".....\nT.B..\n.....\n"})
    step = env.reset()
    for _k in range(30):
        step = env.step(_base_turn(2))
        if step.last():
            break
    assert step.last() and step.reward == -10.0 and step.discount == 0.0
    assert env.physics.end_effector_position()[1] > 1.5  # above the map's top edge
    assert env.task.grid.cell_of(env.physics.end_effector_position()) is None


def test_cut_off_after_max_steps():
    env = suite.load("navigate", "default", task_kwargs={"max_steps": 7})
    step = env.reset()
    still = np.zeros(20, np.int8)
    for _k in range(7):
        assert not step.last()
        step = env.step(still)
    assert step.last() and step.discount == 1.0 and step.reward == 0.0


def test_default_cut_off_is_1000_steps():
    env = suite.load("navigate", "default")
    step = env.reset()
    n = 0
    while not step.last():
        step = env.step(np.zeros(20, np.int8))
        n += 1
    assert n == 1000 and step.discount == 1.0


def test_joint_targets_are_limited():
    env = suite.load("navigate", "default")
    env.reset()
    bend_back = np.tile([0, 1], 10).astype(np.int8)  # every joint -pi/50
    for _ in range(5):
        step = env.step(bend_back)
    q = step.observation["joint_angles"]
    assert q[0] == pytest.approx(-5 * navigate.DELTA_Q, abs=0.02)  # the base is free
    assert np.all(q[1:] > -1e-3)  # joints 2..n stop at 0


def test_joint_targets_clip_without_wind_up_at_both_limits():
    """Pushed past a limit, a joint's target stays at the limit: one step back moves it at once."""
    rows = [["."] * 25 for _ in range(25)]  # open, larger than the arm's reach: no episode ends here
    rows[12][12], rows[0][0] = "B", "T"
    env = suite.load("navigate", "default", task_kwargs={"grid": "\n".join(map("".join, rows)), "max_steps": 200})
    env.reset()
    up, down, still = np.array([1, 0], np.int8), np.array([0, 1], np.int8), np.array([0, 0], np.int8)

    def joint2(bits, steps):
        action = np.concatenate([still, bits, np.tile(still, 8)])
        for _ in range(steps):
            env.step(action)
        return env.physics.data.ctrl[1]

    assert joint2(down, 5) == 0.0                                          # lower limit 0 from the start
    assert joint2(up, 1) == pytest.approx(navigate.DELTA_Q)                # no wind-up below 0
    assert joint2(up, 60) == pytest.approx(np.pi)                          # 61 steps up: clipped at pi
    assert joint2(down, 1) == pytest.approx(np.pi - navigate.DELTA_Q)      # no wind-up above pi


def test_reach_joint_angles_have_the_documented_sign():
    """Bits 00 on the base joint (the rest 11: straight) is +pi/2: the arm points along +y. The
    reward is mirror-symmetric, so only the angles and the end effector tell the sign."""
    env = suite.load("reach", "constant")
    env.reset()
    action = np.ones(20, np.int8)
    action[:2] = 0
    step = env.step(action)
    assert step.observation["joint_angles"][0] == pytest.approx(np.pi / 2, abs=1e-4)
    assert step.observation["end_effector"] == pytest.approx([0.0, 10.0], abs=1e-3)
    action[:2] = [1, 0]  # 3 pi/2, applied as -pi/2: the arm points along -y
    step = env.step(action) if not step.last() else (env.reset(), env.step(action))[1]
    assert step.observation["joint_angles"][0] == pytest.approx(-np.pi / 2, abs=1e-4)
    assert step.observation["end_effector"] == pytest.approx([0.0, -10.0], abs=1e-3)


@pytest.mark.parametrize("distance, hit", [(0.0, True), (0.4, True), (0.6, False), (1.0, False)])
def test_a_reach_hit_is_within_half_a_link(distance, hit):
    """Whatever the pose, the task counts a hit when the end effector is less than half a link from
    the target (here: a 2-link arm's base turned so that the tip is ``distance`` from (2, 0))."""
    env = suite.load("reach", "constant", task_kwargs={"n_links": 2, "link_length": 1.0})
    env.reset()
    angle = 2 * np.arcsin(distance / 4)  # a chord of the reach circle, radius 2
    with env.physics.reset_context():
        env.physics.data.qpos[:] = [angle, 0.0]
    assert np.linalg.norm(env.physics.end_effector_position() - [2.0, 0.0]) == pytest.approx(distance, abs=1e-9)
    assert env.task.target_hit(env.physics) is hit


def test_navigate_resets_its_flags_every_episode():
    """After an episode that ends on a wall, the next starts clean: no wall flag, no target, the
    start cell's distance, and its first reward is the drop in distance (not the -10)."""
    env = suite.load("navigate", "default", task_kwargs={"random": 0})
    env.reset()
    straight_up = np.tile([1, 0], 10).astype(np.int8)
    step = env.step(straight_up)
    while not step.last():
        step = env.step(straight_up)
    assert env.task.hit_wall and step.reward == -10.0
    start = env.reset()
    assert not env.task.hit_wall and not env.task.target_hit()
    assert env.task.distance_to_target() == env.task.distances[env.task.grid.cell_of(
        start.observation["end_effector"])]
    step = env.step(np.zeros(20, np.int8))  # stand still: distance unchanged
    assert step.reward == 0.0 and not env.task.hit_wall


@pytest.mark.parametrize("task", ["default", "maze"])
def test_maps_are_solvable_by_a_scripted_planner(task):
    env = suite.load("navigate", task)
    steps = plan_episode(env)
    assert steps[-1].last() and steps[-1].discount == 0.0
    assert not env.task.hit_wall and all(s.reward != -10.0 for s in steps[1:])
    assert env.physics.cell(env.task.grid) == env.task.grid.target
    assert sum(s.reward for s in steps[1:]) == env.task.distances[env.task.grid.start]


@pytest.mark.parametrize("task", ["default", "maze"])
def test_sparse_reward_is_paid_only_at_the_target(task):
    # Rewards are docs/tasks.md's literals (+10 at the target, -10 at a wall, else 0), not the module's constants.
    # The planner is deterministic: the same decisions as with the distance reward, other rewards.
    dense = plan_episode(suite.load("navigate", task))
    env = suite.load("navigate", f"{task}_sparse")
    sparse = plan_episode(env)
    assert [s.observation["state"] for s in sparse] == [s.observation["state"] for s in dense]
    assert [s.reward for s in sparse[1:]] == [0.0] * (len(sparse) - 2) + [10.0]
    assert sparse[-1].last() and sparse[-1].discount == 0.0 and env.task.target_hit()


def test_sparse_reward_at_a_wall_and_outside_the_map():
    walled = "\n".join(["." * 61, "." * 60 + "#", "T" + "." * 29 + "B" + "." * 30, "." * 61])
    env = suite.load("navigate", "default", task_kwargs={"n_links": 30, "grid": walled, "reward": "sparse"})
    env.reset()
    step = env.step(_base_turn(30))
    assert step.last() and step.reward == -10.0 and env.task.hit_wall
    env = suite.load("navigate", "default_sparse", task_kwargs={"n_links": 2, "grid": ".....\nT.B..\n.....\n"})
    env.reset()
    steps = [env.step(_base_turn(2))]
    while not steps[-1].last() and len(steps) < 30:
        steps.append(env.step(_base_turn(2)))
    assert env.task.grid.cell_of(env.physics.end_effector_position()) is None  # it left the map
    assert [s.reward for s in steps] == [0.0] * (len(steps) - 1) + [-10.0]
    with pytest.raises(ValueError, match="reward must be one of 'distance', 'sparse', got 'dense'"):
        suite.load("navigate", "maze", task_kwargs={"reward": "dense"})


def test_arm_collision_mode_ends_on_any_link():
    # Turning the base swings links 1-2 into the wall above them; the EE passes beside it.
    grid = "T....##..\n....B....\n.........\n"
    env = suite.load("navigate", "default", task_kwargs={"n_links": 4, "grid": grid, "collision": "arm"})
    env.reset()
    steps = [env.step(_base_turn(4)) for _ in range(3)]
    assert steps[-1].last() and steps[-1].reward == -10.0
    assert env.task.grid.cell_of(env.physics.end_effector_position()) == (0, 8)  # a free cell
    env = suite.load("navigate", "default", task_kwargs={"n_links": 4, "grid": grid})
    env.reset()
    steps = [env.step(_base_turn(4)) for _ in range(3)]
    assert not any(s.last() for s in steps)


# --- determinism ---------------------------------------------------------------------

def _rollout(domain, task, seed, episodes=10):
    env = suite.load(domain, task, task_kwargs={"random": seed})
    rng = np.random.default_rng(123)
    out = []
    for _ in range(episodes):
        step = env.reset()
        out.append(np.array(step.observation["state"]).tolist())
        while not step.last() and len(out) < 400:
            step = env.step(rng.integers(0, 2, 20).astype(np.int8))
            out.append((np.array(step.observation["state"]).tolist(), step.reward,
                        step.observation["end_effector"].tolist()))
    return out


@pytest.mark.parametrize("domain, task", [("reach", "binary"), ("reach", "complex_xor"), ("navigate", "default")])
def test_same_seed_same_episodes(domain, task):
    assert _rollout(domain, task, 5) == _rollout(domain, task, 5)


def test_seed_controls_the_state_distribution():
    assert _rollout("reach", "complex_xor", 5) != _rollout("reach", "complex_xor", 6)


# --- errors --------------------------------------------------------------------------

@pytest.mark.parametrize("args, kwargs, error, message", [
    (("swim", "constant"), {}, ValueError, "unknown domain 'swim'; valid domains: reach, navigate"),
    (("reach", "far"), {}, ValueError, "unknown task 'far' in domain 'reach'; valid tasks: constant, binary"),
    (("reach", "constant"), {"task_kwargs": {"grid": "T"}}, ValueError,
     "unknown task_kwargs key 'grid' for reach/constant; valid keys: random, n_links, link_length"),
    (("navigate", "default"), {"task_kwargs": {"collision": "links"}}, ValueError, "collision must be one of"),
    (("navigate", "default"), {"task_kwargs": {"n_links": 0}}, ValueError, "n_links must be an integer from 1 to 100"),
    (("reach", "binary"), {"task_kwargs": {"link_length": -1}}, ValueError, "link_length must be a number from 0.01"),
    (("navigate", "maze"), {"task_kwargs": {"grid": "..\n.B\n"}}, ValueError, "no target"),
    (("navigate", "default"), {"task_kwargs": {"max_steps": 0}}, ValueError, "max_steps: must be >= 1"),
    (("reach", "complex_or"), {"task_kwargs": {"n_state_bits": 1}}, ValueError, "n_state_bits must be an integer >= 2"),
    (("reach", "complex_parity"), {"task_kwargs": {"n_state_bits": 2}}, ValueError,
     "n_state_bits must be an integer >= 3 for complex_parity"),
    (("reach", "constant"), {"environment_kwargs": {"fps": 3}}, ValueError, "unknown environment_kwargs key 'fps'"),
])
def test_bad_arguments_name_the_valid_choices(args, kwargs, error, message):
    with pytest.raises(error, match=message):
        suite.load(*args, **kwargs)


@pytest.mark.parametrize("domain, task", [("reach", "constant"), ("navigate", "default")])
@pytest.mark.parametrize("action, message", [
    (np.zeros(19, np.int8), r"shape \(20,\)"),
    (np.zeros((2, 10), np.int8), r"shape \(20,\)"),
    (np.full(20, 2, np.int8), "must be 0 or 1, got"),
    (np.full(20, 0.5), "must be 0 or 1, got"),
    (-np.ones(20, np.int8), "must be 0 or 1, got"),
])
def test_invalid_actions_raise(domain, task, action, message):
    env = suite.load(domain, task)
    env.reset()
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_float_bits_are_accepted():
    env = suite.load("reach", "constant")
    env.reset()
    assert abs(env.step(np.ones(20)).reward) < 1e-3


def test_bad_maps_through_load():
    with pytest.raises(ValueError, match="cannot be reached"):
        suite.load("navigate", "default", task_kwargs={"grid": "T#......\n##......\n....B...\n", "n_links": 3})
    with pytest.raises(ValueError, match="start cell .* is inside a wall"):
        suite.load("navigate", "default", task_kwargs={"grid": "T.......\n........\n....B..#\n", "n_links": 3})


def test_wall_on_the_last_step_still_has_discount_zero():
    grid = "T....##..\n....B....\n.........\n"  # links 1-2 swing into the wall above them
    env = suite.load("navigate", "default", task_kwargs={"n_links": 4, "grid": grid, "collision": "arm",
                                                         "max_steps": 3})
    env.reset()
    steps = [env.step(_base_turn(4)) for _ in range(3)]
    assert steps[-1].last() and steps[-1].reward == -10.0 and steps[-1].discount == 0.0


def test_max_steps_counts_decisions_whatever_the_substeps():
    for n_sub_steps in (5, 40):
        env = suite.load("navigate", "default", task_kwargs={"max_steps": 6},
                         environment_kwargs={"n_sub_steps": n_sub_steps})
        step, n = env.reset(), 0
        while not step.last():
            step, n = env.step(np.zeros(20, np.int8)), n + 1
        assert n == 6 and step.discount == 1.0
