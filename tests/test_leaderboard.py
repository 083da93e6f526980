"""The leaderboard's statistics and verdicts, from sweep summaries written here by hand (the
summaries of a real sweep are checked in test_sweep_ray)."""

import json
import math
import pathlib

import pytest

from snn_arm import cli, leaderboard


def config(folder, method, values, seed=1, hit_rate=None, greedy=None, first=None, status="done", params=None):
    n = len(values)
    entry = {"stage": folder.split("/")[0], "method": method, "learner": "vf_global", "folder": folder, "seed": seed,
             "runs": n, "episodes": 100, "params": params or {"alpha": 0.02}, "setting": {}, "status": status}
    if status != "done":
        return {**entry, "diverged": ["run 0 diverged", "run 2 diverged"]}
    return {**entry, "mean": sum(values) / n, "per_run": {
        "final_distance": values, "return": [-v for v in values], "hit_rate": hit_rate or [0.0] * n,
        "final_greedy_hit_rate": greedy or [0.0] * n, "first_greedy_hit": first or [None] * n, "wall_time": [1.0] * n}}


def summary(name, configurations, methods, metric="final_distance"):
    return {"sweep": {"name": name, "metric": metric,
                      "spec": {"domain": "reach", "task": "constant", "task_kwargs": {}}},
            "status": "finished", "methods": methods, "configurations": configurations}


def tuned(spec_folder, best_folder, n=3):
    return {"tuned": True, "spec": spec_folder, "best": best_folder, "grid_configurations": n,
            "best_on_its_selection_seeds": False}


def wilson(k, n, z=1.959963984540054):  # the normal distribution's 97.5 % quantile
    """Wilson's score interval, from the textbook formula."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_success_needs_a_greedy_hit_and_sampled_hits_at_least_90_percent_of_the_time():
    c = config("confirm/a/spec", "A", [1.0, 2.0, 3.0, 4.0], hit_rate=[0.95, 0.9, 0.89, 1.0],
               greedy=[1.0, 1.0, 1.0, 0.9], first=[100, None, 300, 200])
    r = leaderboard.row(summary("s", [c], {}), "confirm/a/spec", "spec")
    assert r["success"] == 2  # runs 0 and 1: run 2 samples 89 % hits, run 3's greedy policy misses one state
    low, high = wilson(2, 4)
    assert r["success_ci"] == pytest.approx((0.5, low, high))
    assert r["mean_ci"][0] == pytest.approx(2.5) and r["runs"] == 4
    assert r["first_hit"] == 250  # 100, 200, 300, never: the middle two are 200 and 300
    assert r["hit_runs"] == 3


def test_the_median_first_hit_is_never_when_half_the_runs_never_hit():
    assert leaderboard.median_first_hit([None, None, 100]) == math.inf
    assert leaderboard.median_first_hit([None, 50, 100]) == 100


def page(tmp_path, summaries, missing=()):
    """The leaderboard of these summaries (a summary whose status is not "finished": a sweep in
    progress) and of sweep files with no summary yet."""
    (tmp_path / "sweeps").mkdir()
    for s in summaries:
        (tmp_path / "sweeps" / f"{s['sweep']['name']}.toml").write_text("")
        (tmp_path / "res" / s["sweep"]["name"]).mkdir(parents=True)
        (tmp_path / "res" / s["sweep"]["name"] / "sweep.json").write_text(json.dumps(s))
    for m in missing:
        (tmp_path / "sweeps" / f"{m}.toml").write_text("")
    return leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "out" / "lb.md").read_text()


def test_the_ranking_is_compared_before_and_after_tuning_run_by_run(tmp_path):
    """Spec settings: A 1.0 < B 2.0; tuned: B's best 0.5 < A 1.0 (A's best is its spec setting).
    B's best is 0.5 below A in every run: the paired interval is [-0.5, -0.5], separated."""
    configurations = [config("confirm/a/spec", "A", [0.5, 1.0, 1.5]),
                      config("confirm/b/spec", "B", [1.0, 2.0, 3.0]),
                      config("confirm/b/alpha_0.1", "B", [0.0, 0.5, 1.0], params={"alpha": 0.1})]
    methods = {"A": tuned("confirm/a/spec", "confirm/a/spec"), "B": tuned("confirm/b/spec", "confirm/b/alpha_0.1")}
    unfinished = {"sweep": {"name": "half", "configurations": ["grid/a/x", "grid/a/y", "grid/b/z"]},
                  "status": "running", "configurations": [config(f, f[5], [1.0]) for f in
                                                          ("grid/a/x", "grid/a/y", "grid/b/z", "confirm/a/x")]}
    text = page(tmp_path, [summary("s", configurations, methods), unfinished], missing=["later"])
    assert "- Ranking by mean final distance, best first, at the spec's settings: A 1.000 < B 2.000" in text
    assert "- ... with every tuned method at its best setting: B 0.500 < A 1.000" in text
    assert "- The order does not survive tuning." in text
    assert "- B minus A (tuned), run by run: -0.500 [-0.500, -0.500] - separated: the interval excludes 0" in text
    assert "- B, best minus spec setting, run by run: -1.500 [-2.000, -1.000] - separated" in text
    assert "| A | spec = best of 3 (confirmed on fresh seeds) | alpha 0.02 | 3 x 100 (1) | 1.000 [" in text
    assert "| B | best of 3 (confirmed on fresh seeds) | alpha 0.1 | 3 x 100 (1) | 0.500 [" in text
    assert "| never (0/3 runs) | s |" in text
    assert "Not run yet: `later`\n" in text
    assert ("In progress (to continue, rerun with `--resume`): `half` (3 of 3 grid configurations and 1 of the "
            "confirmation stage finished)\n") in text
    assert "| half |" not in text  # an unfinished sweep gives no rows
    assert (tmp_path / "out" / "lb.png").exists()


def test_progress_names_the_stage_that_remains():
    """A sweep stopped after its whole grid has its confirmation stage left; the line says so."""
    def stopped(folders, confirm=True):
        sweep = {"configurations": ["grid/a/x", "grid/a/y"], "confirm": {"seed": 1, "runs": 3} if confirm else None}
        return {"sweep": sweep, "status": "running", "configurations": [{"folder": f} for f in folders]}
    assert leaderboard.progress(stopped(["grid/a/x"])) == "1 of 2 grid configurations finished"
    assert (leaderboard.progress(stopped(["grid/a/y", "grid/a/x"]))
            == "2 of 2 grid configurations finished, the confirmation stage on fresh seeds not yet")
    assert (leaderboard.progress(stopped(["grid/a/x", "grid/a/y", "confirm/a/x"]))
            == "2 of 2 grid configurations and 1 of the confirmation stage finished")
    assert (leaderboard.progress(stopped(["grid/a/x", "grid/a/y"], confirm=False))
            == "2 of 2 grid configurations finished")


def test_rows_on_other_seeds_are_not_paired_and_a_diverged_row_says_so(tmp_path):
    configurations = [config("confirm/a/spec", "A", [0.5, 1.0, 1.5], seed=1),
                      config("confirm/a/alpha_0.1", "A", [0.4, 0.9, 1.4], seed=1),
                      config("grid/b/spec", "B", [1.0, 2.0, 3.0], seed=0),
                      config("grid/c/spec", "C", [1.0, 2.0, 3.0], status="diverged")]
    methods = {"A": tuned("confirm/a/spec", "confirm/a/alpha_0.1"),
               "B": {"tuned": False, "spec": "grid/b/spec", "best": None},
               "C": {"tuned": False, "spec": "grid/c/spec", "best": None}}
    text = page(tmp_path, [summary("s", configurations, methods)])
    assert "- The order survives tuning." in text
    assert "- A minus B (tuned): not on the same seeds, no paired comparison" in text
    assert "| C | spec | alpha 0.02 | 3 x 100 (1) | diverged in 2 of 3 runs | - | - | s |" in text


def test_no_finished_sweep_says_how_to_make_one(tmp_path):
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "a.toml").write_text("")
    with pytest.raises(FileNotFoundError, match=r"no finished sweep in .*res for the sweeps of .*\(a\); run "
                                                r"`snn-arm sweep .*sweeps/<name>.toml --out .*res/<name>` first"):
        leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "lb.md")


def test_the_committed_leaderboard_is_what_its_committed_summaries_give(tmp_path, monkeypatch):
    root = pathlib.Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)  # the page names the folders as given, relative to the repository
    out = leaderboard.write("tasks/sweeps", "renders/sweeps", tmp_path / "leaderboard.md",
                            random_file=cli.RANDOM_FILE)
    made = out.read_text().replace(str(out), "renders/leaderboard.md")
    assert made == (root / "renders" / "leaderboard.md").read_text(), \
        "rebuild it with `snn-arm leaderboard --out renders/leaderboard.md`"


def test_the_command_writes_the_committed_page_only_when_asked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    page(tmp_path, [summary("s", [config("grid/a/spec", "A", [1.0, 2.0])],
                            {"A": {"tuned": False, "spec": "grid/a/spec", "best": None}})])
    (tmp_path / "renders").mkdir()
    (tmp_path / "renders" / "leaderboard.md").write_text("committed")
    assert cli.main(["leaderboard", "--sweeps", "sweeps", "--results", "res"]) == 0
    assert (tmp_path / "renders" / "leaderboard.md").read_text() == "committed"
    assert (tmp_path / "results" / "leaderboard.md").read_text().startswith("# snn-arm leaderboard")
    assert cli.main(["leaderboard", "--sweeps", "sweeps", "--results", "res", "--out", "renders/leaderboard.md"]) == 0
    assert (tmp_path / "renders" / "leaderboard.md").read_text().startswith("# snn-arm leaderboard")


def test_sweeps_of_one_task_at_other_budgets_are_ranked_apart(tmp_path):
    """A method tuned at 100 episodes is not ranked against one at 200: one section per budget."""
    short = summary("short", [config("confirm/a/spec", "A", [1.0, 2.0, 3.0]),
                              config("confirm/a/alpha_0.1", "A", [0.5, 1.0, 1.5], params={"alpha": 0.1})],
                    {"A": tuned("confirm/a/spec", "confirm/a/alpha_0.1")})
    long = summary("long", [config("confirm/b/spec", "B", [0.1, 0.2, 0.3])],
                   {"B": {"tuned": False, "spec": "confirm/b/spec", "best": None}})
    long["configurations"][0]["episodes"] = 200
    text = page(tmp_path, [short, long])
    assert "## reach/constant, 100 episodes\n" in text and "## reach/constant, 200 episodes\n" in text
    assert "- A, best minus spec setting, run by run: -1.000" in text
    assert "Ranking" not in text  # one method per budget: nothing to rank A against
