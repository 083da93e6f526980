"""``snn-arm reproduce``: run the specs of the report's parts, make the figures, write REPORT.md.

A part is a module with ``TITLE``, ``SPEC_GLOB`` (its specs in ``tasks/``: a pattern or a tuple of them), ``figures(out,
specs)`` (figures beyond each experiment's own), ``claims(out, specs)`` (a list of dicts:
``claim``, ``verdict``, ``evidence``, optional ``details``, computed from the result files) and
``section(out, specs, claims)`` (markdown lines); the per-experiment tables and figures are the
same for every part and made here. A part whose rows are per spec may also have
``kept_specs(section_lines, claims, names)``: what an earlier REPORT.md and verdicts.json hold of
the specs ``names`` (whose run files are gone), which its ``claims`` and ``section`` then take as
``kept`` instead of reading their runs. The claims of every part are also written to
``verdicts.json``, a small file the README's tables are generated from.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import time

import numpy as np

from snn_arm import files, runner, suite
from snn_arm import results as results_lib
from snn_arm import spec as spec_lib
from snn_arm.report import baselines, beyond_xor, delayed, thesis

PARTS = {"thesis": thesis, "beyond_xor": beyond_xor, "delayed": delayed}  # the parts of REPORT.md
# Parts with a page of their own beside REPORT.md, written from the specs' summaries alone (so from the
# committed folder, whose run files are not kept): the deep-RL baselines against the SNN specs (BASELINES.md).
PAGES = {"baselines": baselines}
ALL_PARTS = {**PARTS, **PAGES}  # what --part may name
QUICK = {"runs": 3, "episode_scale": 0.25}  # a first look: minutes on 2 cores, not the thesis's settings


def _scaled_ramp(ramp, scale: float, episodes: int) -> list[int]:
    """A beta schedule's [first, last] episodes scaled with the run, still inside it (first < last)."""
    first = min(int(round(ramp[0] * scale)), episodes - 1)
    return [first, min(max(int(round(ramp[1] * scale)), first + 1), episodes)]


def scaled(spec: spec_lib.Spec, runs: int | None, episode_scale: float | None) -> spec_lib.Spec:
    """The spec with another number of runs, or its episodes scaled (at least 1) together with what
    counts in episodes (a beta schedule's ramp); checked again like a spec file."""
    if runs is not None and not (isinstance(runs, int) and runs >= 1):
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    if episode_scale is not None and not (math.isfinite(episode_scale) and episode_scale > 0):
        raise ValueError(f"episode_scale must be a positive number, got {episode_scale!r}")
    changes = {}
    if runs is not None:
        changes["runs"] = runs
    if episode_scale is not None:
        episodes = max(1, int(round(spec.episodes * episode_scale)))
        methods = [dataclasses.replace(m, params={**m.params, "beta_ramp": _scaled_ramp(
            m.params["beta_ramp"], episode_scale, episodes)}) if "beta_ramp" in m.params else m for m in spec.methods]
        changes.update(episodes=episodes, eval_every=max(1, episodes // 100), methods=methods)
    return spec_lib.Spec.from_dict(dataclasses.replace(spec, **changes).to_dict())


def find_specs(tasks_dir, part: str = "thesis") -> list[pathlib.Path]:
    """The spec files of a part, in the thesis's figure order."""
    globs = ALL_PARTS[part].SPEC_GLOB
    globs = (globs,) if isinstance(globs, str) else globs
    paths = sorted({p for glob in globs for p in pathlib.Path(tasks_dir).glob(glob)}, key=_figure_order)
    if not paths:
        raise FileNotFoundError(f"no specs in {tasks_dir}/{'|'.join(globs)}: run from the repository root or pass "
                                "--tasks")
    return paths


def _figure_order(path: pathlib.Path):
    # The thesis's order: by figure number (fig5_12 after fig5_7), then by name.
    numbers = [int(n) for n in path.stem.split("_")[1:3] if n.isdigit()]
    return numbers, path.stem


def reproduce(out, tasks_dir="tasks", parts=("thesis",), quick=False, runs=None, episode_scale=None,
              workers=None, resume=False, progress_bar=True) -> pathlib.Path:
    """Runs the specs of ``parts`` into ``out/<spec>``, makes the figures, writes ``out/REPORT.md``
    (with every part that has results in ``out``) when a part of it ran, and each page of ``PAGES``
    that ran (BASELINES.md); returns REPORT.md's path when it was written, else the page's."""
    from snn_arm import plots

    out = pathlib.Path(out)
    unknown = [p for p in parts if p not in ALL_PARTS]
    if unknown or not parts:
        raise ValueError(f"unknown report part {(unknown or [''])[0]!r}; valid parts: {', '.join(ALL_PARTS)}")
    if quick:
        runs = QUICK["runs"] if runs is None else runs
        episode_scale = QUICK["episode_scale"] if episode_scale is None else episode_scale
    started = time.perf_counter()
    todo = {part: [scaled(spec_lib.load_spec(p), runs, episode_scale) for p in find_specs(tasks_dir, part)]
            for part in parts}  # every spec checked before any work
    for part, specs in todo.items():
        for spec in specs:
            runner.run_spec(spec, out / spec.name, workers=workers, resume=resume, progress_bar=progress_bar)
        for spec in specs:
            plots.make_figures(out / spec.name)
        ALL_PARTS[part].figures(out, specs)
    report_md = (write_report(out, tasks_dir, reproduce_seconds=time.perf_counter() - started)
                 if any(part in PARTS for part in parts) else None)
    # after the report: a page judges the report's missed targets from the verdicts.json just written
    pages = [PAGES[part].write(out, tasks_dir) for part in parts if part in PAGES]
    return report_md or pages[-1]


# --- the report ----------------------------------------------------------------------

def _fmt_hits(hits):
    return ", ".join("-" if h is None else str(h) for h in hits)


def _results(folder: pathlib.Path) -> dict:
    return files.read_json(folder / "results.json", "results file")


def stored_spec(out: pathlib.Path, name: str) -> spec_lib.Spec | None:
    """The spec of a results folder's summary, or None when it has none (not run, or unfinished)."""
    folder = pathlib.Path(out) / name
    if not (folder / "results.json").exists():
        return None
    return results_lib.summary_spec(folder)


def _label(run: list, declared: dict) -> str:
    """Whether the specs ran with their own runs and episodes, or scaled down (and which, how)."""
    scaled = [s for s in run if (s.runs, s.episodes) != (declared[s.name].runs, declared[s.name].episodes)]
    if not scaled:
        return "Full run with the specs' own settings"
    what = ", ".join(f"{s.name} {s.runs} x {s.episodes}" for s in run if s in scaled) + " runs x episodes"
    if len(scaled) == len(run):
        return f"QUICK RUN: a scaled-down first look ({what}), not the specs' own settings"
    return (f"PARTIAL RUN: {len(run) - len(scaled)} of {len(run)} specs with their own settings; scaled down: {what} "
            "(the specs declare more)")


def experiment_section(out: pathlib.Path, spec: spec_lib.Spec) -> list[str]:
    """One experiment's table (per method) and its figures, as markdown lines."""
    folder = out / spec.name
    res = _results(folder)
    lines = [f"### Figure {spec.figure}: {spec.title}" if spec.figure else f"### {spec.title}", "",
             f"`{spec.name}`: {spec.runs} runs x {spec.episodes} episodes, seed {spec.seed}.", ""]
    by_return = suite.score(spec.domain) == "return"  # dm_control's tasks: no target cell to hit, no walls
    if by_return:
        lines += ["| method | hyperparameters | return | wall time per run |", "|---|---|---|---|"]
    else:
        lines += ["| method | hyperparameters | final distance | sampled hit rate | wall-hit rate | "
                  "first greedy hit per run | wall time per run |", "|---|---|---|---|---|---|---|"]
    for name, m in res["methods"].items():
        params = ", ".join(f"{k} {v}" for k, v in m["params"].items())
        wall = f"{np.mean(m['wall_time_per_run']):.1f} s"
        if by_return:
            lines.append(f"| {name} | {params} | {m['last5_return_mean']:.1f} +- {m['last5_return_std']:.1f} "
                         f"| {wall} |")
        else:
            lines.append(
                f"| {name} | {params} | {m['last5_final_distance_mean']:.3f} +- {m['last5_final_distance_std']:.3f} "
                f"| {m['last5_hit_rate_mean']:.1%} | {m['last5_wall_hit_rate_mean']:.1%} "
                f"| {_fmt_hits(m['first_greedy_hit_episode'])} | {wall} |")
    lines.append("")
    # The learning curves first: they are what the table summarises.
    pngs = sorted(folder.glob("figures/*.png"), key=lambda p: (p.stem != "learning_curves", p.stem))
    for png in pngs:
        lines.append(f"![{png.stem}]({png.relative_to(out).as_posix()})")
    lines.append("")
    return lines


def _earlier(out: pathlib.Path) -> dict[str, tuple[list[str], dict]]:
    """{part: (its section, from its title to the next part's; its verdicts)} as REPORT.md and
    verdicts.json in ``out`` hold them (empty when either is not there)."""
    report, verdicts = out / "REPORT.md", out / "verdicts.json"
    if not (report.exists() and verdicts.exists()):
        return {}
    stored = files.read_json(verdicts, "verdicts file")
    lines = report.read_text().split("\n")
    titles = {f"## {part.TITLE}": n for n, part in PARTS.items()}
    starts = [i for i, line in enumerate(lines) if line in titles] + [len(lines)]
    return {titles[lines[i]]: (lines[i:j], stored[titles[lines[i]]])
            for i, j in zip(starts, starts[1:]) if titles[lines[i]] in stored}


def write_report(out, tasks_dir="tasks", reproduce_seconds: float | None = None) -> pathlib.Path:
    """REPORT.md over every part with results in ``out`` (the specs as they were run, from their
    spec.json; compared with ``tasks_dir`` for the label).

    A committed report folder keeps summaries, not run files: a part none of whose specs has run
    files keeps its section and verdicts as they were written from the runs; a part with rows per
    spec (``kept_specs``) keeps those of the specs without run files and makes the rest anew.
    Anything else without its run files is an unfinished run, named by the error."""
    out = pathlib.Path(out)
    body, shown, verdicts, kept = [], [], {}, []
    earlier = _earlier(out)
    for name, part in PARTS.items():
        try:
            paths = find_specs(tasks_dir, name)
        except FileNotFoundError:
            continue  # a tasks folder without this part's specs (e.g. a copy of the thesis's alone)
        declared = {d.name: d for d in (spec_lib.load_spec(p) for p in paths)}
        specs = [s for s in (stored_spec(out, n) for n in declared) if s is not None]
        if not specs:
            continue
        shown += specs
        gone = [s.name for s in specs if not (out / s.name / results_lib.RUNS).exists()]
        previous = earlier.get(name) if gone else None
        per_spec = hasattr(part, "kept_specs")  # rows per spec: those of the specs without run files are kept
        if previous is not None and len(gone) == len(specs) and not per_spec:
            body += previous[0]
            verdicts[name] = previous[1]
            kept.append(name)
            continue
        extra = {}
        if per_spec:
            extra["kept"] = part.kept_specs(previous[0], previous[1]["claims"], gone) if previous else {}
            if extra["kept"]:
                named = (f"all {len(specs)} specs" if len(extra["kept"]) == len(specs)
                         else f"{len(extra['kept'])} of {len(specs)} specs ({', '.join(extra['kept'])})")
                kept.append(f"{name}'s rows read from runs, {named}")
        missing = [n for n in declared if n not in {s.name for s in specs}]
        label = _label(specs, declared) + (f"; not run yet: {', '.join(missing)}" if missing else "")
        verdicts[name] = {"label": label, "claims": part.claims(out, specs, **extra)}
        body += [f"## {part.TITLE}", "", f"> {verdicts[name]['label']}", ""]
        body += part.section(out, specs, verdicts[name]["claims"], **extra)
        for spec in specs:
            body += experiment_section(out, spec)
    if not shown:
        raise FileNotFoundError(f"no results in {out} for any report part ({', '.join(PARTS)})")
    run_seconds = sum(_results(out / s.name)["wall_time"] for s in shown)
    this = "" if reproduce_seconds is None else f"; this invocation, figures included: {reproduce_seconds / 60:.1f} min"
    if kept:
        this += f". Kept as written before from run files that this folder does not hold: {'; '.join(kept)}"
    lines = ["# snn-arm on MuJoCo physics: the report", "",
             f"Wall time of the runs: {run_seconds / 60:.1f} min (every spec, every invocation, "
             f"{os.cpu_count()} cores){this}", "",
             "Final distance: Euclidean distance of the end effector to the target at the end of the episode "
             "(reach, in link lengths) or the BFS distance of its cell (navigate, in cells), averaged over the "
             "last 5 % of each run's episodes; mean +- std over runs. *First greedy hit*: the first "
             "evaluation (every `eval_every` episodes) at which the greedy policy hit the target in every "
             "evaluation episode, per run ('-': never).", ""] + body
    files.write_json(out / "verdicts.json", verdicts, indent=1)
    path = out / "REPORT.md"
    files.atomic_write(path, lambda f: f.write("\n".join(lines).encode()))
    return path
