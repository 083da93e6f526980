"""The deep-RL baselines without their extra: what a user without PyTorch gets (a clear error, readable
results) and the specs' pairing with the SNN specs. Their learning, resuming and page are tested in
test_baselines_sb3.py, which needs the extra ``[baselines]`` (CI installs it).
"""

import pathlib
import sys

import pytest
from runs import tiny

from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_without_the_extra_a_spec_naming_a_baseline_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails as if not installed
    with pytest.raises(ValueError, match=r"methods\[0\].*pip install 'snn-arm\[baselines\]'"):
        spec_lib.parse_spec(tiny(methods=[{"learner": "ppo"}]), name="tiny")


def test_without_the_extra_a_stored_spec_naming_a_baseline_still_reads(monkeypatch):
    """Summaries of the baselines (a committed results.json, a folder someone sends) are data: read and
    ranked without PyTorch; running them, or reading their run files, needs the extra."""
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    data = spec_lib.Spec.from_dict({**tiny(methods=[]), "name": "t",
                                    "methods": [{"name": "PPO", "learner": "ppo", "params": {"n_steps": 8}}]})
    assert data.methods[0].learner == "ppo" and data.methods[0].params["n_steps"] == 8
    assert data.methods[0].params["batch_size"] == 64  # the defaults filled in as for a spec file


def test_every_baselines_spec_poses_the_task_of_the_spec_it_sits_beside():
    """Same task, task settings, episode budget, seed and evaluation as the SNN spec it is compared
    with, so run r of both meets the same task states; >= 30 runs on the arm's tasks, >= 10 on dm_control's."""
    from snn_arm import suite
    from snn_arm.report import baselines

    found = {p.stem for p in (ROOT / "tasks").glob(baselines.SPEC_GLOB)}
    assert found == set(baselines.BESIDE)
    same = ("domain", "task", "task_kwargs", "episodes", "seed", "eval_every", "eval_episodes")
    for name, beside in baselines.BESIDE.items():
        ours = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", stored=True)
        theirs = spec_lib.load_spec(ROOT / "tasks" / f"{beside}.toml", stored=True)
        assert {k: getattr(ours, k) for k in same} == {k: getattr(theirs, k) for k in same}, name
        assert ours.runs >= (10 if suite.score(ours.domain) == "return" else 30), name
        assert [m.learner for m in ours.methods] == ["ppo", "a2c"], name
    # The report's targets judged by a baselines spec at the same or a larger budget: the same task, as
    # many episodes or more; at as many, the same seed (the same maps on the generated ones).
    for target, name in baselines.ALSO_BESIDE.items():
        ours = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", stored=True)
        theirs = spec_lib.load_spec(ROOT / "tasks" / f"{target}.toml", stored=True)
        assert (ours.domain, ours.task, ours.task_kwargs) == (theirs.domain, theirs.task, theirs.task_kwargs), name
        assert ours.episodes > theirs.episodes or {k: getattr(ours, k) for k in (*same, "runs")} == \
            {k: getattr(theirs, k) for k in (*same, "runs")}, name


def test_the_report_s_missed_targets_are_judged_by_deep_rl_on_the_same_task(tmp_path):
    """A target the report's methods miss, on a spec a baselines spec sits beside: the learning rules are
    the limit when a deep-RL method's mean return meets the same target (900 on cart-pole balance), else
    the task as posed is; not compared while its baselines have not run; met targets and specs with no
    baselines beside them get no row."""
    import json

    from snn_arm.report import baselines, beyond_xor

    def claim(spec, verdict):
        return {"claim": f"{spec}: Target", "verdict": verdict, "evidence": "best method M 1.0 [0.5, 1.5]",
                "spec": spec}

    def method_row(group, spec, method, verdict):  # the beyond_xor part: one row per method, no spec field
        return {"group": group, "claim": f"`{spec}` (task, 20 state bits), {method}", "verdict": verdict,
                "evidence": "runs with sampled hits >= 90%: 1/3 runs"}

    report = [claim("beyond_cartpole", "**missed**"), claim("beyond_pendulum", "**missed**"),
              claim("beyond_cartpole_swingup", "**missed**"), claim("beyond_navigate_sparse", "**met**"),
              claim("beyond_maze_arm", "**not reached**"), claim("beyond_navigate_generated_novelty", "**missed**")]
    hidden, exploration = beyond_xor.HIDDEN, beyond_xor.EXPLORATION
    beyond = [method_row(hidden, "beyond_parity_hidden", "two layers", "-"),  # the comparison: no verdict
              method_row(hidden, "beyond_parity_hidden", "hidden 16", "**not met** by 20 points"),
              method_row(exploration, "beyond_constant_exploration_complex", "thesis", "**not met** by 9 points"),
              method_row(exploration, "beyond_constant_exploration_complex", "schedule", "**met**"),  # met: no row
              method_row(exploration, "beyond_constant_exploration", "thesis", "**not met** by 87 points"),
              method_row(exploration, "beyond_constant_exploration", "schedule", "**not met** by 13 points"),
              method_row(beyond_xor.COST, "beyond_parity_hidden", "hidden 16", "**not met**")]  # a cost: no target
    (tmp_path / "verdicts.json").write_text(json.dumps({"delayed": {"label": "", "claims": report},
                                                        "beyond_xor": {"label": "", "claims": beyond}}))
    # PPO 926.7 on balance (>= 900: solved), its A2C and both on pendulum far below their targets; no hits
    # on parity; PPO hits in 95 % on reach/constant (solved: >= 90 %), so the exploration target is the rules'.
    results = {"baselines_cartpole_balance": {"PPO": [950.0, 920.0, 910.0], "A2C": [100.0, 200.0, 300.0]},
               "baselines_pendulum_swingup": {"PPO": [10.0, 20.0, 30.0], "A2C": [5.0, 5.0, 5.0]},
               "baselines_reach_complex_parity": {"PPO": [0.0, 0.0, 0.1], "A2C": [0.0, 0.0, 0.0]},
               "baselines_reach_constant": {"PPO": [0.95, 0.95, 0.95], "A2C": [0.0, 0.5, 0.0]},
               "baselines_navigate_generated": {"PPO": [1.0, 0.0, 0.95], "A2C": [0.0, 0.0, 0.0]}}
    specs = []
    for name, methods in results.items():
        spec = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", stored=True, runs=3)
        specs.append(spec)
        key = "last5_return_per_run" if name.startswith(("baselines_cartpole", "baselines_pendulum")) else \
            "last5_hit_rate_per_run"
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"spec": spec.to_dict(), "methods": {
            method: {"learner": method.lower(), key: r, "last5_final_distance_per_run": [1.0, 2.0, 3.0]}
            for method, r in methods.items()}}))
    for target in ("beyond_constant_exploration", "beyond_navigate_generated_novelty"):  # their budgets
        (tmp_path / target).mkdir()
        (tmp_path / target / "spec.json").write_text(json.dumps(
            spec_lib.load_spec(ROOT / "tasks" / f"{target}.toml", stored=True).to_dict()))
    made = baselines.target_claims(tmp_path, specs)
    rows = {r["spec"]: r for r in made}
    assert len(rows) == len(made)  # one row a target
    assert set(rows) == {"baselines_cartpole_balance", "baselines_pendulum_swingup", "baselines_cartpole_swingup",
                         "baselines_reach_complex_parity", "baselines_reach_constant", "baselines_navigate_generated"}
    # the novelty variant on the generated maps: the generated maps' baselines at its own budget (1000
    # episodes both); 2 of 3 PPO runs reliable is short of 90 % of the runs: not solved
    generated = rows["baselines_navigate_generated"]
    assert generated["claim"].startswith("beyond_navigate_generated_novelty: Target (missed by the report's")
    assert "at the same budget" in generated["evidence"]
    assert generated["verdict"] == "**the task as posed is the limit**"
    assert rows["baselines_reach_complex_parity"]["verdict"] == "**the task as posed is the limit**"
    assert rows["baselines_reach_complex_parity"]["claim"].startswith(
        f"{hidden}: `beyond_parity_hidden` (not met by its method, hidden 16: runs with sampled hits")
    assert rows["baselines_reach_constant"]["verdict"] == "**the learning rules are the limit**"
    assert "not met by any of its 2 methods; the closest, schedule: runs with sampled hits" in \
        rows["baselines_reach_constant"]["claim"]  # 13 points short, not the thesis's 87
    assert "at a larger budget" in rows["baselines_reach_constant"]["evidence"]
    assert "at the same budget" in rows["baselines_cartpole_balance"]["evidence"]
    assert rows["baselines_cartpole_balance"]["verdict"] == "**the learning rules are the limit**"
    assert rows["baselines_cartpole_balance"]["evidence"].endswith("PPO solves it")
    assert "PPO 926.667 [" in rows["baselines_cartpole_balance"]["evidence"]
    assert rows["baselines_pendulum_swingup"]["verdict"] == "**the task as posed is the limit**"
    assert "neither solves it" in rows["baselines_pendulum_swingup"]["evidence"]
    assert rows["baselines_cartpole_swingup"]["verdict"] == "**not compared**"
    assert "beyond_cartpole: Target (missed by the report's methods: best method M" in \
        rows["baselines_cartpole_balance"]["claim"]


def test_the_wrapper_s_cost_is_continuous_ppo_minus_the_spec_s_ppo_run_by_run(tmp_path):
    """benchmarks/wrapper_cost.py's summary (PPO on dm_control's own task) against the spec's PPO through
    bins and bits, run r against run r: above 0 throughout, the wrapper costs; mixed, no resolved cost; a
    summary missing or of another episode budget, not compared (saying what to run); other tasks no row."""
    import json

    from snn_arm.report import baselines

    def folder(name, ppo, runs=3):
        spec = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", stored=True, runs=runs)
        key = "last5_return_per_run" if name.startswith(("baselines_cartpole", "baselines_pendulum")) else \
            "last5_final_distance_per_run"
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"spec": spec.to_dict(), "methods": {
            "PPO": {"learner": "ppo", key: ppo}, "A2C": {"learner": "a2c", key: [0.0] * runs}}}))
        return spec

    def continuous(spec, per_run, episodes=None):
        (tmp_path / baselines.WRAPPER_COST).mkdir(exist_ok=True)
        (tmp_path / baselines.WRAPPER_COST / f"{spec.name}.json").write_text(json.dumps(
            {"spec": spec.name, "episodes": episodes or spec.episodes, "last5_return_per_run": per_run}))

    balance = folder("baselines_cartpole_balance", [900.0, 910.0, 920.0])
    continuous(balance, [950.0, 960.0, 970.0])  # 50 more in every run
    swingup = folder("baselines_cartpole_swingup", [400.0, 410.0, 420.0])
    continuous(swingup, [410.0, 400.0, 420.0])  # +10, -10, 0
    pendulum = folder("baselines_pendulum_swingup", [10.0, 20.0, 30.0])  # no summary
    reach = folder("baselines_reach_constant", [1.0, 2.0, 3.0])
    continuous(reach, [0.0, 0.0, 0.0])  # not a dm_control task: ignored
    rows = {r["spec"]: r for r in baselines.wrapper_claims(tmp_path, [balance, swingup, pendulum, reach])}
    assert set(rows) == {"baselines_cartpole_balance", "baselines_cartpole_swingup", "baselines_pendulum_swingup"}
    assert rows["baselines_cartpole_balance"]["verdict"] == "**the wrapper costs**"
    evidence = rows["baselines_cartpole_balance"]["evidence"]
    assert "960.000 [" in evidence and "910.000 [" in evidence
    assert "run by run: 50.000 [50.000, 50.000]" in evidence
    assert "A3C (state) 951.6, D4PG (pixels) 992.8" in evidence  # Tassa et al. 2018, via PlaNet's Table 1
    assert rows["baselines_cartpole_swingup"]["verdict"] == "**no cost the runs resolve**"
    assert rows["baselines_pendulum_swingup"]["verdict"] == "**not compared**"
    assert "python benchmarks/wrapper_cost.py tasks/baselines_pendulum_swingup.toml" in \
        rows["baselines_pendulum_swingup"]["evidence"]
    continuous(balance, [950.0, 960.0, 970.0], episodes=10)  # a scaled-down measurement is not the spec's
    rows = {r["spec"]: r for r in baselines.wrapper_claims(tmp_path, [balance])}
    assert rows["baselines_cartpole_balance"]["verdict"] == "**not compared**"
    assert "10 episodes a run" in rows["baselines_cartpole_balance"]["evidence"]
