"""`snn-arm bench` measures; here it runs at a tiny size and its table must hold sane numbers
(timings are never asserted: only that each measurement ran and printed a ratio). The tables made
from its output are checked against a hand-written bench.json."""

import json
import math
import re

import pytest

from snn_arm import bench, cli, readme

# Whole runs of each task family, a few episodes each (reach: 20 one-decision episodes; VF global's four runs
# step in lockstep, on one batch of arms).
TINY_RUNS = (("fig5_2_constant.toml", "VF global", 20, 4), ("fig5_2_constant.toml", "CMA-ES", 20, 1),
             ("fig5_12_navigate.toml", "VF global", 1, 1), ("beyond_cartpole.toml", "Actor-critic", 1, 1))


def test_bench_prints_every_measurement(capsys, tmp_path, monkeypatch):
    # Rendering at a tiny size too: 200 frames and 3 episodes at 480 x 480 were most of the test's time.
    render_rate = bench.render_rate
    monkeypatch.setattr(bench, "render_rate", lambda: render_rate(size=(64, 64), frames=20, episodes=1))
    timed, learner_cost = [], bench.learner_cost  # which learner each ratio's row is timed against

    def recording(domain, task, learner, params, **kwargs):
        timed.append((task, learner, params, kwargs.get("base")))
        return learner_cost(domain, task, learner, params, **kwargs)
    monkeypatch.setattr(bench, "learner_cost", recording)
    for name, value in (("RUNS", TINY_RUNS), ("DEEP_RUNS", ()), ("WORKERS", [(*TINY_RUNS[0][:3], 2)]),
                        ("RUN_REPEATS", 1), ("WORKERS_REPEATS", 1), ("PROFILED", (0,))):
        monkeypatch.setattr(bench, name, value)
    assert cli.main(["bench", "--decisions", "40", "--out", str(tmp_path / "bench.json")]) == 0
    out = capsys.readouterr().out
    settling = [float(e) for e in re.findall(r"worst joint error (\S+) rad", out)]
    assert len(settling) == 6 and settling[-1] < 1e-4 < settling[0]  # the servos settle within the window
    ratios = re.findall(r"^\s+(reach/constant|navigate/default)\s.* (\d+)%$", out, re.M)
    assert {task for task, _ in ratios} == {"reach/constant", "navigate/default"}
    assert all(0 < int(r) < 1000 for _, r in ratios)
    assert len(re.findall(r"^\s+\S+\s+(vf_global|reinforce|cma_es)\s", out, re.M)) >= 5
    assert re.search(r"a hidden-layer decision \(8 hidden populations\) costs \d+\.\d+ two-layer decisions", out)
    assert "Rendering" in out
    # --out keeps the rows the tables of docs/results.md and docs/experiments.md are generated from
    record = json.loads((tmp_path / "bench.json").read_text())
    assert [r["task"] for r in record["physics"]] == [r["task"] for r in record["vector"]] == \
        ["reach/constant", "navigate/default"]
    assert {"traces_over_one_step_default_sparse", "hidden_8_over_two_layer_complex_xor"} <= set(record["ratios"])
    assert len(record["learners"]) >= 10 and len(record["loadavg_before"]) == 3
    # each ratio of two learners is of the two timed in turns in one call (the same loop's CPU time drifts
    # between calls), the row's own and its base's
    rows = {(r["task"], r["label"]): r for r in record["learners"]}
    for key, row in (("hidden_8_over_two_layer_complex_xor", ("reach/complex_xor", "vf_global hidden 8")),
                     ("traces_over_one_step_default_sparse", ("navigate/default_sparse", "vf_global traces")),
                     ("traces_over_one_step_balance", ("cartpole/balance", "vf_global traces"))):
        r = rows[row]
        assert record["ratios"][key] == r["learner_us_per_decision"] / r["base_us_per_decision"]
    navigate, delayed = {"alpha": 0.001, "beta": 50.0}, {"gamma": 0.98, "lambda": 0.9}  # the bench's settings
    assert [t for t in timed if t[3] is not None] == [
        ("complex_xor", "vf_global", {"alpha": 0.005, "hidden": 8}, ("vf_global", {"alpha": 0.002})),
        ("default_sparse", "vf_global", {**navigate, **delayed}, ("vf_global", navigate)),
        ("balance", "vf_global", delayed, ("vf_global", {}))]
    # the whole runs: one row each, their physics steps counted from the runs' own envs
    runs = {(r["task"], r["method"]): r for r in record["runs"]}
    assert list(runs) == [("reach/constant", "VF global"), ("reach/constant", "CMA-ES"),
                          ("navigate/default", "VF global"), ("cartpole/balance", "Actor-critic")]
    assert all(math.isfinite(r[k]) and r[k] > 0 for r in record["runs"]
               for k in ("run_over_raw", "run_over_raw_cpu", "run_physics_steps_per_s", "raw_physics_steps_per_s"))
    # reach: 4 runs of 20 learning episodes of one decision (on the arms in lockstep), and the greedy evaluation
    # after the last (fig5_2's runs evaluate every 25000 / 100 episodes, one episode each, on their own envs),
    # each decision 0.2 s of 5 ms physics steps
    reach = runs["reach/constant", "VF global"]
    assert (reach["runs"], reach["eval_every"], reach["learning_decisions"], reach["decisions"]) == (4, 250, 80, 84)
    assert (reach["substeps_per_decision"], reach["physics_steps"]) == (40, 84 * 40)
    # cart-pole: dm_control's 10 s episodes of 10 ms steps, decisions of 4 of them: one learning episode
    # and its evaluation of two episodes
    cartpole = runs["cartpole/balance", "Actor-critic"]
    assert (cartpole["decisions"], cartpole["physics_steps"]) == (3 * 250, 3 * 1000)
    navigate = runs["navigate/default", "VF global"]
    assert 0 < navigate["learning_decisions"] < navigate["decisions"] and navigate["substeps_per_decision"] == 20
    assert navigate["physics_steps"] <= 20 * navigate["decisions"]  # a wall stops a decision early
    (workers,) = record["workers"]
    assert (workers["task"], workers["runs"]) == ("reach/constant", 2)
    assert math.isfinite(workers["speedup"]) and workers["speedup"] > 0
    # the two workers' CPU time is theirs (their processes'), not only the main process's polling
    assert workers["workers_2_cpu_seconds"] > 0.5 * workers["workers_1_cpu_seconds"] > 0
    (profile,) = record["profile"]
    assert profile["task"] == "reach/constant" and profile["parts"]["physics (MuJoCo)"] > 0
    assert sum(profile["parts"].values()) == pytest.approx(1.0)
    assert re.search(r"^\s+reach/constant\s+VF global\s+4\s+20\s+84\s.*>= 0.85$", out, re.M)
    assert re.search(r"^\s+cartpole/balance\s+Actor-critic\s+1\s+1\s+750\s.*\s-$", out, re.M)


def test_bench_refuses_a_folder_without_results(tmp_path, capsys):
    assert cli.main(["bench", "--decisions", "40", "--results", str(tmp_path)]) == 2
    assert "no */results.json in" in capsys.readouterr().err


def test_every_planted_bug_of_the_mutation_benchmark_still_matches_the_code():
    # benchmarks/mutants.py plants each bug by replacing a text that must occur exactly once; a text
    # the code no longer holds would make the benchmark stop before it counts anything
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "benchmarks" / "mutants.py"
    module_spec = importlib.util.spec_from_file_location("mutants", path)
    mutants = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(mutants)
    mutants.check(mutants.MUTANTS)  # SystemExit naming the first stale one
    assert len(mutants.MUTANTS) >= 30
    # the benchmark leaves this very test out of its suite runs (every planted bug fails it)
    this = test_every_planted_bug_of_the_mutation_benchmark_still_matches_the_code.__name__
    assert mutants.LIST_TEST == f"tests/{pathlib.Path(__file__).name}::{this}"


def test_a_whole_run_s_target_is_vf_global_s_at_gamma_0_and_the_others_on_the_arm_s_tasks_only():
    def row(task, learner, **params):
        return {"task": task, "learner": learner, "params": params}

    vf_global, other = bench.RUN_OVER_RAW
    assert bench.run_target(row("reach/constant", "vf_global", gamma=0.0)) == vf_global
    assert bench.run_target(row("navigate/default", "vf_global")) == vf_global
    assert bench.run_target(row("navigate/default_sparse", "vf_global", gamma=0.98)) == other  # traces
    assert bench.run_target(row("reach/constant", "cma_es")) == other
    assert bench.run_target(row("navigate/default_sparse", "actor_critic", gamma=0.98)) == other
    assert bench.run_target(row("cartpole/balance", "vf_global")) is None
    assert bench.run_target(row("reach/constant", "ppo")) is None


def test_a_bench_spec_is_one_method_of_a_committed_spec_evaluated_as_often_as_its_runs():
    spec = bench.bench_spec("tasks", "beyond_navigate_sparse.toml", "Actor-critic", 7)
    assert (spec.runs, spec.episodes, spec.eval_every, spec.eval_episodes) == (1, 7, 10, 1)
    assert [(m.name, m.learner, m.params["alpha_critic"]) for m in spec.methods] == [("Actor-critic", "actor_critic",
                                                                                      0.05)]
    with pytest.raises(ValueError, match="has no method 'Nope'; its methods: CMA-ES, REINFORCE, VF local, VF global"):
        bench.bench_spec("tasks", "fig5_2_constant.toml", "Nope", 7)
    # None: the spec's own runs and episodes (tasks/fig5_2_constant.toml: runs = 10, episodes = 25000), the
    # episodes scaled as --quick scales them
    own = bench.bench_spec("tasks", "fig5_2_constant.toml", "VF global", None, None)
    quick = bench.bench_spec("tasks", "fig5_2_constant.toml", "VF global", None, None, scale=0.1)
    assert (own.runs, own.episodes, quick.runs, quick.episodes) == (10, 25000, 10, 2500)
    assert bench.bench_spec("tasks", "fig5_2_constant.toml", "VF global", 20, 4, scale=0.1).episodes == 2


def test_bench_names_a_missing_spec_before_measuring_anything(tmp_path, capsys):
    assert cli.main(["bench", "--tasks", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"no spec file {tmp_path / 'fig5_2_constant.toml'}" in err


def _bench_folder(root, quick_time=None, suite_time=None):
    """A committed-files folder with a hand-written bench.json (and a report's thesis wall time of 12 min)."""
    runs = [("reach/constant", "VF global", "vf_global", {"gamma": 0.0}, 0.90),
            ("navigate/default", "VF global", "vf_global", {}, 0.68),
            ("navigate/default_sparse", "VF global, traces", "vf_global", {"gamma": 0.98}, 0.80),
            ("reach/constant", "CMA-ES", "cma_es", {}, 0.60),
            ("cartpole/balance", "VF global (gamma 0)", "vf_global", {}, 0.03),
            ("reach/constant", "PPO", "ppo", {"gamma": 0.99}, 0.05)]
    data = {"cores": 2, "loadavg_before": [1.0, 2.0, 3.0], "quick": False,
            "physics": [{"task": "reach/constant", "env_over_raw": 0.72},
                        {"task": "navigate/default", "env_over_raw": 0.849}],
            "vector": [{"task": "reach/constant", "batched_over_single": 1.87, "sync_over_direct": 0.95},
                       {"task": "navigate/default", "batched_over_single": 1.19, "sync_over_direct": 0.899}],
            "ratios": {"traces_over_one_step_default_sparse": 1.5, "hidden_8_over_two_layer_complex_xor": 2.5},
            "runs": [{"task": t, "method": m, "learner": learner, "params": params, "run_over_raw": ratio,
                      "run_over_raw_cpu": ratio + 0.01, "run_seconds": 2.0, "decisions": 4000, "runs": 1}
                     for t, m, learner, params, ratio in runs],
            "workers": [{"task": "reach/constant", "method": "VF global", "speedup": 1.71, "workers_1_cpu_seconds": 8.0,
                         "workers_2_cpu_seconds": 9.5}],
            "profile": [{"task": "reach/constant", "method": "VF global", "episodes": 3000,
                         "parts": {"physics (MuJoCo)": 0.6, "learner": 0.4}}]}
    (root / "renders/report/fig5_2_constant").mkdir(parents=True)
    (root / "renders/report/fig5_2_constant/results.json").write_text('{"wall_time": 720}')
    (root / "renders/bench.json").write_text(json.dumps(data))
    if quick_time is not None:
        (root / "renders/reproduce_quick_time.json").write_text(json.dumps(quick_time))
    if suite_time is not None:
        (root / "renders/suite_time.json").write_text(json.dumps(suite_time))


def test_the_targets_table_says_each_target_s_worst_row_met_or_missed_by_how_much(tmp_path):
    _bench_folder(tmp_path)
    # missed by (target - worst) / target: (0.85 - 0.68) / 0.85 = 20 %, (0.75 - 0.60) / 0.75 = 20 %,
    # (1.8 - 1.71) / 1.8 = 5 %, (1.7 - 1.19) / 1.7 = 30 %, (0.9 - 0.72) / 0.9 = 20 %, (0.9 - 0.899) / 0.9 = 0.1 %;
    # at most: (2.5 - 2) / 2 = 25 %, (12 - 9) / 9 = 33 %
    run = "a whole `snn-arm run`, one worker, against raw `mj_step` of as many physics steps"
    assert readme.bench_targets(tmp_path).splitlines() == [
        "`snn-arm bench --out renders/bench.json` on 2 cores (load average before: 1.0, 2.0, 3.0); each target's "
        "worst row ([every row](experiments.md#speed-snn-arm-bench)):", "",
        "| target | measured | verdict |", "|---|---|---|",
        f"| {run}, VF global, gamma 0, on reach and navigate: >= 0.85 | 0.68 (navigate/default, VF global) "
        "| missed by 20% |",
        f"| {run}, every other built-in learner, on reach and navigate: >= 0.75 | 0.60 (reach/constant, "
        "CMA-ES) | missed by 20% |",
        "| workers 2 against workers 1 on the same spec (wall time): >= 1.80x | 1.71x (reach/constant, VF global) "
        "| missed by 5% |",
        "| the batched vector env (N = 16) against one Gymnasium env: >= 1.70x | 1.19x (navigate/default) "
        "| missed by 30% |",
        "| a single `env.step` against raw `mj_step(n)`: >= 90% | 72% (reach/constant) | missed by 20% |",
        "| Gymnasium's SyncVectorEnv against calling the env directly: >= 90% | 90% (navigate/default) "
        "| missed by 0.1% |",
        "| a VF global decision with traces (gamma > 0) against one with gamma = 0: <= 2.00x | 1.50x "
        "(navigate/default_sparse, VF global) | met |",
        "| a hidden-layer decision (8 populations) against a two-layer one: <= 2.00x | 2.50x (reach/complex_xor, "
        "VF global) | missed by 25% |",
        "| `snn-arm reproduce`, the thesis's settings (the committed report's wall time, run while other work shared "
        "the machine): <= 9.0 min | 12.0 min (chapter 5) | missed by 33% |",
        "| `snn-arm reproduce --quick` against commit 883092d's (wall time, one sitting): >= 2.00x | not measured yet "
        "| - |",
        "| the README's test command in a fresh clone, install and tests (`python benchmarks/suite_time.py`): "
        "<= 3.0 min | not measured yet | - |"]


def test_the_long_table_judges_every_row_and_the_readme_counts_the_targets_met(tmp_path):
    _bench_folder(tmp_path, quick_time={"baseline": {"commit": "883092d", "seconds": 300.0},
                                        "this": {"commit": "abc1234", "seconds": 100.0}},
                  suite_time={"commit": "abc1234", "seconds": 300.0, "tests_seconds": 240.0,
                              "pytest_summary": "===== 800 passed in 240.00s (0:04:00) ====="})
    rows = readme.bench(tmp_path).splitlines()[4:]
    assert rows[:4] == [
        "| whole run / raw mj_step, VF global, gamma 0 | reach/constant | VF global | 0.90 (CPU 0.91) | >= 0.85 "
        "| met |",
        "| whole run / raw mj_step, VF global, gamma 0 | navigate/default | VF global | 0.68 (CPU 0.69) | >= 0.85 "
        "| missed by 20% |",
        "| whole run / raw mj_step, every other built-in learner | navigate/default_sparse | VF global, traces "
        "| 0.80 (CPU 0.81) | >= 0.75 | met |",
        "| whole run / raw mj_step, every other built-in learner | reach/constant | CMA-ES | 0.60 (CPU 0.61) | >= 0.75 "
        "| missed by 20% |"]
    # every measured row once: 6 whole runs, 1 workers, 2 x 3 env rows, traces, hidden layer, 2 reproductions,
    # the test command
    assert len(rows) == 6 + 1 + 6 + 2 + 2 + 1
    assert "| env.step / raw mj_step | navigate/default | - | 85% | >= 90% | missed by 6% |" in rows  # 0.051 / 0.9
    assert ("| workers 2 / workers 1 | reach/constant | VF global | 1.71x (CPU: workers 1 8.0 s, workers 2 9.5 s) "
            "| >= 1.80x | missed by 5% |") in rows
    assert ("| `reproduce --quick` speed-up | chapter 5, quick | abc1234 against 883092d | 3.00x | >= 2.00x "
            "| met |") in rows
    # (5.0 - 3.0) / 3.0 = 67 %
    assert ("| the README's test command | the suite | abc1234 | 5.0 min (the tests 4.0 min: 800 passed in 240.00s "
            "(0:04:00)) | <= 3.0 min | missed by 67% |") in rows
    assert rows[-2:] == [
        "| whole run / raw mj_step | cartpole/balance | VF global (gamma 0) | 0.03 (CPU 0.04) | none: not the arm's "
        "physics | - |",
        "| whole run / raw mj_step | reach/constant | PPO | 0.05 (CPU 0.06) | none: deep RL, the extra .[baselines] "
        "| - |"]
    # met: the traces and the --quick speed-up, of 11 targets
    assert readme.bench_summary(tmp_path) == ("  2 of 11 targets met ([each](docs/results.md#speed)); a whole run with "
                                              "VF global at 0.68 of raw `mj_step` (>= 0.85).")
    assert readme.bench_profile(tmp_path).splitlines()[2:] == [
        "| task | method | runs | episodes | a decision | physics (MuJoCo) | learner |",
        "|---|---|---|---|---|---|---|",
        "| reach/constant | VF global | 1 | 3000 | 500 us | 60% | 40% |"]


def test_a_learner_s_cost_can_be_timed_in_turns_with_a_base_learner():
    """The base's CPU time per decision comes with the learner's (the hidden-layer cost verdict's ratio)."""
    r = bench.learner_cost("reach", "constant", "vf_global", {}, decisions=50, repeats=1, base=("reinforce", {}))
    assert r["learner_us_per_decision"] > 0 and r["base_us_per_decision"] > 0
    assert "base_us_per_decision" not in bench.learner_cost("reach", "constant", "vf_global", {}, decisions=50,
                                                              repeats=1)


def test_the_committed_suite_time_bears_out_why_docs_say_its_target_is_missed():
    """docs/experiments.md: a sitting of the README's test command misses 3 minutes when its steps need more CPU
    time than the cores give in 3 minutes, the install on one core and the tests on both: so in the committed
    measurement (its median sitting), with its commit's tests all passing in every sitting."""
    root = readme.ROOT
    timed = json.loads((root / "renders/suite_time.json").read_text())
    tests = timed["steps"][-1]
    assert tests["command"].endswith("python -m pytest --durations=0")
    assert all(s["steps"][-1]["exit_code"] == 0 for s in timed.get("sittings", [timed]))  # a record of one: itself
    assert re.fullmatch(r"=* \d+ passed(, \d+ skipped)? in .*", timed["pytest_summary"]), timed["pytest_summary"]
    if timed["seconds"] > 60 * bench.SUITE_MINUTES:  # missed: the docs give the reason
        assert "its steps need more CPU time than the cores give in 3 minutes" in " ".join(
            (root / "docs/experiments.md").read_text().split())
        *install, tests = timed["steps"]
        floor = sum(step["cpu_seconds"] for step in install) + tests["cpu_seconds"] / timed["cores"]
        assert timed["cores"] == 2 and floor > 60 * bench.SUITE_MINUTES


def test_the_test_command_s_row_says_the_median_of_its_sittings_and_their_spread(tmp_path):
    sittings = [{"seconds": s, "tests_seconds": s - 40.0, "steps": [], "loadavg_before": [0.5] * 3}
                for s in (186.0, 150.0, 252.0)]
    _bench_folder(tmp_path, suite_time={"commit": "abc1234", "seconds": 186.0, "tests_seconds": 146.0,
                                        "pytest_summary": "===== 800 passed in 146.00s (0:02:26) =====",
                                        "sittings": sittings})
    # 186 s = 3.1 min, over 3.0 by (3.1 - 3.0) / 3.0 = 3 %; the sittings 2.5 and 4.2 min
    assert ("| the README's test command | the suite | abc1234 | 3.1 min (the median of 3 sittings, 2.5 to 4.2 min; "
            "the tests 2.4 min: 800 passed in 146.00s (0:02:26)) | <= 3.0 min | missed by 3% |") \
        in readme.bench(tmp_path).splitlines()
