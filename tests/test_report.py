import json
import pathlib
import shutil

import numpy as np
import pytest

from snn_arm import plots, report
from snn_arm import spec as spec_lib
from snn_arm.report import thesis

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_reproduction(tmp_path_factory):
    """Every thesis spec at 1 run and 1/500 of its episodes (navigate: 2 episodes)."""
    out = tmp_path_factory.mktemp("reproduce")
    path = report.reproduce(out, tasks_dir=ROOT / "tasks", runs=1, episode_scale=0.002, workers=1,
                            progress_bar=False)
    return out, path


def test_report_has_every_experiment_claim_and_figure(tiny_reproduction):
    out, path = tiny_reproduction
    text = path.read_text()
    assert "QUICK RUN" in text and "fig5_2_constant 1 x 50," in text and "fig5_12_navigate 1 x 2 " in text
    specs = [spec_lib.load_spec(p) for p in report.find_specs(ROOT / "tasks")]
    for spec in specs:
        assert f"Figure {spec.figure}: {spec.title}" in text
        assert (out / spec.name / "results.json").exists()
    claim_lines = [line for line in text.splitlines() if line.startswith("- ") and "— **" in line]
    assert len(claim_lines) == 5
    assert all(("**holds**" in line) != ("**does not hold**" in line) for line in claim_lines)
    images = [line.split("](")[1].rstrip(")") for line in text.splitlines() if line.startswith("![")]
    assert len(images) >= 2 * len(specs) and "fig5_8_complex.png" in images
    for image in images:
        assert (out / image).exists(), image
    # Per-method table rows: mean +- std of the final distance and a wall time.
    assert text.count(" +- ") >= sum(len(s.methods) for s in specs)


def test_resume_reuses_the_runs(tiny_reproduction, monkeypatch):
    out, path = tiny_reproduction
    # The figures are drawn from the same files again (as the fixture drew them): not what is checked here.
    monkeypatch.setattr(plots, "make_figures", lambda folder: [])
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("run_*.npz")}
    report.reproduce(out, tasks_dir=ROOT / "tasks", runs=1, episode_scale=0.002, workers=1, resume=True,
                     progress_bar=False)
    assert stamps and all(p.stat().st_mtime_ns == t for p, t in stamps.items())


def test_a_part_without_run_files_is_kept_as_written(tiny_reproduction, tmp_path):
    """The thesis part from summaries alone (as the committed report folder holds them): its section and
    verdicts as written from the runs, said in the report's first lines; a spec with its runs folder but
    a run missing is named instead."""
    out, path = tiny_reproduction
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    next((copy / "fig5_7_complex_xor" / "runs").rglob("run_0.npz")).unlink()  # claim 4 reads its runs
    with pytest.raises(FileNotFoundError, match="fig5_7_complex_xor.*--resume"):
        report.write_report(copy, tasks_dir=ROOT / "tasks")
    for folder in copy.glob("*/runs"):
        shutil.rmtree(folder)
    text = report.write_report(copy, tasks_dir=ROOT / "tasks").read_text()
    title = f"## {thesis.TITLE}"
    assert text.split(title)[1] == path.read_text().split(title)[1]
    assert (copy / "verdicts.json").read_text() == (out / "verdicts.json").read_text()
    assert "Kept as written before from run files that this folder does not hold: thesis\n" in text


def _fake_results(out, name, last5, hits=None):
    """A results.json whose methods have the given last-5 % final distances."""
    methods = {}
    for method_name, (learner, params, distance) in last5.items():
        methods[method_name] = {"learner": learner, "params": params, "last5_final_distance_mean": distance,
                                "last5_hit_rate_mean": (hits or {}).get(method_name, 0.0)}
    folder = out / name
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"spec": {"name": name}, "methods": methods}))


def _constant(out, vf_global=0.1, vf_local=2.0, cma=6.0, reinforce=6.5, hit=0.95, name="fig5_2_constant"):
    _fake_results(out, name, {
        "VF global": ("vf_global", {"beta": 2.5}, vf_global), "VF local": ("vf_local", {"beta": 1.5}, vf_local),
        "CMA-ES": ("cma_es", {"beta": 1.0}, cma), "REINFORCE": ("reinforce", {"beta": 1.0}, reinforce)},
        hits={"VF global": hit})


def _specs(*names):
    return [spec_lib.load_spec(ROOT / "tasks" / f"{n}.toml") for n in names]


@pytest.mark.parametrize("changes, holds", [
    ({}, True),
    ({"hit": 0.5}, False),                      # VF global does not hit constantly
    ({"vf_local": 7.0}, False),                 # VF local not second
    ({"cma": 2.5, "reinforce": 6.5}, False),    # CMA-ES and REINFORCE far apart
    ({"vf_global": 3.0}, False),                # VF global not best
])
def test_claim_1_verdict_follows_the_numbers(tmp_path, changes, holds):
    _constant(tmp_path, **changes)
    rows = thesis.claims(tmp_path, _specs("fig5_2_constant"))
    assert len(rows) == 1 and rows[0]["verdict"] == ("**holds**" if holds else "**does not hold**")


@pytest.mark.parametrize("cma_binary, vf_binary, holds", [(8.0, 0.3, True), (6.2, 0.3, False), (8.0, 1.5, False)])
def test_claim_3_verdict_follows_the_numbers(tmp_path, cma_binary, vf_binary, holds):
    _constant(tmp_path)
    _constant(tmp_path, vf_global=vf_binary, cma=cma_binary, name="fig5_2_binary")
    rows = thesis.claims(tmp_path, _specs("fig5_2_constant", "fig5_2_binary"))
    verdict = {row["claim"][:20]: row["verdict"] for row in rows}["On reach/binary ever"]
    assert verdict == ("**holds**" if holds else "**does not hold**")


def test_label_and_overrides_are_checked(tmp_path):
    one = tmp_path / "tasks"
    one.mkdir()
    (one / "fig5_12_navigate.toml").write_text((ROOT / "tasks" / "fig5_12_navigate.toml").read_text())
    spec = spec_lib.load_spec(one / "fig5_12_navigate.toml")
    with pytest.raises(ValueError, match="runs must be an integer >= 1, got 0"):
        report.scaled(spec, 0, None)
    with pytest.raises(ValueError, match="episode_scale must be a positive number, got nan"):
        report.scaled(spec, None, float("nan"))
    # --runs alone is a scaled-down run too, and says so.
    path = report.reproduce(tmp_path / "out", tasks_dir=one, runs=1, episode_scale=0.002, workers=1,
                            progress_bar=False)
    assert "QUICK RUN" in path.read_text() and "fig5_12_navigate 1 x 2 runs x episodes" in path.read_text()


@pytest.mark.parametrize("global_eps, holds", [(6.0, True), (0.3, False)])
def test_claim_2_verdict_follows_the_numbers(tmp_path, global_eps, holds):
    _fake_results(tmp_path, "fig5_3_epsilon_greedy", {
        "VF local softmax": ("vf_local", {"beta": 1.5}, 1.0), "VF global softmax": ("vf_global", {"beta": 2.5}, 0.4),
        "VF local epsilon-greedy": ("vf_local", {"epsilon": 0.03}, 5.0),
        "VF global epsilon-greedy": ("vf_global", {"epsilon": 0.03}, global_eps)})
    rows = thesis.claims(tmp_path, _specs("fig5_3_epsilon_greedy"))
    assert rows[0]["verdict"] == ("**holds**" if holds else "**does not hold**")
    assert f"vf_global: softmax 0.400 vs epsilon-greedy {global_eps:.3f}" in rows[0]["evidence"]


# Per run, the final greedy policy's mean distance for bit patterns 00, 01, 10, 11 (XOR 0, 1, 1, 0).
ONE_AND_NEARLY = [[0.0, 1.41, 1.41, 0.0]] * 10    # (+R, 0) hit (00, 11), the other within sqrt(2)
MISSES_BOTH = [[0.0, 1.41, 0.0, 1.41]] * 10       # each target hit for one pattern only: mean 0.71 both
FAR = [[0.0, 20.0, 20.0, 0.0]] * 10               # one hit, the other 20 away: not "nearly"


@pytest.mark.parametrize("hits, per_pattern, holds", [
    ({"constant": 0.95, "bit": 0.96, "or": 0.94, "xor": 0.4}, ONE_AND_NEARLY, True),
    ({"constant": 0.95, "bit": 0.96, "or": 0.94, "xor": 0.4}, MISSES_BOTH, False),
    ({"constant": 0.95, "bit": 0.96, "or": 0.94, "xor": 0.4}, FAR, False),
    ({"constant": 0.77, "bit": 0.96, "or": 0.94, "xor": 0.4}, ONE_AND_NEARLY, False),  # constant not learned
    ({"constant": 0.95, "bit": 0.96, "or": 0.94, "xor": 0.95}, ONE_AND_NEARLY, False),  # XOR "learned"
])
def test_claim_4_verdict_follows_the_numbers(tmp_path, monkeypatch, hits, per_pattern, holds):
    for rule, hit in hits.items():
        _fake_results(tmp_path, f"fig5_{4 + list(hits).index(rule)}_complex_{rule}",
                      {"VF global": ("vf_global", {"beta": 2.5}, 0.1)}, hits={"VF global": hit})
    monkeypatch.setattr(thesis, "greedy_by_pattern", lambda out, spec, method: np.array(per_pattern))
    rows = thesis.claims(tmp_path, _specs("fig5_4_complex_constant", "fig5_5_complex_bit", "fig5_6_complex_or",
                                          "fig5_7_complex_xor"))
    assert len(rows) == 1 and rows[0]["verdict"] == ("**holds**" if holds else "**does not hold**")


def _navigate_runs(final, walls, hits):
    """Fake run dicts: per run, per-episode final distances, wall hits and target hits."""
    return [{"final_distance": np.array(f, float), "wall_hit": np.array(w, bool), "hit": np.array(h, bool)}
            for f, w, h in zip(final, walls, hits)]


@pytest.mark.parametrize("last, wall, hit_every_run, holds", [
    (0.0, False, True, True), (3.0, False, True, False), (0.0, True, True, False), (0.0, False, False, False)])
def test_claim_5_verdict_follows_the_numbers(tmp_path, monkeypatch, last, wall, hit_every_run, holds):
    spec = _specs("fig5_12_navigate")[0]
    (tmp_path / spec.name).mkdir()
    (tmp_path / spec.name / "results.json").write_text("{}")
    episodes = spec.episodes
    final = [[8.0] * 50 + [last] * (episodes - 50)] * spec.runs
    walls = [[False] * (episodes - 50) + [wall] * 50] * spec.runs
    hits = [[False] * (episodes - 1) + [hit_every_run or r > 0] for r in range(spec.runs)]
    monkeypatch.setattr(thesis.results_lib, "load_runs", lambda out, s, m: _navigate_runs(final, walls, hits))
    rows = thesis.claims(tmp_path, [spec])
    assert rows[0]["verdict"] == ("**holds**" if holds else "**does not hold**")


def test_the_label_names_the_specs_run_with_fewer_runs_than_declared():
    declared = {n: spec_lib.load_spec(ROOT / "tasks" / f"{n}.toml") for n in ("fig5_2_constant", "fig5_2_binary")}
    full = list(declared.values())
    assert report._label(full, declared) == "Full run with the specs' own settings"
    partial = [full[0], report.scaled(full[1], runs=3, episode_scale=None)]
    label = report._label(partial, declared)
    assert label.startswith("PARTIAL RUN: 1 of 2 specs with their own settings") and "fig5_2_binary 3 x 50000" in label
    assert "fig5_2_constant" not in label
    assert report._label([report.scaled(s, 1, 0.5) for s in full], declared).startswith("QUICK RUN")


def test_a_scaled_spec_scales_its_beta_schedule_with_its_episodes():
    # beyond_constant_exploration ramps beta over episodes [3500, 4500] of 5000: a quarter of the run
    # ramps over [875, 1125] of 1250; two episodes leave the ramp [1, 2] (it must end within the run)
    spec = spec_lib.load_spec("tasks/beyond_constant_exploration.toml")
    ramps = lambda s: [m.params["beta_ramp"] for m in s.methods if "beta_ramp" in m.params]  # noqa: E731
    assert ramps(spec) == [[3500, 4500], [3500, 4500]]
    quarter = report.scaled(spec, None, 0.25)
    assert quarter.episodes == 1250 and ramps(quarter) == [[875, 1125], [875, 1125]]
    assert ramps(report.scaled(spec, None, 2 / 5000)) == [[1, 2], [1, 2]]
