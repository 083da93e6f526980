"""The report part on delayed rewards: its verdicts follow the numbers, and it renders from a tiny run."""

import json
import pathlib
import shutil

import numpy as np
import pytest

from snn_arm import maps, report, results
from snn_arm import spec as spec_lib
from snn_arm.report import delayed

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _spec(**changes):
    data = {"domain": "navigate", "task": "default_sparse", "runs": 30, "episodes": 1000, "methods": [
        {"name": "VF global (gamma 0)", "learner": "vf_global", "alpha": 0.001, "beta": 50.0},
        {"name": "VF global, traces", "learner": "vf_global", "alpha": 0.001, "beta": 50.0, "gamma": 0.9,
         "lambda": 0.9}]}
    return spec_lib.parse_spec({**data, **changes}, name="beyond_navigate_sparse")


def _fake_runs(monkeypatch, per_method):
    """Each method's runs: per-episode arrays whose last 5 % hold the given hit rates / returns."""
    def load_runs(out, spec, method):
        runs = []
        for value in per_method[method.name]:
            tail = int(np.ceil(0.05 * spec.episodes))
            hits = np.zeros(spec.episodes, bool)
            hits[-tail:] = np.arange(tail) < round(value * tail) if value <= 1 else True
            runs.append({"hit": hits, "steps": np.full(spec.episodes, 10), "wall_hit": ~hits,
                         "return": np.full(spec.episodes, float(value)), "wall_time": np.array(1.0)})
        return runs
    monkeypatch.setattr(delayed.results_lib, "load_runs", load_runs)


@pytest.mark.parametrize("reliable, runs, verdict, says", [
    (27, 30, "**met**", "27 of 30 runs"),
    (26, 30, "**missed**", "1 more reliable runs needed"),
    (20, 20, "**missed**", "only 20 runs, < 30: a probe, not a result"),
])
def test_navigate_verdict_follows_the_runs(monkeypatch, reliable, runs, verdict, says):
    spec = _spec(runs=runs)
    # Reliable runs hit in all of their last 5 %, the others in half; gamma 0 never counts.
    _fake_runs(monkeypatch, {"VF global (gamma 0)": [1.0] * runs,
                             "VF global, traces": [1.0] * reliable + [0.5] * (runs - reliable)})
    text = "\n".join(delayed.section("unused", [spec], delayed.claims("unused", [spec])))
    line = next(line for line in text.splitlines() if line.startswith("- Target (sparse navigation)"))
    assert verdict in line and says in line and "VF global, traces" in line
    assert f"| VF global (gamma 0) | alpha 0.001, beta 50 | {runs}/{runs} |" in text


@pytest.mark.parametrize("runs, verdict, probe", [(30, "**reached**", False), (29, "**not reached**", True)])
def test_the_maze_goal_is_reached_only_over_enough_runs(monkeypatch, runs, verdict, probe):
    """Every run hits in 60 % of its last 5 % (>= the goal's 50 %): reached on 30 runs; on 29 a probe."""
    spec = _spec(task="maze", runs=runs)
    _fake_runs(monkeypatch, {"VF global (gamma 0)": [0.6] * runs, "VF global, traces": [0.0] * runs})
    (row,) = delayed.claims("unused", [spec])
    assert row["claim"].endswith(": Goal (maze, >= 50% hits)") and row["verdict"] == verdict
    assert row["evidence"].startswith("best method VF global (gamma 0) hits in 60% [60%, 60%]")
    assert ("only 29 runs, < 30: a probe" in row["evidence"]) == probe


@pytest.mark.parametrize("returns, verdict", [([950.0, 930.0], "**met**"), ([850.0, 850.0], "**missed**")])
def test_control_verdict_follows_the_returns(monkeypatch, returns, verdict):
    spec = spec_lib.parse_spec({"domain": "cartpole", "task": "balance", "runs": 2, "episodes": 20, "methods": [
        {"name": "AC", "learner": "actor_critic"}]}, name="beyond_cartpole")
    _fake_runs(monkeypatch, {"AC": returns})
    lines = delayed.section("unused", [spec], delayed.claims("unused", [spec]))
    line = next(line for line in lines if line.startswith("- Target (mean return"))
    assert line.startswith("- Target (mean return >= 900)") and verdict in line
    assert ("50.0 short" in line) == (verdict == "**missed**")


def test_the_part_renders_from_a_tiny_reproduction(tmp_path):
    # Two of the part's specs, cut to a few short episodes: one navigate, one dm_control.
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    for name, changes in (("beyond_navigate_sparse", "max_steps = 30\n"), ("beyond_pendulum", "")):
        text = (ROOT / "tasks" / f"{name}.toml").read_text().replace("\nepisodes = ", "\nepisodes = 4\n# was ")
        if changes:
            text = text.replace("\n[[methods]]", f"\n[task_kwargs]\n{changes}\n[[methods]]", 1)
        (tasks / f"{name}.toml").write_text(text)
    path = report.reproduce(tmp_path / "out", tasks_dir=tasks, parts=("delayed",), runs=1, workers=1,
                            progress_bar=False)
    text = path.read_text()
    assert f"## {delayed.TITLE}" in text and "How the verdicts are decided" in text
    assert "- Target (sparse navigation) — **missed**" in text and "- Target (mean return >= 400) — **missed**" in text
    # pendulum/swingup's published scale (Tassa et al. 2018 via PlaNet/Dreamer): A3C 48.6, D4PG 680.9
    assert text.count("For scale, deep RL on the same task") == 1
    assert "A3C (state) 48.6, D4PG (pixels) 680.9" in text
    for spec in (spec_lib.load_spec(p) for p in report.find_specs(tasks, "delayed")):
        assert f"**{spec.name}**" in text
        curve = "hit_curves.png" if spec.domain == "navigate" else "return_curves.png"
        assert (tmp_path / "out" / spec.name / "figures" / curve).exists()
    # Its appendix table shows dm_control's return (the last 5 % of 4 episodes: the last one), read back from
    # the run files, not the final distance (1 - the last reward) or hits, which it has not.
    table = text[text.index("`beyond_pendulum`: 1 runs x 4 episodes"):].split("\n\n")[1].split("\n")
    assert table[0] == "| method | hyperparameters | return | wall time per run |"
    for m in spec_lib.load_spec(tasks / "beyond_pendulum.toml").methods:
        last = float(np.load(results.run_path(tmp_path / "out" / "beyond_pendulum", m, 0))["return"][-1])
        assert any(line.startswith(f"| {m.name} | ") and f"| {last:.1f} +- 0.0 |" in line for line in table[2:])
    # A spec of the part declared in tasks/ but not run is named in the part's label.
    (tasks / "beyond_cartpole.toml").write_text((ROOT / "tasks" / "beyond_cartpole.toml").read_text())
    report.write_report(tmp_path / "out", tasks_dir=tasks)
    label = json.loads((tmp_path / "out" / "verdicts.json").read_text())["delayed"]["label"]
    assert label.endswith("; not run yet: beyond_cartpole"), label
    _keeps_a_part_without_run_files(tmp_path / "out", tasks)


def _keeps_a_part_without_run_files(out, tasks):
    """Summaries without run files (as a committed report folder holds them): REPORT.md keeps what it
    said of those specs, each one's block and verdicts as written from its runs, and says so; a run
    folder with a run missing, or a spec without runs that REPORT.md never showed, is named instead."""
    report_md = out / "REPORT.md"
    section = report_md.read_text().split(f"## {delayed.TITLE}")[1]
    verdicts = (out / "verdicts.json").read_text()
    spec = spec_lib.load_spec(tasks / "beyond_pendulum.toml")
    results.run_path(out / spec.name, spec.methods[0], 0).unlink()
    with pytest.raises(FileNotFoundError, match="beyond_pendulum .*--resume"):
        report.write_report(out, tasks_dir=tasks)
    shutil.rmtree(out / spec.name / results.RUNS)
    written = report_md.read_text()
    report_md.write_text(written.replace("**beyond_pendulum** — ", "**another_spec** — "))
    with pytest.raises(FileNotFoundError, match="beyond_pendulum .*--resume"):
        report.write_report(out, tasks_dir=tasks)
    report_md.write_text(written)
    for gone, kept in (("beyond_pendulum", "delayed's rows read from runs, 1 of 2 specs (beyond_pendulum)"),
                       ("beyond_navigate_sparse", "delayed's rows read from runs, all 2 specs")):
        shutil.rmtree(out / gone / results.RUNS, ignore_errors=True)
        text = report.write_report(out, tasks_dir=tasks).read_text()
        assert text.split(f"## {delayed.TITLE}")[1] == section
        assert (out / "verdicts.json").read_text() == verdicts
        assert f"Kept as written before from run files that this folder does not hold: {kept}\n" in text


def test_the_part_has_every_kind_of_spec():
    specs = [spec_lib.load_spec(p) for p in report.find_specs(ROOT / "tasks", "delayed")]
    tasks = {(s.domain, s.task) for s in specs}
    assert {("navigate", "default_sparse"), ("navigate", "maze"), ("navigate", "maze_sparse")} <= tasks
    assert set(delayed.RETURN_TARGETS) <= tasks
    assert set(delayed.PUBLISHED) == set(delayed.RETURN_TARGETS)  # every target shown with its published scale
    assert any("grid" in s.task_kwargs for s in specs if s.task == "default_sparse")
    assert any(spec_lib.maps_per_run(s) for s in specs if s.task == "generated_sparse")  # maps nobody tuned for
    generated = [s for s in specs if spec_lib.maps_per_run(s)]
    assert len(generated) >= 2 and len({(s.task, s.seed, s.runs) for s in generated}) == 1  # variants on the same maps
    assert {s.task_kwargs.get("collision", "end_effector") for s in specs if s.task.startswith("maze")} == {
        "end_effector", "arm"}
    for s in specs:
        if s.domain != "navigate":
            assert s.runs >= 10
        elif s.task in ("default_sparse", "generated_sparse"):
            assert s.runs >= delayed.NAVIGATE_MIN_RUNS and s.episodes <= delayed.NAVIGATE_MAX_EPISODES


def test_generated_maps_say_whether_finding_the_target_fails(monkeypatch):
    """On maps per run the verdict's evidence splits the reliable runs by their map's path length (thirds
    of the runs) and counts the other runs that never hit the target while learning."""
    spec = spec_lib.parse_spec({"domain": "navigate", "task": "generated_sparse", "runs": 6, "episodes": 40,
                                "methods": [{"name": "VF global, traces", "learner": "vf_global", "gamma": 0.9}]},
                               name="beyond_navigate_generated")
    moves = [maps.moves(spec_lib.run_task_kwargs(spec, r)["map_seed"]) for r in range(spec.runs)]
    order = sorted(range(spec.runs), key=lambda r: (moves[r], r))  # shortest path first
    hits = {r: np.zeros(spec.episodes, bool) for r in range(spec.runs)}
    hits[order[0]][4:] = True    # reliable, first hit in episode 5
    hits[order[1]][11:] = True   # reliable, first hit in episode 12
    hits[order[3]][2] = True     # hit once while learning, not in its last 5 %
    # The closest episode end of each run that never hits: 4, 2 and 7 moves (median 4); a hit ends at 0.
    closest = {order[2]: 4, order[4]: 2, order[5]: 7}
    ends = {r: np.where(hits[r], 0.0, 9.0) for r in range(spec.runs)}
    for r, moves_left in closest.items():
        ends[r][[3, 30]] = moves_left, moves_left + 1
    runs = [{"hit": hits[r], "steps": np.full(spec.episodes, 10), "wall_hit": np.zeros(spec.episodes, bool),
             "return": np.zeros(spec.episodes), "final_distance": ends[r], "wall_time": np.array(1.0)}
            for r in range(spec.runs)]
    monkeypatch.setattr(delayed.results_lib, "load_runs", lambda out, s, m: runs)
    (row,) = delayed.claims("unused", [spec])
    band = [f"{moves[order[i]]}-{moves[order[i + 1]]} moves" for i in (0, 2, 4)]
    assert row["verdict"] == "**missed**"
    assert (f"(thirds of the runs): {band[0]} 2/2, {band[1]} 0/2, {band[2]} 0/2; 3 of the 4 other runs hit the "
            "target in no episode of the 40 (the closest any of their episodes ended to it: 2-7 moves, median 4), "
            "every reliable run first hit it by episode 12") in row["evidence"]


def test_a_variant_on_the_same_maps_is_counted_map_by_map(tmp_path, monkeypatch):
    """A spec whose runs played the same maps as another finished one (the same env seeds) says, from the
    two summaries, on how many maps each is reliable where the other is not; a spec on other maps is not
    compared."""
    def spec(name, seed, method):
        return spec_lib.parse_spec({"domain": "navigate", "task": "generated_sparse", "runs": 4, "episodes": 40,
                                    "seed": seed, "methods": [{"name": method, "learner": "vf_global",
                                                               "gamma": 0.9}]}, name=name)

    def summary(s, hit_rates):
        (s_method,) = s.methods
        (tmp_path / s.name).mkdir()
        (tmp_path / s.name / "results.json").write_text(json.dumps({"methods": {s_method.name: {
            "last5_hit_rate_per_run": hit_rates}}}))

    plain, variant = spec("plain", 0, "traces"), spec("variant", 0, "traces, bonus")
    elsewhere = spec("elsewhere", 1, "traces")  # seed 1: other maps
    summary(plain, [1.0, 0.0, 0.0, 0.9])        # reliable on maps 0 and 3 (0.9 is reliable)
    summary(variant, [1.0, 1.0, 0.95, 0.5])     # reliable on maps 0, 1, 2
    summary(elsewhere, [1.0, 1.0, 1.0, 1.0])
    monkeypatch.setattr(delayed.results_lib, "load_runs", lambda out, s, m: [
        {"hit": np.ones(40, bool), "steps": np.full(40, 10), "wall_hit": np.zeros(40, bool),
         "return": np.zeros(40), "wall_time": np.array(1.0)} for _ in range(4)])
    rows = {row["spec"]: row["evidence"] for row in delayed.claims(tmp_path, [plain, variant, elsewhere])}
    assert rows["variant"].endswith("; on the same 4 maps as plain's traces (2 reliable runs): reliable here and "
                                    "not there 2, there and not here 1")
    assert rows["plain"].endswith("; on the same 4 maps as variant's traces, bonus (3 reliable runs): reliable "
                                  "here and not there 1, there and not here 2")
    assert "on the same" not in rows["elsewhere"]
