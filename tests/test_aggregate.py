"""The leaderboard across tasks: families, the normalised score, the random policy's measured means and
the rliable aggregates, each checked against a computation of its own (by hand, numpy, an enumeration)."""

import json
import math
import pathlib

import numpy as np
import pytest

from snn_arm import aggregate, cli, leaderboard, stats, suite
from snn_arm.learners import plugins

ROOT = pathlib.Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "renders" / "random_policy.json"


# --- families --------------------------------------------------------------------------

def test_every_learner_has_its_family_and_an_unknown_one_is_other():
    assert [plugins.family(n) for n in ("vf_local", "vf_global", "vf_global_explore", "vf_global_novelty", "reinforce",
                                        "actor_critic", "reinforce_mc")] == ["SNN rules"] * 7
    assert plugins.family("cma_es") == "black box"
    assert [plugins.family(n) for n in ("ppo", "a2c")] == ["deep RL"] * 2
    assert plugins.family("one_plus_one_es") == plugins.family(plugins.EXTERNAL) == "plug-in / external"
    # every learner snn-arm itself declares is in a family of its own kind, none left to "other"
    own = [e.name for e in plugins.entries().values() if e.package == plugins.HOME]
    assert own and all(plugins.family(name) != plugins.OTHER for name in own), own


# --- targets and normalisation ---------------------------------------------------------

def test_the_normalised_score_is_0_at_the_random_mean_and_1_at_the_target():
    # final distance: random mean 10, target 0: 1 - d / 10
    assert aggregate.normalise([0.0, 5.0, 10.0, 12.0], 10.0, 0.0).tolist() == [1.0, 0.5, 0.0, -0.2]
    # return: random mean 200, target 1000: (600 - 200) / 800
    assert aggregate.normalise([600.0, 1000.0, 200.0], 200.0, 1000.0).tolist() == [0.5, 1.0, 0.0]
    with pytest.raises(ValueError, match="must differ from the target"):
        aggregate.normalise([1.0], 0.0, 0.0)


def test_every_task_has_a_stated_target_and_another_is_a_clear_error():
    for domain, task in suite.ALL_TASKS:
        value, why = aggregate.target(domain, task)
        assert math.isfinite(value) and why
    with pytest.raises(ValueError, match=r"^hopper/hop has no stated target for the normalised score: add one to "
                                         r"snn_arm\.aggregate\.TARGETS"):
        aggregate.target("hopper", "hop")
    sections = {(("hopper", "hop", "[]"), 10): []}
    with pytest.raises(ValueError, match="hopper/hop has no stated target"):
        aggregate.summarise(sections, {})


@pytest.mark.parametrize("domain", ["cartpole", "pendulum"])
def test_a_dm_control_target_is_its_return_at_reward_1_in_every_control_step(domain):
    """Target 1000 = dm_control's reward bound (1 per control step) times the episode's control steps."""
    env = suite.load(domain, "swingup", task_kwargs={"random": 0, "repeat": 5})
    from snn_arm import runner
    episode = runner.play_episode(env, lambda observation: np.zeros(env.action_spec().shape, np.int8))
    assert episode["steps"] * 5 == aggregate.target(domain, "swingup")[0] == 1000


# --- the random policy -----------------------------------------------------------------

def reach_expectation(n_links: int, target_x: float) -> tuple[float, float]:
    """Mean and std of the distance to (target_x, 0) over every pose of quarter-turn joints, each pose equally
    likely (what fair action bits give): enumerated on the lattice, the end effector as a sum of unit links."""
    dist = {(0, 0, 0): 1.0}  # (absolute direction in quarter turns, x, y) -> probability
    for _ in range(n_links):
        new: dict = {}
        for (d, x, y), p in dist.items():
            for q in range(4):
                nd = (d + q) % 4
                dx, dy = ((1, 0), (0, 1), (-1, 0), (0, -1))[nd]
                new[(nd, x + dx, y + dy)] = new.get((nd, x + dx, y + dy), 0.0) + p / 4
        dist = new
    d = {k: math.hypot(x - target_x, y) for k, (_, x, y) in zip(dist, dist)}
    mean = sum(p * d[k] for k, p in dist.items())
    return mean, math.sqrt(sum(p * d[k] ** 2 for k, p in dist.items()) - mean ** 2)


def test_the_random_policy_s_measured_mean_is_the_enumerated_one_on_a_small_arm():
    m = aggregate.measure_random("reach", "binary", {"n_links": 3})
    mean, std = reach_expectation(3, 3.0)  # by symmetry the same for the target (-3, 0)
    assert m["mean"] == pytest.approx(mean, abs=4 * std / math.sqrt(m["episodes"]))
    assert m["std"] == pytest.approx(std, rel=0.1)
    assert m["standard_error"] <= aggregate.PRECISION * mean  # measured until its zero is known to 0.01
    assert aggregate.measure_random("reach", "binary", {"n_links": 3}) == m  # seeded: measured again, the same


def test_the_committed_random_means_cover_the_committed_board_and_agree_with_the_enumeration():
    randoms = aggregate.read_random(COMMITTED)
    on_board = leaderboard.board_tasks(ROOT / "tasks/sweeps", ROOT / "renders/sweeps",
                                       reports_dir=ROOT / cli.REPORT_DIR)  # the sweeps' tasks and the report's
    assert {aggregate.task_key(*t) for t in on_board} <= set(randoms)
    mean, _ = reach_expectation(10, 10.0)
    for key, e in randoms.items():
        assert e["metric"] == suite.score(e["domain"])
        if e["domain"] == "reach" and e["task_kwargs"] == {}:  # every reach task: 10 links, targets (+-10, 0)
            assert e["mean"] == pytest.approx(mean, abs=4 * e["standard_error"]), key
    assert json.loads(COMMITTED.read_text())["command"].startswith("snn-arm random-policy ")


def test_a_damaged_random_policy_file_is_named_in_one_line(tmp_path):
    path = tmp_path / "random.json"
    entry = {"domain": "reach", "task": "constant", "task_kwargs": {}, "metric": "final_distance", "mean": 1.0,
             "standard_error": 0.1, "episodes": 100}
    path.write_text(json.dumps({"tasks": [entry]}))
    assert aggregate.read_random(path)[("reach", "constant", "[]")]["mean"] == 1.0
    path.write_text(json.dumps({"tasks": [{**entry, "standard_error": None}]}))  # what the page prints: checked
    with pytest.raises(ValueError, match=r"random.json: tasks\[0\]: must hold domain, task, task_kwargs, metric"):
        aggregate.read_random(path)
    assert aggregate.read_random(tmp_path / "none.json") == {}  # not measured yet: no task has a mean


# --- the rliable aggregates against computations of their own ---------------------------

def hand_iqm(x):
    v = np.sort(np.ravel(x))
    cut = int(0.25 * v.size)  # scipy's trim_mean: int(0.25 n) values off each end
    return v[cut:v.size - cut].mean()


def hand_gap(x):
    return np.mean(1.0 - np.minimum(x, 1.0))


def hand_bootstrap(x, statistic, reps=10_000, seed=123):
    """An own stratified bootstrap: in each task, its runs resampled with replacement; percentile interval."""
    rng = np.random.default_rng(seed)
    n, t = x.shape
    values = [statistic(x[rng.integers(0, n, (n, t)), np.arange(t)]) for _ in range(reps)]
    return np.quantile(values, [0.025, 0.975])


def test_iqm_and_optimality_gap_with_their_intervals_match_a_computation_of_their_own():
    x = np.random.default_rng(5).normal(0.6, 0.3, (12, 3))  # 12 runs x 3 tasks, some above 1 and below 0
    a = stats.aggregate_ci(x, resamples=10_000)
    assert a["IQM"][0] == pytest.approx(hand_iqm(x), abs=1e-12)
    assert a["optimality gap"][0] == pytest.approx(hand_gap(x), abs=1e-12)
    # Two bootstraps of 10,000 resamples: their bounds agree to a few hundredths of the interval's width
    # (the Monte Carlo error of a 2.5 % quantile of 10,000 draws is ~0.7 % of the width); 5 % allowed.
    for name, statistic in (("IQM", hand_iqm), ("optimality gap", hand_gap)):
        low, high = hand_bootstrap(x, statistic)
        width = high - low
        assert a[name][1] == pytest.approx(low, abs=0.05 * width)
        assert a[name][2] == pytest.approx(high, abs=0.05 * width)
    assert stats.aggregate_ci(x, resamples=10_000) == a  # seeded: the same numbers again


def test_the_bootstrap_s_iqm_is_rliable_s_to_the_bit():
    """The bootstrap's own IQM (scipy's arithmetic without its dispatch) on sizes whose quartiles cut between
    runs and on them: the very numbers of rliable's ``aggregate_iqm``."""
    from rliable import metrics

    rng = np.random.default_rng(3)
    for shape in ((1, 1), (3, 1), (7, 3), (30, 1), (30, 8), (10, 13)):
        x = rng.normal(0.5, 0.4, shape)
        assert stats._iqm(x) == metrics.aggregate_iqm(x), shape


def test_the_global_numpy_generator_is_left_as_it_was():
    np.random.seed(7)
    expected = np.random.random()
    np.random.seed(7)
    stats.aggregate_ci(np.ones((3, 2)), resamples=10)
    assert np.random.random() == expected


def test_probability_of_improvement_and_profile_match_counting_by_hand():
    rng = np.random.default_rng(2)
    x, y = rng.normal(0.6, 0.2, (8, 2)), rng.normal(0.5, 0.2, (5, 2))  # other numbers of runs, same 2 tasks
    y[0, 0] = x[0, 0]  # a tie counts half
    by_task = [np.mean([(a > b) + 0.5 * (a == b) for a in x[:, t] for b in y[:, t]]) for t in range(2)]
    p, low, high = stats.improvement_ci(x, y, resamples=500)
    assert p == pytest.approx(np.mean(by_task), abs=1e-12) and low < p < high
    taus = np.array([0.0, 0.5, 0.7])
    profile, low, high = stats.performance_profile(x, taus, resamples=200)
    assert profile.tolist() == [np.mean(x > tau) for tau in taus]
    assert (low <= profile).all() and (profile <= high).all()
    with pytest.raises(ValueError, match="X has 2 tasks and Y 1: need the same tasks"):
        stats.improvement_ci(x, y[:, :1])


def test_the_bootstrap_s_fast_statistics_are_rliable_s_own():
    """Inside the bootstrap loop the probability of improvement and the score distribution are counted for all
    tasks at once; on resampled-like data with ties they give rliable's numbers."""
    from rliable import library, metrics
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, y = rng.integers(0, 5, (7, 3)) / 4, rng.integers(0, 5, (4, 3)) / 4  # many ties
        assert stats._improvement(x, y)[0] == pytest.approx(metrics.probability_of_improvement(x, y), abs=1e-12)
        assert stats._improvement(x, x)[0] == 0.5
        taus = np.linspace(0, 1, 9)
        assert stats._score_distribution(x, taus).tolist() == library.score_distributions(x, taus).tolist()


def replicated(tasks):
    """Tasks of other numbers of runs as one (runs x tasks) matrix in which every task weighs the same: each task's
    runs repeated up to the least common multiple of the numbers of runs."""
    n = math.lcm(*(len(t) for t in tasks))
    return np.stack([np.repeat(t, n // len(t)) for t in tasks], axis=1)


def hand_stratified_bootstrap(tasks, statistic, reps=10_000, seed=321):
    """An own bootstrap: each task's runs resampled among themselves, as many as it has; percentile interval."""
    rng = np.random.default_rng(seed)
    values = [statistic(replicated([t[rng.integers(0, len(t), len(t))] for t in tasks])) for _ in range(reps)]
    return np.quantile(values, [0.025, 0.975])


def test_tasks_with_other_numbers_of_runs_weigh_alike_and_keep_all_their_runs():
    """2, 3 and 4 runs: every run of a task weighs 1 / (3 x its runs); replicated to 12 runs each, the matrix's
    36 scores are cut 9 off each end exactly, so its plain IQM is the weighted one."""
    rng = np.random.default_rng(8)
    tasks = [rng.normal(0.6, 0.3, n) for n in (2, 3, 4)]
    a = stats.aggregate_ci(tasks, resamples=10_000)
    assert a["IQM"][0] == pytest.approx(hand_iqm(replicated(tasks)), abs=1e-12)
    assert a["optimality gap"][0] == pytest.approx(hand_gap(replicated(tasks)), abs=1e-12)
    assert a["IQM"][0] != pytest.approx(hand_iqm(np.concatenate(tasks)[:, None]), abs=1e-3)  # not pooled alike
    for name, statistic in (("IQM", hand_iqm), ("optimality gap", hand_gap)):
        low, high = hand_stratified_bootstrap(tasks, statistic)
        width = high - low
        assert a[name][1] == pytest.approx(low, abs=0.05 * width), name
        assert a[name][2] == pytest.approx(high, abs=0.05 * width), name
    x = rng.normal(0.5, 0.3, (6, 3))  # as many runs on every task, given per task: rliable's own, the same numbers
    assert stats.aggregate_ci(list(x.T)) == stats.aggregate_ci(x)


def test_improvement_and_profile_of_tasks_with_other_numbers_of_runs_are_per_task_then_averaged():
    rng = np.random.default_rng(4)
    xs, ys = [rng.normal(0.6, 0.2, n) for n in (3, 7)], [rng.normal(0.5, 0.2, n) for n in (5, 2)]
    ys[1][0] = xs[1][0]  # a tie counts half
    by_task = [np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y]) for x, y in zip(xs, ys)]
    p, low, high = stats.improvement_ci(xs, ys, resamples=500)
    assert p == pytest.approx(np.mean(by_task), abs=1e-12) and low <= p <= high
    taus = np.array([0.0, 0.5, 0.7])
    profile, low, high = stats.performance_profile(xs, taus, resamples=200)
    assert profile.tolist() == pytest.approx([np.mean([np.mean(x > tau) for x in xs]) for tau in taus])
    assert (low <= profile + 1e-12).all() and (profile <= high + 1e-12).all()
    with pytest.raises(ValueError, match="X has 2 tasks and Y 1: need the same tasks"):
        stats.improvement_ci(xs, ys[:1])


# --- the page ---------------------------------------------------------------------------

def config(folder, method, learner, values):
    n = len(values)
    return {"stage": "confirm", "method": method, "learner": learner, "folder": folder, "seed": 1, "runs": n,
            "episodes": 100, "params": {}, "setting": {}, "status": "done", "mean": sum(values) / n, "per_run": {
                "final_distance": values, "return": [-v for v in values], "hit_rate": [0.0] * n,
                "final_greedy_hit_rate": [0.0] * n, "first_greedy_hit": [None] * n, "wall_time": [1.0] * n}}


def board(tmp_path, tasks):
    """Sweeps (one per task) of given final distances per method, the random means of a file written here."""
    (tmp_path / "sweeps").mkdir()
    randoms = []
    for task, (random_mean, methods) in tasks.items():
        configurations = [config(f"confirm/{learner}/spec", name, learner, values)
                          for name, (learner, values) in methods.items()]
        summary = {"sweep": {"name": task, "metric": "final_distance", "spec": {"domain": "reach", "task": task,
                                                                               "task_kwargs": {}}},
                   "status": "finished", "configurations": configurations,
                   "methods": {name: {"tuned": False, "spec": f"confirm/{learner}/spec", "best": None}
                               for name, (learner, _) in methods.items()}}
        (tmp_path / "sweeps" / f"{task}.toml").write_text("")
        (tmp_path / "res" / task).mkdir(parents=True)
        (tmp_path / "res" / task / "sweep.json").write_text(json.dumps(summary))
        randoms.append({"domain": "reach", "task": task, "task_kwargs": {}, "metric": "final_distance",
                        "mean": random_mean, "standard_error": 0.01, "episodes": 100})
    (tmp_path / "random.json").write_text(json.dumps({"tasks": randoms}))
    return leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "out" / "lb.md",
                             random_file=tmp_path / "random.json").read_text()


def test_the_aggregate_table_is_the_hand_computed_one(tmp_path):
    """Two tasks (random means 10 and 8); per task the SNN family's best method; CMA-ES alone in its family."""
    constant = {"VF global": ("vf_global", [1.0, 2.0, 0.0, 3.0]), "VF local": ("vf_local", [5.0, 6.0, 4.0, 5.0]),
                "CMA-ES": ("cma_es", [7.0, 8.0, 6.0, 9.0])}
    binary = {"VF global": ("vf_global", [6.0, 7.0, 5.0, 6.0]), "VF local": ("vf_local", [2.0, 4.0, 1.0, 2.0]),
              "CMA-ES": ("cma_es", [4.0, 4.0, 8.0, 2.0])}
    text = board(tmp_path, {"constant": (10.0, constant), "binary": (8.0, binary)})
    # (runs x tasks), the tasks in the board's order (binary, then constant: sweeps sort by name)
    snn = np.array([[1 - d / 8 for d in binary["VF local"][1]], [1 - d / 10 for d in constant["VF global"][1]]]).T
    cma = np.array([[1 - d / 8 for d in binary["CMA-ES"][1]], [1 - d / 10 for d in constant["CMA-ES"][1]]]).T
    for family, x, members in (("SNN rules", snn, "VF global; VF local"), ("black box", cma, "CMA-ES")):
        a = stats.aggregate_ci(x)
        assert a["IQM"][0] == pytest.approx(hand_iqm(x), abs=1e-12)
        assert (f"| {family} | {members} | 2 x 4 | {stats.fmt_ci(*a['IQM'], digits=2)} | "
                f"{stats.fmt_ci(*a['optimality gap'], digits=2)} |") in text
        iqm_cell, gap_cell = text.split(f"| {family} | {members} | 2 x 4 | ")[1].split("\n")[0].split(" | ")[:2]
        assert iqm_cell.startswith(f"{hand_iqm(x):.2f} [") and gap_cell.startswith(f"{hand_gap(x):.2f} [")
    vf_global = np.array([[1 - d / 8 for d in binary["VF global"][1]],
                          [1 - d / 10 for d in constant["VF global"][1]]]).T
    assert f"| VF global | SNN rules | 2 x 4 | {hand_iqm(vf_global):.2f} [" in text
    by_task = [np.mean([(a > b) + 0.5 * (a == b) for a in snn[:, t] for b in cma[:, t]]) for t in range(2)]
    assert f"- P(SNN rules > black box) = {np.mean(by_task):.2f} [" in text
    assert "| reach/constant, 100 episodes | final distance | 10.000 ± 0.010 (100) | 0 |" in text
    assert "| constant | SNN rules |" in text and "| binary | black box |" in text  # per-task rows: the family
    assert (tmp_path / "out" / "lb_aggregate.png").stat().st_size > 0


def test_a_task_without_a_random_mean_is_left_out_and_named(tmp_path):
    text = board(tmp_path, {"constant": (10.0, {"VF global": ("vf_global", [1.0, 2.0])}),
                            "binary": (8.0, {"VF global": ("vf_global", [4.0, 2.0, 3.0])})})
    both = replicated([1 - np.array([4.0, 2.0, 3.0]) / 8, 1 - np.array([1.0, 2.0]) / 10])  # every run, tasks alike
    assert f"| VF global | SNN rules | 2 x 2-3 | {hand_iqm(both):.2f} [" in text
    data = json.loads((tmp_path / "random.json").read_text())
    (tmp_path / "random.json").write_text(json.dumps({"tasks": data["tasks"][:1]}))  # constant's only
    text = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "out2" / "lb.md",
                             random_file=tmp_path / "random.json").read_text()
    assert ("Not in the aggregate: reach/binary, 100 episodes (no random-policy mean measured: `snn-arm "
            "random-policy` with the leaderboard's inputs measures it)") in text
    assert "| VF global | SNN rules | 1 x 2 |" in text
    (tmp_path / "random.json").write_text(json.dumps({"tasks": []}))
    text = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "out3" / "lb.md",
                             random_file=tmp_path / "random.json").read_text()
    assert "No task of the board has a random-policy mean in" in text and "| VF global | SNN rules | " not in text
