"""dm_control's cart-pole and pendulum through the wrapper: bins follow their edges, bits give the
stated force levels, and physics, reward, time limit and initial states are dm_control's own."""

import numpy as np
import pytest
from dm_control import suite as dm_suite
from dm_env import specs

from snn_arm import network as net
from snn_arm import suite
from snn_arm.suite import control

CONTROL_TASKS = [(d, t) for d, t in suite.ALL_TASKS if d in control.SUITES]


def test_the_three_tasks_are_registered():
    assert CONTROL_TASKS == [("cartpole", "balance"), ("cartpole", "swingup"), ("pendulum", "swingup")]


def test_bins_follow_the_edges():
    # One dimension with inner edges -1, 0, 1: bins (-inf, -1), [-1, 0), [0, 1), [1, inf).
    env = suite.load("pendulum", "swingup", task_kwargs={
        "edges": {"orientation": [[0.0], [-0.5, 0.5]], "velocity": [[-1.0, 0.0, 1.0]]}})
    bins = env.task.bins
    for value, expected in ((-5.0, 0), (-1.0, 1), (-0.3, 1), (0.0, 2), (0.99, 2), (1.0, 3), (40.0, 3)):
        assert bins({"orientation": [0.0, 0.0], "velocity": [value]})["velocity[0]"] == expected
    assert bins({"orientation": [-0.1, 0.7], "velocity": [0.0]}) == {
        "orientation[0]": 0, "orientation[1]": 2, "velocity[0]": 2}


def test_each_dimension_is_a_population_and_groups_add_their_combinations():
    env = suite.load("cartpole", "swingup", task_kwargs={"groups": [["position[1]", "velocity[1]"]]})
    network = net.Network.from_env(env)
    sizes = [len(e) + 1 for entry in control.EDGES["cartpole"].values() for e in entry]
    assert [p.size for p in network.state_populations] == sizes + [sizes[1] * sizes[4]]
    assert [p.name for p in network.state_populations][-1] == "position[1]xvelocity[1]"
    observation = env.reset().observation
    # The group's neuron: bin of position[1] times the bins of velocity[1], plus its bin.
    assert observation["position[1]xvelocity[1]"] == observation["position[1]"] * sizes[4] + observation["velocity[1]"]
    pairs = suite.load("pendulum", "swingup", task_kwargs={"groups": "pairs"})
    assert len(net.Network.from_env(pairs).state_populations) == 3 + 3


@pytest.mark.parametrize("domain, task", CONTROL_TASKS)
def test_bits_give_force_levels_across_the_range(domain, task):
    env = suite.load(domain, task, task_kwargs={"random": 0})
    assert env.action_spec() == specs.BoundedArray((4,), np.int8, 0, 1)
    env.reset()
    # ctrlrange [-1, 1]: force = -1 + 2 * (number of ones) / 4, whichever bits they are.
    for bits, force in (([0, 0, 0, 0], -1.0), ([1, 0, 0, 0], -0.5), ([0, 1, 1, 0], 0.0), ([1, 0, 0, 1], 0.0),
                        ([1, 1, 0, 1], 0.5), ([1, 1, 1, 1], 1.0)):
        env.step(np.array(bits, np.int8))
        assert env.physics.data.ctrl.tolist() == [force]
    with pytest.raises(ValueError, match=r"action must be 4 bits \(0 or 1\), got \[2, 0, 0, 0\]"):
        env.step(np.array([2, 0, 0, 0], np.int8))


def test_n_bits_sets_the_number_of_levels():
    env = suite.load("pendulum", "swingup", task_kwargs={"n_bits": 2})
    env.reset()
    levels = []
    for bits in ([0, 0], [0, 1], [1, 1]):
        env.step(np.array(bits, np.int8))
        levels.append(float(env.physics.data.ctrl[0]))
    assert levels == [-1.0, 0.0, 1.0]


@pytest.mark.parametrize("domain, task", CONTROL_TASKS)
def test_physics_reward_and_time_limit_are_dm_controls(domain, task):
    ours = suite.load(domain, task, task_kwargs={"random": 3})
    theirs = dm_suite.load(domain, task, task_kwargs={"random": 3})
    rng = np.random.default_rng(0)
    for _ in range(2):  # two episodes: the initial states come from the same seeded sequence
        a, b = ours.reset(), theirs.reset()
        n = 0
        while not b.last():
            bits = rng.integers(0, 2, 4).astype(np.int8)
            a, b = ours.step(bits), theirs.step(np.array([-1 + 2 * bits.sum() / 4]))
            assert a.reward == b.reward and a.discount == b.discount and a.last() == b.last()
            for key, value in b.observation.items():
                assert np.array_equal(a.observation[key], value)
            n += 1
        assert a.last() and n == 1000  # dm_control's time limit: 10 s / 0.01 s, 20 s / 0.02 s


@pytest.mark.parametrize("repeat, decisions", [(4, 250), (3, 334)])  # 1000 control steps: 333 x 3 + 1
def test_repeat_holds_a_decision_and_sums_dm_controls_rewards(repeat, decisions):
    ours = suite.load("cartpole", "swingup", task_kwargs={"random": 1, "repeat": repeat})
    theirs = dm_suite.load("cartpole", "swingup", task_kwargs={"random": 1})
    ours.reset(), theirs.reset()
    rng = np.random.default_rng(2)
    n, total, expected = 0, 0.0, 0.0
    while True:
        bits = rng.integers(0, 2, 4).astype(np.int8)
        step = ours.step(bits)
        held = []
        while len(held) < repeat and not (held and held[-1].last()):
            held.append(theirs.step(np.array([-1 + 2 * bits.sum() / 4])))
        assert step.reward == pytest.approx(sum(s.reward for s in held), abs=1e-12)
        # The decision's observation and end are those of its last control step.
        assert step.step_type == held[-1].step_type and step.discount == held[-1].discount
        assert np.array_equal(step.observation["position"], held[-1].observation["position"])
        assert np.array_equal(step.observation["velocity"], held[-1].observation["velocity"])
        n, total, expected = n + 1, total + step.reward, expected + sum(s.reward for s in held)
        if step.last():
            break
    assert n == decisions and total == pytest.approx(expected)
    assert np.array_equal(ours.physics.data.qpos, theirs.physics.data.qpos)
    assert ours.step(bits).first()  # stepping a finished episode resets it, as dm_control does


def test_any_dm_control_task_with_one_actuator_works_through_the_wrapper():
    edges = {"orientations": [[0.0]] * 4, "velocity": [[-1.0, 1.0]] * 2}
    env = control.wrap("acrobot", "swingup", edges, random=0)
    network = net.Network.from_env(env)
    assert [p.size for p in network.state_populations] == [2, 2, 2, 2, 3, 3]
    step = env.reset()
    for _ in range(5):
        step = env.step(np.ones(4, np.int8))
    assert env.physics.data.ctrl.tolist() == [1.0] and isinstance(step.reward, float)
    with pytest.raises(ValueError, match=r"maps bits to one actuator; this task's action has shape \(2,\)"):
        control.wrap("reacher", "easy", {"position": [[0.0]] * 2, "to_target": [[0.0]] * 2,
                                         "velocity": [[0.0]] * 2})


@pytest.mark.parametrize("kwargs, message", [
    ({"edges": {"orientation": [[0.0], [0.0]]}}, "edges: missing for observation entry 'velocity'"),
    ({"edges": {"orientation": [[0.0]], "velocity": [[0.0]]}}, "edges.orientation: 2 dimensions need 2 lists"),
    ({"edges": {"orientation": [[0.0], [1.0, 0.0]], "velocity": [[0.0]]}},
     r"edges.orientation\[1\]: must be a non-empty list of increasing finite numbers"),
    ({"edges": {"orientation": [[0.0], [0.0]], "velocity": [[0.0]], "speed": [[0.0]]}},
     "edges: unknown observation entry 'speed'"),
    ({"n_bits": 0}, "n_bits must be an integer >= 1 and <= 200, got 0"),
    ({"repeat": 2.5}, "repeat must be an integer >= 1 and <= 1000, got 2.5"),
    ({"groups": "all"}, 'groups must be "pairs" or a list of lists of dimension names'),
    ({"groups": [["velocity[0]"]]}, r"groups\[0\]: must be a list of two or more different dimension names"),
    ({"groups": [["velocity[0]", "velocity[1]"]]}, r"groups\[0\]: unknown dimension 'velocity\[1\]'"),
    ({"colour": 1}, "unknown task_kwargs key 'colour' for pendulum/swingup"),
])
def test_bad_task_kwargs_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        suite.load("pendulum", "swingup", task_kwargs=kwargs)


def test_the_task_reports_distance_and_hit_from_the_last_reward():
    env = suite.load("pendulum", "swingup", task_kwargs={"random": 0})
    env.reset()
    step = env.step(np.zeros(4, np.int8))
    assert env.task.distance_to_target() == 1.0 - step.reward
    assert env.task.target_hit() == (step.reward == 1.0) and env.task.hit_wall is False


def test_render_plays_a_trained_network_on_the_bins_it_was_trained_on(tmp_path, capsys):
    from snn_arm import cli, runner
    from snn_arm import spec as spec_lib

    groups = [["orientation[0]", "orientation[1]", "velocity[0]"]]
    spec = spec_lib.parse_spec({"domain": "pendulum", "task": "swingup", "runs": 1, "episodes": 1,
                                "task_kwargs": {"groups": groups, "repeat": 4},
                                "methods": [{"name": "AC", "learner": "actor_critic", "gamma": 0.9}]}, name="tiny")
    runner.run_spec(spec, tmp_path / "tiny", workers=1, progress_bar=False)
    weights = tmp_path / "tiny" / "runs" / "ac" / "run_0.npz"
    video = tmp_path / "pendulum.gif"
    args = cli.build_parser().parse_args(["render", "pendulum", "swingup", "--weights", str(weights), "--out",
                                          str(video), "--fps", "5", "--size", "64x64"])
    assert args.func(args) == 0 and video.exists()
    out = capsys.readouterr().out
    assert "policy " + str(weights) + " (beta 1)" in out and "250 steps" in out  # 1000 control steps / repeat 4


def test_a_run_on_a_control_task_is_summarised_and_swept_by_its_return(tmp_path, capsys):
    from snn_arm import cli, sweep

    spec_file = tmp_path / "tiny.toml"
    # One greedy episode per evaluation (not what is tested; each episode is 1000 physics steps).
    spec_file.write_text('domain = "cartpole"\ntask = "balance"\nruns = 2\nepisodes = 2\neval_episodes = 1\n'
                         '[task_kwargs]\nrepeat = 8\n'
                         '[[methods]]\nname = "AC"\nlearner = "actor_critic"\ngamma = 0.9\n')
    out = tmp_path / "tiny"
    assert cli.main(["run", str(spec_file), "--out", str(out), "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    # The last episode's return of each run (2 episodes: the last 5 % is one), read back from the run files.
    returns = [float(np.load(out / "runs" / "ac" / f"run_{r}.npz")["return"][-1]) for r in range(2)]
    assert "return over the last 1 episodes" in printed
    line = next(line.split() for line in printed.splitlines() if line.split()[:1] == ["AC"])
    assert line[1:] == [f"{np.mean(returns):.3f}", "+-", f"{np.std(returns):.3f}"] and np.mean(returns) > 100
    (tmp_path / "s.toml").write_text('spec = "tiny.toml"\n[grid]\n"AC.alpha" = [0.01, 0.02]\n')
    assert sweep.load_sweep(tmp_path / "s.toml").metric == "return"
