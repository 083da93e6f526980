"""The report's beyond-the-thesis part: verdicts follow the numbers of the run files, and the
part runs from its specs (`snn-arm reproduce --part beyond_xor`)."""

import json
import pathlib

import numpy as np
import pytest

from snn_arm import report
from snn_arm import spec as spec_lib
from snn_arm.report import beyond_xor

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _spec(name):
    return spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml")


def _fake(monkeypatch, tmp_path, spec, per_method):
    """Run dicts per method name: hit, eval_distance and final_distance arrays; results.json written."""
    folder = tmp_path / spec.name
    folder.mkdir()
    methods = {m.name: {"wall_time_per_run": [1.0]} for m in spec.methods}
    (folder / "results.json").write_text(json.dumps({"methods": methods}))
    monkeypatch.setattr(beyond_xor, "_runs", lambda out, s, m: per_method[m.name])


def _run(hit_rate, episodes, eval_distance=0.0, final=0.0):
    hits = np.arange(episodes) % 100 < round(100 * hit_rate)  # the rate in every stretch of 100 episodes
    return {"hit": hits, "eval_distance": np.array([0.0, eval_distance]),  # on the target once, then this
            "final_distance": np.full(episodes, final)}


@pytest.mark.parametrize("learned_runs, runs, verdict", [(27, 30, "**met**"),
                                                         (26, 30, "**not met** by 3 points (87% of runs, target 90%)"),
                                                         (10, 10, "**met** (fewer than 30 runs")])
def test_hidden_layer_verdict_counts_runs_that_learned(monkeypatch, tmp_path, learned_runs, runs, verdict):
    spec = _spec("beyond_xor_bits12")
    episodes = spec.episodes
    runs_of = {m.name: [_run(0.95 if r < learned_runs else 0.5, episodes) for r in range(runs)]
               for m in spec.methods}
    _fake(monkeypatch, tmp_path, spec, runs_of)
    rows = beyond_xor.hidden_rows(tmp_path, [spec])
    hidden = [r for r in rows if "hidden 8" in r["claim"]]
    two_layers = [r for r in rows if "two layers" in r["claim"]]
    assert len(hidden) == 1 and f"{learned_runs}/{runs} runs" in hidden[0]["evidence"]
    assert hidden[0]["verdict"].startswith(verdict)
    assert len(two_layers) == 1 and two_layers[0]["verdict"] == "-"  # the two-layer control gets no verdict


@pytest.mark.parametrize("bad, met", [(None, True), ("greedy", False), ("sampled", False)])
def test_exploration_verdict_needs_every_run_on_the_target(monkeypatch, tmp_path, bad, met):
    spec = _spec("beyond_constant_exploration")
    runs = [_run(0.95, spec.episodes) for _ in range(30)]
    if bad == "greedy":
        runs[3] = _run(0.95, spec.episodes, eval_distance=2 ** 0.5)
    elif bad == "sampled":
        runs[3] = _run(0.85, spec.episodes)
    _fake(monkeypatch, tmp_path, spec, {m.name: runs for m in spec.methods})
    rows = beyond_xor.exploration_rows(tmp_path, [spec])
    assert len(rows) == len(spec.methods)
    assert all((r["verdict"] == "**met**") == met and ("30/30" in r["evidence"]) == met for r in rows)


@pytest.mark.parametrize("difference, holds", [(0.4, True), (0.6, False)])
def test_cma_fixed_neuron_verdict_follows_the_final_distances(monkeypatch, tmp_path, difference, holds):
    spec = _spec("beyond_cma_half_constant")
    plain, fixed = spec.methods
    runs = {plain.name: [_run(0, spec.episodes, final=5.0) for _ in range(30)],
            fixed.name: [_run(0, spec.episodes, final=5.0 + difference) for _ in range(30)]}
    _fake(monkeypatch, tmp_path, spec, runs)
    (row,) = beyond_xor.cma_rows(tmp_path, [spec])
    assert (row["verdict"] == "**holds**") == holds and f"speed-up {-difference:+.3f}" in row["evidence"]


def test_the_part_runs_from_its_specs(tmp_path, monkeypatch):
    # The learner cost timed over 200 decisions, not 3000: its verdict's rule is checked below
    # (test_hidden_layer_cost_verdict_is_on_the_learners_cpu_time_per_decision), here that it runs.
    monkeypatch.setattr(beyond_xor, "COST_DECISIONS", 200)
    path = report.reproduce(tmp_path, tasks_dir=ROOT / "tasks", parts=("beyond_xor",), runs=1,
                            episode_scale=0.0004, workers=1, progress_bar=False)
    text = path.read_text()
    specs = [spec_lib.load_spec(p) for p in report.find_specs(ROOT / "tasks", "beyond_xor")]
    assert f"## {beyond_xor.TITLE}" in text and "QUICK RUN" in text
    for spec in specs:
        assert f"`{spec.name}`" in text
    assert (tmp_path / "beyond_xor_hidden" / "figures" / "per_pattern.png").exists()
    assert (tmp_path / "beyond_xor_hidden" / "figures" / "weights_vf_global_hidden_8.png").exists()
    hidden_methods = sum(1 for s in specs if s.task.startswith("complex_x") or s.task == "complex_parity"
                         for m in s.methods if m.params.get("hidden"))
    assert text.count("(fewer than 30 runs: not the target's test)") >= hidden_methods
    verdicts = json.loads((tmp_path / "verdicts.json").read_text())["beyond_xor"]
    assert len([c for c in verdicts["claims"] if c["group"] == beyond_xor.HIDDEN and c["verdict"] != "-"]) \
        == hidden_methods


def test_a_spec_without_run_files_keeps_its_rows_read_from_runs_and_its_cost_is_timed_again(monkeypatch, tmp_path):
    """The committed folder keeps summaries only: a kept spec brings its rows of the groups read from
    runs as written before, in its place among the fresh specs' rows; its cost reads no run files,
    so it is timed again."""
    from snn_arm import bench

    kept_spec, fresh_spec = _spec("beyond_xor_bits12"), _spec("beyond_xor_bits40")
    for spec in (kept_spec, fresh_spec):
        (tmp_path / spec.name).mkdir()
        (tmp_path / spec.name / "results.json").write_text("{}")
    fresh_runs = [_run(0.95, fresh_spec.episodes) for _ in range(30)]

    def runs(out, spec, method):
        assert spec.name == fresh_spec.name, "read the run files of a kept spec"
        return fresh_runs
    monkeypatch.setattr(beyond_xor, "_runs", runs)
    timed = []

    def learner_cost(domain, task, learner, params, decisions, task_kwargs, base):
        timed.append(task_kwargs)
        return {"learner_us_per_decision": 150.0, "base_us_per_decision": 100.0}
    monkeypatch.setattr(bench, "learner_cost", learner_cost)
    earlier = [{"group": beyond_xor.HIDDEN, "claim": f"`{kept_spec.name}` (complex_xor, 12 state bits), a method",
                "verdict": "**met**", "evidence": "as written before"},
               {"group": beyond_xor.COST, "claim": f"`{kept_spec.name}`, a method", "verdict": "**met**",
                "evidence": "wall time per run 0.8 x"}]
    kept = beyond_xor.kept_specs([], earlier, [kept_spec.name])
    assert kept == {kept_spec.name: earlier[:1]}  # not its cost row
    rows = beyond_xor.claims(tmp_path, [kept_spec, fresh_spec], kept=kept)
    hidden = [r for r in rows if r["group"] == beyond_xor.HIDDEN]
    assert hidden[0] == earlier[0] and len(hidden) == 1 + len(fresh_spec.methods)
    assert all(beyond_xor.spec_of(r) == fresh_spec.name for r in hidden[1:])
    cost = [r for r in rows if r["group"] == beyond_xor.COST]
    assert [beyond_xor.spec_of(r) for r in cost] == [kept_spec.name, fresh_spec.name]
    assert kept_spec.task_kwargs in timed and all("1.50 x" in r["evidence"] for r in cost)


@pytest.mark.parametrize("factor, met", [(1.9, True), (2.1, False)])
def test_hidden_layer_cost_verdict_is_on_the_learners_cpu_time_per_decision(monkeypatch, tmp_path, factor, met):
    """Judged on the learner alone, timed on the spec's own task (its task_kwargs), not on a run's
    wall time: the same verdict whatever else the machine did while the runs ran."""
    from snn_arm import bench

    spec = _spec("beyond_xor_bits12")
    (tmp_path / spec.name).mkdir()
    (tmp_path / spec.name / "results.json").write_text("{}")
    calls = []

    def learner_cost(domain, task, learner, params, decisions, task_kwargs, base):
        calls.append((domain, task, learner, params, task_kwargs, base))
        return {"learner_us_per_decision": 100.0 * (factor if params.get("hidden") else 1.0),
                "base_us_per_decision": 100.0 * (factor if base[1].get("hidden") else 1.0)}

    monkeypatch.setattr(bench, "learner_cost", learner_cost)
    rows = beyond_xor.cost_rows(tmp_path, [spec])
    hidden = [m for m in spec.methods if m.params.get("hidden") and m.learner != "cma_es"]
    assert len(rows) == len(hidden) >= 1
    assert all(r["verdict"].startswith("**met**" if met else "**not met**") for r in rows)
    assert all(f"{100 * factor:.0f} us, {factor:.2f} x" in r["evidence"] for r in rows)
    assert spec.task_kwargs and calls and all(c[4] == spec.task_kwargs for c in calls)
    two = next(m for m in spec.methods if m.learner == "vf_global" and not m.params.get("hidden"))
    assert all(c[5] == (two.learner, two.params) for c in calls)  # timed in turns with the two-layer method
