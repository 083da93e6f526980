"""``snn-arm leaderboard``: per task, every method at its spec's setting and at its best setting
from a sweep, with 95 % confidence intervals, made from the sweeps' summaries (``sweep.json``,
see ``snn_arm.sweep``) alone - nothing is re-run. The report's spec folders (``--reports``, by default the
committed ``renders/report``: ``report_folders``) and run folders given with ``--runs`` (``snn-arm run``'s,
or an agent's recorded by ``snn_arm.gym.Recorder``) add a row per method at its one setting (role
``spec``), beside the sweeps' rows of the same task and budget (``folder_summary``), made from their
summaries (``results.json``): a report folder's without its run files, which are not committed.

Per row: the mean over runs of the sweep's metric (final distance or return over the last 5 % of
episodes) with a bootstrap interval; the success rate - runs whose final greedy policy hits the
target in every evaluation episode and whose sampled episodes hit at least ``HIT_CONSTANTLY`` of
the time over the last 5 % - with Wilson's interval (from a summary alone, which lacks the final greedy
hit rate: a greedy hit at some evaluation, ``SUMMARY_MARK``); the median episode of the first greedy hit;
the hyperparameters; how many runs the row rests on.

Rows of a sweep with ``[confirm]`` come from its confirmation stage: the best setting was chosen
on the grid stage's seeds and is reported on fresh ones, beside the spec's setting on the same
fresh seeds. Rows on the same task, seed and runs met the same task states run by run (the
task's seed depends on the spec seed and the run only), so two methods are compared by the
bootstrap interval of their per-run differences (a paired comparison).

Across tasks (``snn_arm.aggregate``, at the top of the page with its figure): every run's score
normalised on its task (0 = the random policy's mean, measured by ``snn-arm random-policy``; 1 = the
task's target), aggregated per family (``plugins.family``) and per method with rliable.
"""

from __future__ import annotations

import fnmatch
import math
import pathlib
import re
import shlex

import numpy as np

from snn_arm import aggregate, files, results, stats, suite
from snn_arm import spec as spec_lib
from snn_arm.learners import plugins
from snn_arm.report.thesis import HIT_CONSTANTLY
from snn_arm.sweep import METRICS, SUMMARY_FILE, read_summary

FIGURE_SUFFIX = ".png"


def figure_order(name: str):
    """Sort key of a sweep's name: fig5_12 after fig5_7 (numbers compared as numbers)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def load(sweeps_dir, results_dir, required: bool = True) -> tuple[list[dict], list[str], list[tuple[str, str]]]:
    """The summaries of the sweeps in ``sweeps_dir`` that have finished in ``results_dir/<sweep>``
    (in figure order), the names of those not started, and of those in progress with how far each got.
    ``required``: no sweep file is an error (else: no sweeps)."""
    paths = sorted(pathlib.Path(sweeps_dir).glob("*.toml"), key=lambda p: figure_order(p.stem))
    if not paths and required:
        raise FileNotFoundError(f"no sweep files in {sweeps_dir}: run from the repository root or pass --sweeps")
    found, missing, running = [], [], []
    for path in paths:
        if not spec_lib.FILE_NAME.fullmatch(path.stem):
            raise ValueError(f"{path}: a sweep's name (its file's name) must be letters, digits, '_', '.' or '-'")
        summary = pathlib.Path(results_dir) / path.stem / SUMMARY_FILE
        data = read_summary(summary) if summary.exists() else None
        if data is None:
            missing.append(path.stem)
        elif data.get("status") != "finished":
            running.append((path.stem, progress(data)))
        else:
            found.append(data)
    return found, missing, running


def progress(data: dict) -> str:
    """How far an unfinished sweep got, from its summary: its finished configurations, and the
    confirmation stage when the whole grid is done but no confirmation has finished yet."""
    grid = data["sweep"]["configurations"]
    done = [c["folder"] for c in data.get("configurations", [])]
    in_grid = sum(f in grid for f in done)
    text = f"{in_grid} of {len(grid)} grid configurations"
    if len(done) > in_grid:
        return text + f" and {len(done) - in_grid} of the confirmation stage finished"
    if in_grid == len(grid) and data["sweep"].get("confirm"):
        return text + " finished, the confirmation stage on fresh seeds not yet"
    return text + " finished"


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# What a run folder's summary (results.json, ``results.summarise``) holds per method and run, as the
# leaderboard reads it: (key in results.json, key of the row's per-run lists, a value's check, what it must be,
# required). Without an optional list the row shows "-" where it would be used.
SUMMARY_LISTS = (
    ("last5_{metric}_per_run", "{metric}", _number, "finite numbers", True),
    ("last5_hit_rate_per_run", "hit_rate", lambda v: _number(v) and 0 <= v <= 1, "rates in [0, 1]", False),
    ("first_greedy_hit_episode", "first_greedy_hit",
     lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool) and v >= 0),
     "episodes (integers >= 0) or null", False),
)


def _summary_per_run(path: pathlib.Path, stored, method, runs: int, metric: str) -> dict:
    """A method's per-run lists of a results.json (``SUMMARY_LISTS``); ValueError naming the file and field."""
    where = f"{path}: methods.{method.name}"
    m = stored.get(method.name)
    if not isinstance(m, dict):
        raise ValueError(f"{where}: missing: the summary must hold every method of its spec, as snn-arm's summary "
                         "(results.summarise) writes it")
    per_run = {}
    for key, name, ok, what, required in SUMMARY_LISTS:
        key, name = key.format(metric=metric), name.format(metric=metric)
        value = m.get(key)
        if value is None and not required:
            continue
        if not (isinstance(value, list) and len(value) == runs and all(ok(v) for v in value)):
            raise ValueError(f"{where}.{key}: must be a list of {runs} {what}, one per run, as snn-arm's summary "
                             "(results.summarise) writes it")
        per_run[name] = value
    return per_run


def folder_summary(folder, run_files: bool = True) -> dict:
    """A finished run folder (``snn-arm run``'s, or an agent's recorded by ``snn_arm.gym.Recorder``) as a
    sweep's summary in which each method is one configuration, its spec's setting: its rows are made
    as a sweep's, from the numbers ``results.json`` holds (the same ones a sweep's summary copies).
    ``run_files``: also read the run files for each run's final greedy hit rate (``--runs``); without them (a
    report folder, whose run files are not committed) a row's success is the summary's (``row``)."""
    out = pathlib.Path(folder)
    path = out / "results.json"
    if not path.exists():
        raise FileNotFoundError(f"--runs {out}: no results.json, so not a finished run folder (its runs are "
                                f"unfinished or diverged: snn-arm plot {shlex.quote(str(out))} says which)")
    data = files.read_json(path, "results file")
    try:
        spec = results.summary_spec(out)
    except ValueError as error:  # a spec's own check names the field, not always the file
        raise ValueError(str(error) if str(path) in str(error) else f"{path}: spec: {error}") from None
    stored = data.get("methods") if isinstance(data, dict) else None
    if not isinstance(stored, dict):
        raise ValueError(f"{path}: methods: must be a table of the spec's methods, as snn-arm's summary "
                         "(results.summarise) writes it")
    metric = suite.score(spec.domain)
    configurations, methods = [], {}
    for method in spec.methods:
        per_run = _summary_per_run(path, stored, method, spec.runs, metric)
        if run_files:  # checked against the spec; the final greedy hit rate
            per_run["final_greedy_hit_rate"] = [float(r["eval_hit_rate"][-1])
                                                for r in results.load_runs(out, spec, method)]
        configurations.append({"method": method.name, "learner": method.learner, "folder": method.slug,
                               "params": method.params,
                               "runs": spec.runs, "seed": spec.seed, "episodes": spec.episodes, "status": "done",
                               "per_run": per_run})
        methods[method.name] = {"spec": method.slug, "best": None}
    return {"sweep": {"name": str(out), "metric": metric, "spec": spec.to_dict()}, "status": "finished",
            "methods": methods, "configurations": configurations}


def report_parts(folders) -> list[str]:
    """The parts of the report (``snn-arm reproduce --part``) whose specs made these report folders."""
    from snn_arm import report

    parts = {**report.PARTS, **report.PAGES}
    globs = {name: (part.SPEC_GLOB,) if isinstance(part.SPEC_GLOB, str) else part.SPEC_GLOB
             for name, part in parts.items()}
    return [name for name in parts
            if any(fnmatch.fnmatchcase(f"{f.name}.toml", g) for f in folders for g in globs[name])]


def report_folders(reports_dir) -> list[pathlib.Path]:
    """The folders of ``reports_dir`` that hold a summary (``results.json``), in figure order: ``snn-arm
    reproduce``'s spec folders, whose summaries are committed without their run files. A folder without one is
    unfinished (``snn-arm plot`` says how far it got) and gives no rows."""
    reports_dir = pathlib.Path(reports_dir)
    if not reports_dir.is_dir():
        raise FileNotFoundError(f"--reports {reports_dir}: no such folder (the report's folder, as `snn-arm reproduce "
                                "--out` made it)")
    return sorted((p.parent for p in reports_dir.glob("*/results.json")), key=lambda p: figure_order(p.name))


# --- rows ----------------------------------------------------------------------------

def _params_text(params: dict) -> str:
    parts = []
    for key, value in params.items():
        if isinstance(value, dict):
            parts += [f"{key}.{k} {v}" for k, v in value.items()]
        else:
            parts.append(f"{key} {value}")
    return ", ".join(parts)


def median_first_hit(first_hits: list) -> float:
    """The median over runs of the first greedy hit's episode; a run that never hit counts as
    later than any (so the median is inf when half the runs or more never hit)."""
    return float(np.median([np.inf if h is None else h for h in first_hits]))


def _learner(summary: dict, c: dict) -> str:
    """The learner of a configuration: its own entry (a sweep's summary writes one), else its spec method's."""
    if isinstance(c.get("learner"), str):
        return c["learner"]
    methods = summary["sweep"]["spec"].get("methods")
    found = [m.get("learner") for m in methods if isinstance(m, dict) and m.get("name") == c["method"]] \
        if isinstance(methods, list) else []
    return found[0] if found and isinstance(found[0], str) else "unknown"


def row(summary: dict, folder: str, role: str) -> dict:
    """One leaderboard row: a configuration of a sweep's summary and its statistics."""
    c = next(c for c in summary["configurations"] if c["folder"] == folder)
    metric = summary["sweep"]["metric"]
    spec = summary["sweep"]["spec"]
    learner = _learner(summary, c)
    entry = {"sweep": summary["sweep"]["name"], "method": c["method"], "learner": learner,
             "family": plugins.family(learner), "role": role, "folder": folder,
             "params": _params_text(c["params"]), "runs": c["runs"], "seed": c["seed"], "episodes": c["episodes"],
             "task": aggregate.task_key(spec["domain"], spec["task"], spec["task_kwargs"]),
             "metric": metric, "status": c["status"]}
    if c["status"] != "done":
        return {**entry, "diverged": len(c["diverged"])}
    per_run = c["per_run"]
    values = np.array(per_run[metric], float)
    entry = {**entry, "values": values, "mean_ci": stats.bootstrap_ci(values), "success": None, "first_hit": None,
             "first_hits": per_run.get("first_greedy_hit")}
    greedy = per_run.get("final_greedy_hit_rate")
    if greedy is None and entry["first_hits"] is not None:  # a summary alone: a greedy hit at some evaluation
        greedy = [0.0 if h is None else 1.0 for h in entry["first_hits"]]
        entry["success_from"] = "summary"
    if greedy is not None and "hit_rate" in per_run:
        success = sum(g >= 1.0 and sampled >= HIT_CONSTANTLY for g, sampled in zip(greedy, per_run["hit_rate"]))
        entry.update(success=success, success_ci=stats.wilson_ci(success, len(values)))
    if entry["first_hits"] is not None:
        entry.update(first_hit=median_first_hit(entry["first_hits"]),
                     hit_runs=sum(h is not None for h in entry["first_hits"]))
    return entry


def rows(summary: dict) -> list[dict]:
    """Per method of a sweep its spec row and (when tuned) its best row; one row when they coincide."""
    found = []
    for name, m in summary["methods"].items():
        if m["spec"] is not None:
            found.append(row(summary, m["spec"], "spec = best" if m["best"] == m["spec"] else "spec"))
        if m["best"] is not None and m["best"] != m["spec"]:
            found.append(row(summary, m["best"], "best"))
        for r in found:
            if r["method"] == name and r["role"] != "spec":
                r["chosen_from"] = (m["grid_configurations"], m["best_on_its_selection_seeds"])
    return found


def paired_difference(a: dict, b: dict):
    """(mean, low, high) of a's metric minus b's, run by run, when both rows met the same task
    states (same task, seed, runs and episodes); None otherwise."""
    same = all(a[k] == b[k] for k in ("task", "seed", "runs", "episodes"))
    if not same or a["status"] != "done" or b["status"] != "done":
        return None
    return stats.bootstrap_ci(a["values"] - b["values"])


# --- the page ------------------------------------------------------------------------

def _fmt_first_hit(r) -> str:
    if r["first_hit"] is None:
        return "-"
    if r["hit_runs"] == 0:
        return f"never (0/{r['runs']} runs)"
    if not np.isfinite(r["first_hit"]):
        return f"- (only {r['hit_runs']}/{r['runs']} runs hit)"
    return f"{r['first_hit']:.0f} ({r['hit_runs']}/{r['runs']} runs hit)"


def _role_text(r) -> str:
    if "chosen_from" not in r:
        return r["role"]
    n, same_seeds = r["chosen_from"]
    where = "reported on the seeds it was chosen on: optimistic" if same_seeds else "confirmed on fresh seeds"
    return f"{r['role']} of {n} ({where})"


def label(r: dict, section: list[dict], short: bool = False) -> str:
    """A row's method, with its source when another source in the section has a method of that name
    (``short``: a folder by its last two parts, as in a figure)."""
    twice = any(s["method"] == r["method"] and s["sweep"] != r["sweep"] for s in section)
    source = "/".join(pathlib.PurePath(r["sweep"]).parts[-2:]) if short else r["sweep"]
    return f"{r['method']} ({source})" if twice else r["method"]


def _ranking(section: list[dict], pick) -> list[dict]:
    """The methods of a section in order of their (picked) row's mean, best first."""
    by_method = {}
    for r in section:
        by_method.setdefault((r["sweep"], r["method"]), []).append(r)
    chosen = [pick(rs) for rs in by_method.values()]
    chosen = [r for r in chosen if r is not None and r["status"] == "done"]
    sign = METRICS[section[0]["metric"]]
    return sorted(chosen, key=lambda r: -sign * r["mean_ci"][0])


def _spec_pick(rs):
    return next((r for r in rs if r["role"].startswith("spec")), None)


def _best_pick(rs):
    return next((r for r in rs if r["role"] in ("best", "spec = best")), _spec_pick(rs))


def _compare(a: dict, b: dict, what: str) -> str:
    d = paired_difference(a, b)
    if d is None:
        return f"- {what}: not on the same seeds, no paired comparison"
    separated = d[1] > 0 or d[2] < 0
    return (f"- {what}, run by run: {stats.fmt_ci(*d)} - "
            + ("separated: the interval excludes 0" if separated else "not separated: the interval holds 0"))


def ranking_lines(section: list[dict]) -> list[str]:
    """Per tuned method, its best minus its spec setting; then, with two methods or more, does the
    ranking at the spec's settings survive tuning? Both orders, and for each pair of neighbours in
    the tuned order the paired difference's interval. A section no sweep tunes (run and report folders'
    rows): the order at the spec's settings and its neighbours' paired differences."""
    metric = section[0]["metric"].replace("_", " ")
    lines = []
    for r in section:
        if r["role"] == "best" and r["status"] == "done":
            spec = next((s for s in section if s["sweep"] == r["sweep"] and s["method"] == r["method"]
                         and s["role"] == "spec" and s["status"] == "done"), None)
            if spec is not None:
                lines.append(_compare(r, spec, f"{r['method']}, best minus spec setting"))
    spec_order, tuned_order = _ranking(section, _spec_pick), _ranking(section, _best_pick)
    if len(tuned_order) < 2:
        return lines

    def order(rs):
        return (" < " if METRICS[section[0]["metric"]] < 0 else " > ").join(
            f"{label(r, section)} {r['mean_ci'][0]:.3f}" for r in rs)

    def neighbours(rs, what):
        return [_compare(a, b, f"{label(a, section)} minus {label(b, section)} ({what})") for a, b in zip(rs, rs[1:])]

    lines.append(f"- Ranking by mean {metric}, best first, at the spec's settings: {order(spec_order)}")
    if not any(r["role"] in ("best", "spec = best") for r in section):
        return lines + neighbours(spec_order, "spec settings")
    same = [(r["sweep"], r["method"]) for r in spec_order] == [(r["sweep"], r["method"]) for r in tuned_order]
    lines += [f"- ... with every tuned method at its best setting: {order(tuned_order)}",
              f"- The order {'survives' if same else 'does not survive'} tuning."]
    return lines + neighbours(tuned_order, "tuned")


def _same_runs(a: dict, b: dict) -> bool:
    """Two rows of one configuration on the same runs (two folders holding the same method, seed and runs)."""
    keys = ("method", "learner", "params", "seed", "runs", "episodes", "status", "role")
    return (all(a[k] == b[k] for k in keys) and a["status"] == "done" and np.array_equal(a["values"], b["values"])
            and a["first_hits"] == b["first_hits"] and a["success"] == b["success"])


def _sections(summaries) -> dict:
    """Rows by (task, episodes): a method is ranked only against methods trained as long. Sections in the order
    they first come, those of one domain together."""
    sections: dict = {}
    for summary in summaries:
        for r in rows(summary):
            section = sections.setdefault((r["task"], r["episodes"]), [])
            same = next((s for s in section if _same_runs(s, r)), None)
            if same is None:
                section.append({**r, "also": []})
            else:  # the same runs in another folder: one row, naming both
                same["also"].append(r["sweep"])
    domains = list(dict.fromkeys(key[0][0] for key in sections))  # in the order they first come
    return dict(sorted(sections.items(), key=lambda kv: domains.index(kv[0][0][0])))


def _task_title(section_key) -> str:
    key, episodes = section_key
    return cell(f"{aggregate.task_text(key)}, {episodes} episodes")


def cell(text) -> str:
    """Text from a file as one markdown table cell: never markup (HTML, a cell break, a new line)."""
    text = str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"\s+", " ", text.replace("|", "\\|").replace("`", "\\`"))


SUMMARY_MARK = "†"  # a success counted from a summary alone (``row``)


def _fmt_success(r) -> str:
    if r["success"] is None:
        return "-"
    mark = f" {SUMMARY_MARK}" if r.get("success_from") == "summary" else ""
    return f"{r['success']}/{r['runs']} = {stats.fmt_ci(*r['success_ci'], percent=True)}{mark}"


def table_lines(section: list[dict]) -> list[str]:
    metric = section[0]["metric"]
    lines = [f"| method | setting | hyperparameters | runs x episodes (seed) | {metric.replace('_', ' ')} [95 % CI] | "
             "success [95 % CI] | median first greedy hit | source | family |", "|---|---|---|---|---|---|---|---|---|"]
    for r in section:
        head = (f"| {cell(r['method'])} | {_role_text(r)} | {cell(r['params'])} | {r['runs']} x {r['episodes']} "
                f"({r['seed']}) |")
        source = cell(", ".join([r["sweep"], *r.get("also", [])]))
        if r["status"] != "done":
            lines.append(f"{head} diverged in {r['diverged']} of {r['runs']} runs | - | - | {source} | "
                         f"{r['family']} |")
            continue
        lines.append(f"{head} {stats.fmt_ci(*r['mean_ci'])} | {_fmt_success(r)} | {_fmt_first_hit(r)} | {source} | "
                     f"{r['family']} |")
    return lines


def figure(sections: dict, path: pathlib.Path) -> pathlib.Path:
    """Per task and budget a panel: every method's mean metric with its interval, at the spec's setting (open)
    and at its best (filled)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(sections)
    fig, axes = plt.subplots(n, 1, figsize=(11, 0.6 + 0.45 * sum(len(s) for s in sections.values()) + 0.7 * n),
                             squeeze=False, gridspec_kw={"height_ratios": [len(s) for s in sections.values()]})
    for ax, (task, section) in zip(axes[:, 0], sections.items()):
        done = [r for r in section if r["status"] == "done"]
        labels = []
        for y, r in enumerate(done):
            mean, low, high = r["mean_ci"]
            filled = r["role"] != "spec"
            ax.errorbar(mean, y, xerr=[[mean - low], [high - mean]], fmt="o", capsize=3, color="C0" if filled else "C1",
                        markerfacecolor="C0" if filled else "white")
            labels.append(f"{label(r, done, short=True)} ({r['role']})")
        ax.set_yticks(range(len(done)), labels)
        ax.invert_yaxis()
        ax.set_title(f"{aggregate.task_text(task[0])}, {task[1]} episodes", fontsize=9)
        ax.set_xlabel(f"{section[0]['metric'].replace('_', ' ')} over the last 5 % (mean, 95 % CI)")
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    files.atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100))
    plt.close(fig)
    return path


def inputs(sweeps_dir, results_dir, run_folders=(), reports_dir=None) -> dict:
    """What the board is made of: {"sweeps": the finished sweeps' summaries, "folders": the run folders' and then
    the report folders' (``report_folders``) as summaries, "missing" and "running": the sweeps not run yet and in
    progress (``load``)}; FileNotFoundError when there is nothing to show."""
    folders = [folder_summary(folder) for folder in run_folders]  # every folder checked before any work
    if reports_dir is not None:
        folders += [folder_summary(folder, run_files=False) for folder in report_folders(reports_dir)]
    summaries, missing, running = load(sweeps_dir, results_dir, required=not folders)
    if not summaries and not folders:
        names = ", ".join(missing + [name for name, _ in running])
        raise FileNotFoundError(f"no finished sweep in {results_dir} for the sweeps of {sweeps_dir} ({names}); run "
                                f"`snn-arm sweep {sweeps_dir}/<name>.toml --out {results_dir}/<name>` first")
    return {"sweeps": summaries, "folders": folders, "missing": missing, "running": running}


def board_tasks(sweeps_dir, results_dir, run_folders=(), reports_dir=None) -> list[tuple[str, str, dict]]:
    """The tasks on the board ((domain, task, task_kwargs), each once): what ``snn-arm random-policy`` measures."""
    found: dict = {}
    given = inputs(sweeps_dir, results_dir, run_folders, reports_dir)
    for s in given["sweeps"] + given["folders"]:
        spec = s["sweep"]["spec"]
        found.setdefault(aggregate.task_key(spec["domain"], spec["task"], spec["task_kwargs"]),
                         (spec["domain"], spec["task"], spec["task_kwargs"]))
    return list(found.values())


def arguments(sweeps_dir, results_dir, run_folders, reports_dir=None) -> str:
    q = shlex.quote  # shell words, whatever the folders are called
    runs = "".join(f" {q(str(folder))}" for folder in run_folders)
    return (f"--sweeps {q(str(sweeps_dir))} --results {q(str(results_dir))}" + (f" --runs{runs}" if runs else "")
            + ("" if reports_dir is None else f" --reports {q(str(reports_dir))}"))


def write(sweeps_dir, results_dir, out, run_folders=(), random_file=None, reports_dir=None) -> pathlib.Path:
    """Writes the leaderboard (markdown) to ``out`` and its figures beside it; returns ``out``. The methods
    of ``run_folders`` (``folder_summary``) and of the report folders in ``reports_dir`` (``report_folders``;
    None: none) are rows beside the sweeps' of the same task. The aggregate across tasks normalises by the
    random policy's means in ``random_file`` (``aggregate.write_random``; None: no aggregate)."""
    out = pathlib.Path(out)
    given = inputs(sweeps_dir, results_dir, run_folders, reports_dir)
    summaries, missing, running = given["sweeps"], given["missing"], given["running"]
    found = summaries + given["folders"]
    randoms = {} if random_file is None else aggregate.read_random(random_file)
    sections = _sections(found)
    across = aggregate.summarise(sections, randoms)
    picture = figure(sections, out.with_suffix(FIGURE_SUFFIX))
    lines = ["# snn-arm leaderboard", "",
             "Every method per task (and training budget) at its spec's setting and at its best setting from a sweep "
             f"(`{sweeps_dir}/*.toml`), made from the sweeps' summaries in `{results_dir}`"
             + ("" if reports_dir is None else f" and the report's spec folders' summaries in `{reports_dir}` (each "
                "method at its spec's setting)")
             + " by `snn-arm leaderboard`; first, all tasks at once. Each method's family "
             "(`snn_arm.learners.plugins.family`): "
             + "; ".join(f"*{name}*: {', '.join(members)}" for name, members in plugins.FAMILIES.items())
             + f"; *{plugins.OTHER}*: any other learner.", ""]
    if across["tasks"]:
        aggregate_picture = aggregate.figure(across, out.with_name(out.stem + aggregate.FIGURE_SUFFIX))
        lines += aggregate.lines(across, _task_title, aggregate_picture.name, random_file)
    elif random_file is not None:
        lines += ["## Across tasks", "", f"No task of the board has a random-policy mean in `{random_file}`, so no "
                  "normalised score: `snn-arm random-policy` with the leaderboard's inputs measures them.", ""]
    lines += ["## Per task", "",
              "Mean over runs of the final distance (or return) over the last 5 % of each run's episodes, with a "
              "bootstrap 95 % interval. *Success*: runs whose final greedy policy hits the target in every "
              f"evaluation episode and whose sampled episodes hit at least {HIT_CONSTANTLY:.0%} of the time over the "
              "last 5 %, with Wilson's 95 % interval. *Median first greedy hit*: the median over runs of the first "
              "evaluation episode at which the greedy policy hit in every evaluation episode (a run that never did "
              "counts as later than any). *best of N (confirmed on fresh seeds)*: chosen among N configurations on "
              "the sweep's seeds, then run again with the confirmation seed beside the spec's setting, so that "
              "neither row is measured on the seeds it was chosen on. Each row says how many runs it rests on."
              + (" Rows whose source is a folder come from its summary (`results.json`), each method at its spec's "
                 "setting: a run folder's (`--runs`) with its run files, a report folder's (`--reports`) without them. "
                 f"{SUMMARY_MARK}: success counted from a summary alone, which does not hold the final greedy hit "
                 "rate: the greedy policy hit in every evaluation episode at some evaluation (its first greedy hit), "
                 "not necessarily at the last, so an upper bound on the success above. The same runs in two folders "
                 "(one method, setting, seed, runs and numbers) are one row naming both."
                 if given["folders"] else ""), "",
              f"![leaderboard]({picture.name})", ""]
    for task, section in sections.items():
        lines += [f"## {_task_title(task)}", ""] + table_lines(section) + [""] + ranking_lines(section) + [""]
    if running:
        lines += ["In progress (to continue, rerun with `--resume`): "
                  + ", ".join(f"`{name}` ({how})" for name, how in running), ""]
    if missing:
        lines += ["Not run yet: " + ", ".join(f"`{m}`" for m in missing), ""]
    lines += ["Made by:", "", "```sh"]
    q = shlex.quote  # shell words, whatever the folders are called
    lines += [f"snn-arm sweep {q(f'{sweeps_dir}/{name}.toml')} --out {q(f'{results_dir}/{name}')}"
              for name in (s["sweep"]["name"] for s in summaries)]
    parts = [] if reports_dir is None else report_parts(report_folders(reports_dir))
    if parts:
        lines.append("snn-arm reproduce " + " ".join(f"--part {p}" for p in parts) + f" --out {q(str(reports_dir))}")
    given = arguments(sweeps_dir, results_dir, run_folders, reports_dir)
    if random_file is not None:
        lines.append(f"snn-arm random-policy {given} --out {q(str(random_file))}")
    lines += [f"snn-arm leaderboard {given} --out {q(str(out))}"
              + ("" if random_file is None else f" --random {q(str(random_file))}"), "```", ""]
    files.atomic_write(out, lambda f: f.write("\n".join(lines).encode()))
    return out
