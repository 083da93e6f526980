"""The leaderboard's statistics and verdicts, from sweep and report-folder summaries written here by hand (the
summaries of a real sweep are checked in test_sweep_ray)."""

import json
import math
import pathlib
import re

import numpy as np
import pytest

from snn_arm import cli, leaderboard
from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]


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


def test_the_docs_count_of_runs_where_the_two_success_criteria_differ_is_the_committed_sweeps():
    """docs/leaderboard.md says on how many of the committed sweeps' runs success from a summary (†: some
    greedy hit) and success from the run files (the final greedy hit) agree: counted here per run."""
    runs = differ = 0
    for path in sorted((ROOT / "renders" / "sweeps").glob("*/sweep.json")):
        for c in json.loads(path.read_text())["configurations"]:
            r = c["per_run"]
            for hit, greedy, first in zip(r["hit_rate"], r["final_greedy_hit_rate"], r["first_greedy_hit"]):
                runs += 1
                differ += (hit >= 0.9 and greedy == 1) != (hit >= 0.9 and first is not None)
    text = " ".join((ROOT / "docs" / "leaderboard.md").read_text().split())
    said = re.search(r"on the committed sweeps' (\d+) runs, whose summaries hold both, the two criteria agree on "
                     r"(\d+) and the (\d+) others", text)
    assert said and tuple(map(int, said.groups())) == (runs, runs - differ, differ), (runs, differ)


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
    monkeypatch.chdir(ROOT)  # the page names the folders as given, relative to the repository
    out = leaderboard.write("tasks/sweeps", "renders/sweeps", tmp_path / "leaderboard.md",
                            random_file=cli.RANDOM_FILE, reports_dir=cli.REPORT_DIR)
    made = out.read_text().replace(str(out), "renders/leaderboard.md")
    assert made == (ROOT / "renders" / "leaderboard.md").read_text(), \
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


# --- report folders: rows from their summaries (results.json) alone ---------------------------

def report_folder(reports, name, methods, domain="reach", task="constant", runs=4, seed=0, **lists):
    """A report's spec folder as snn-arm reproduce commits it: results.json (spec and per-run lists, written here
    by hand), no run files. ``methods``: {name: (learner, {key: per-run list})}."""
    data = dict(domain=domain, task=task, task_kwargs={}, runs=runs, episodes=100, seed=seed,
                methods=[{"name": n, "learner": learner} for n, (learner, _) in methods.items()])
    spec = spec_lib.parse_spec(data, name=name, stored=True)  # its learners (ppo) need not be installed
    (reports / name).mkdir(parents=True)
    summary = {"spec": spec.to_dict(), "methods": {n: dict(per_run) for n, (_, per_run) in methods.items()}}
    (reports / name / "results.json").write_text(json.dumps(summary))
    return reports / name / "results.json"


def report_page(tmp_path, reports, out="lb.md"):
    return leaderboard.write(tmp_path / "no-sweeps", tmp_path / "no-results", tmp_path / "out" / out,
                             reports_dir=reports).read_text()


def table_row(text, method, source):
    return next(line for line in text.splitlines() if line.startswith(f"| {method} |") and f"| {source} |" in line)


def test_a_report_folder_s_rows_are_the_numbers_its_summary_holds(tmp_path):
    reports = tmp_path / "report"
    distances, hits, first = [1.0, 2.0, 0.5, 4.0, 3.0], [0.95, 0.5, 0.92, 1.0, 0.3], [20, None, None, 60, 80]
    report_folder(reports, "s", runs=5, methods={
        "VF global": ("vf_global", {"last5_final_distance_per_run": distances, "last5_return_per_run": [-9.0] * 5,
                                    "last5_hit_rate_per_run": hits, "first_greedy_hit_episode": first}),
        "CMA-ES": ("cma_es", {"last5_final_distance_per_run": [3.0, 3.0, 5.0, 5.0, 4.0]}),  # no hit rates, no hits
        "PPO": ("ppo", {"last5_final_distance_per_run": [6.0, 7.0, 8.0, 9.0, 10.0], "last5_hit_rate_per_run": [0.0] * 5,
                        "first_greedy_hit_episode": [None] * 5})})
    text = report_page(tmp_path, reports)
    source = str(reports / "s")
    vf = table_row(text, "VF global", source)
    x = np.array(distances)  # the percentile bootstrap of the mean, 10,000 resamples drawn by a generator seeded 0
    means = x[np.random.default_rng(0).integers(0, 5, (10_000, 5))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    assert f"| 5 x 100 (0) | {x.mean():.3f} [{low:.3f}, {high:.3f}] |" in vf  # 2.100
    # success from the summary: a greedy hit at some evaluation and sampled hits >= 90 %: runs 0 and 3 (run 2
    # samples 92 % hits, but its greedy policy never hit)
    w_low, w_high = wilson(2, 5)
    assert f"| 2/5 = 40% [{w_low:.0%}, {w_high:.0%}] {leaderboard.SUMMARY_MARK} |" in vf
    assert "| 80 (3/5 runs hit) |" in vf  # 20, 60, 80, never, never: the middle one is 80
    assert vf.endswith("| SNN rules |") and "| spec |" in vf
    cma = table_row(text, "CMA-ES", source)
    assert "| 4.000 [" in cma and cma.endswith("| - | - | " + source + " | black box |")  # no field: "-"
    ppo = table_row(text, "PPO", source)
    assert "| 0/5 = 0% [" in ppo and "| never (0/5 runs) |" in ppo and ppo.endswith("| deep RL |")
    # three methods on the same seeds, no sweep tuning them: ranked at the spec's settings, neighbours paired
    assert "- Ranking by mean final distance, best first, at the spec's settings: VF global 2.100 < CMA-ES 4.000 < " \
           "PPO 8.000\n" in text
    assert "- VF global minus CMA-ES (spec settings), run by run: -1.900 [" in text
    assert "snn-arm reproduce" not in text  # a folder of no part of the report: no command to remake it


def test_a_dm_control_report_row_is_its_return(tmp_path):
    reports = tmp_path / "report"
    report_folder(reports, "c", {"A": ("actor_critic", {"last5_final_distance_per_run": [0.5, 0.5],
                                                         "last5_return_per_run": [300.0, 500.0]})},
                  domain="cartpole", task="balance", runs=2)
    text = report_page(tmp_path, reports)
    assert "return [95 % CI]" in text and "| 2 x 100 (0) | 400.000 [" in table_row(text, "A", str(reports / "c"))


def test_a_report_row_sits_beside_the_sweeps_rows_of_its_task_and_the_same_runs_twice_are_one_row(tmp_path):
    reports = tmp_path / "report"
    lists = {"last5_final_distance_per_run": [1.0, 2.0, 3.0], "last5_hit_rate_per_run": [1.0, 1.0, 0.0],
             "first_greedy_hit_episode": [10, 20, None]}
    report_folder(reports, "fig5_a", {"A": ("vf_global", lists)}, runs=3)
    report_folder(reports, "fig5_b", {"A": ("vf_global", lists)}, runs=3)  # the same runs again
    report_folder(reports, "fig5_c", {"A": ("vf_global", {**lists, "last5_final_distance_per_run": [1, 2, 4]})},
                  runs=3)
    (reports / "unfinished").mkdir()  # a spec folder in progress: no summary yet, no rows
    (reports / "unfinished" / "spec.json").write_text("{}")
    sweep = summary("s", [config("confirm/a/spec", "A", [0.5, 1.0, 1.5])],
                    {"A": {"tuned": False, "spec": "confirm/a/spec", "best": None}})
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "s.toml").write_text("")
    (tmp_path / "res" / "s").mkdir(parents=True)
    (tmp_path / "res" / "s" / "sweep.json").write_text(json.dumps(sweep))
    text = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "lb.md", reports_dir=reports).read_text()
    section = text.split("## reach/constant, 100 episodes\n")[1].split("Made by")[0]
    assert section.count("\n| A |") == 3  # the sweep's, fig5_a's (= fig5_b's) and fig5_c's
    assert f"| {reports / 'fig5_a'}, {reports / 'fig5_b'} | SNN rules |" in section
    assert f"A ({reports / 'fig5_c'}) 2.333" in section and "A (s) 1.000" in section  # one name, two sources
    assert "unfinished" not in text
    assert f"snn-arm reproduce --part thesis --out {reports}\n" in text  # fig*: the thesis part's specs
    assert f"--reports {reports}" in text


@pytest.mark.parametrize("damage, words", [
    (lambda d: "{not json", ["damaged JSON"]),
    (lambda d: {**d, "methods": []}, ["methods: must be a table"]),
    (lambda d: {**d, "methods": {}}, ["methods.A: missing"]),
    (lambda d: {k: v for k, v in d.items() if k != "spec"}, ["not a results"]),
    (lambda d: {**d, "methods": {"A": {"last5_final_distance_per_run": [1.0]}}},
     ["methods.A.last5_final_distance_per_run: must be a list of 2 finite numbers"]),
    (lambda d: {**d, "methods": {"A": {"last5_final_distance_per_run": [1.0, float("nan")]}}},
     ["methods.A.last5_final_distance_per_run"]),
    (lambda d: {**d, "methods": {"A": {"last5_final_distance_per_run": [1.0, True]}}},
     ["methods.A.last5_final_distance_per_run"]),
    (lambda d: {**d, "methods": {"A": {**d["methods"]["A"], "last5_hit_rate_per_run": [0.5, 2.0]}}},
     ["methods.A.last5_hit_rate_per_run: must be a list of 2 rates in [0, 1]"]),
    (lambda d: {**d, "methods": {"A": {**d["methods"]["A"], "first_greedy_hit_episode": [3, "soon"]}}},
     ["methods.A.first_greedy_hit_episode: must be a list of 2 episodes"]),
    (lambda d: {**d, "spec": {**d["spec"], "runs": 0}}, ["runs: must be >= 1, got 0"]),
])
def test_a_damaged_or_incomplete_report_summary_is_one_line_naming_the_file(tmp_path, capsys, damage, words):
    reports = tmp_path / "report"
    path = report_folder(reports, "s", {"A": ("vf_global", {"last5_final_distance_per_run": [1.0, 2.0],
                                                            "last5_hit_rate_per_run": [0.0, 1.0],
                                                            "first_greedy_hit_episode": [None, 4]})}, runs=2)
    report_page(tmp_path, reports)  # as written: fine
    damaged = damage(json.loads(path.read_text()))
    path.write_text(damaged if isinstance(damaged, str) else json.dumps(damaged))
    out = tmp_path / "lb.md"
    assert cli.main(["leaderboard", "--sweeps", str(tmp_path / "none"), "--reports", str(reports),
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and all(w in err for w in words), err
    assert not out.exists()


def test_the_reports_option_names_a_missing_folder_and_the_default_is_the_committed_report(tmp_path, capsys,
                                                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["leaderboard", "--sweeps", "none", "--reports", "nowhere", "--out", "lb.md"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--reports nowhere: no such folder" in err
    report_folder(tmp_path / cli.REPORT_DIR, "s", {"A": ("vf_global", {"last5_final_distance_per_run": [1.0]})},
                  runs=1)
    assert cli.main(["leaderboard", "--sweeps", "none", "--out", "lb.md"]) == 0  # the default: renders/report
    assert "| A | spec |" in (tmp_path / "lb.md").read_text()
    assert cli.main(["leaderboard", "--sweeps", "none", "--no-reports", "--out", "lb2.md"]) == 2  # nothing to show
    assert "no sweep files in none" in capsys.readouterr().err


def test_one_method_name_from_two_sources_is_two_methods_in_the_ranking(tmp_path):
    """The sweep's A (spec 2.0, tuned 0.5) and a report folder's A (1.0): at the spec's settings the report's
    is first, tuned the sweep's: the order does not survive tuning, though the names read the same."""
    reports = tmp_path / "report"
    report_folder(reports, "r", {"A": ("vf_global", {"last5_final_distance_per_run": [1.0, 1.0, 1.0]})}, runs=3)
    sweep = summary("s", [config("confirm/a/spec", "A", [2.0, 2.0, 2.0]),
                          config("confirm/a/alpha_0.1", "A", [0.5, 0.5, 0.5], params={"alpha": 0.1})],
                    {"A": tuned("confirm/a/spec", "confirm/a/alpha_0.1")})
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "s.toml").write_text("")
    (tmp_path / "res" / "s").mkdir(parents=True)
    (tmp_path / "res" / "s" / "sweep.json").write_text(json.dumps(sweep))
    text = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "lb.md", reports_dir=reports).read_text()
    assert f"at the spec's settings: A ({reports / 'r'}) 1.000 < A (s) 2.000\n" in text
    assert f"at its best setting: A (s) 0.500 < A ({reports / 'r'}) 1.000\n" in text
    assert "- The order does not survive tuning.\n" in text
