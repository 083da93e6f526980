"""The result tables of the README, docs/results.md and docs/experiments.md, generated from committed result
files (never typed by hand).

    python -m snn_arm.readme           # rewrite the generated blocks of every page in PAGES
    python -m snn_arm.readme --check   # exit 1 if any block differs from what the files say

A block sits between ``<!-- begin generated: NAME -->`` and ``<!-- end generated: NAME -->``;
``BLOCKS`` names the function that writes each one from files under the repository root.
``tests/test_readme.py`` fails when a page and the files disagree.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys

from snn_arm import bench as bench_lib
from snn_arm import leaderboard as leaderboard_lib
from snn_arm import stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
REPORT = pathlib.Path("renders/report")


def _json(root: pathlib.Path, path) -> dict:
    return json.loads((root / path).read_text())


def _json_if_measured(root: pathlib.Path, path) -> dict | None:
    """A committed measurement that may not be taken yet: its JSON, or None."""
    return _json(root, path) if (root / path).exists() else None


def _thesis_minutes(root: pathlib.Path) -> float:
    """The wall time of the committed report's thesis runs, in minutes."""
    return sum(_json(root, p.relative_to(root))["wall_time"] for p in (root / REPORT).glob("fig*/results.json")) / 60


def verdicts(root: pathlib.Path) -> str:
    """The thesis's claims and their verdicts alone, from the committed report (the README's table; the
    evidence is in thesis_claims)."""
    data = _json(root, REPORT / "verdicts.json")["thesis"]
    lines = [f"From the committed report ({data['label']}):", "", "| | thesis claim | on MuJoCo |", "|---|---|---|"]
    lines += [f"| {n} | {row['claim']} | {row['verdict']} |" for n, row in enumerate(data["claims"], 1)]
    return "\n".join(lines)


def thesis_claims(root: pathlib.Path) -> str:
    """The thesis's claims, each with its verdict and evidence, from the committed report."""
    verdicts = _json(root, REPORT / "verdicts.json")["thesis"]
    lines = [f"{verdicts['label']}; the runs took {_thesis_minutes(root):.1f} min on 2 cores.", "",
             "| thesis claim | on MuJoCo | evidence |", "|---|---|---|"]
    for n, row in enumerate(verdicts["claims"], 1):
        lines.append(f"| {n}. {row['claim']} | {row['verdict']} | {row['evidence']} |")
    return "\n".join(lines)


def thesis_constant(root: pathlib.Path) -> str:
    """Figure 5.2's reach/constant table with 95 % confidence intervals over runs."""
    res = _json(root, REPORT / "fig5_2_constant" / "results.json")
    runs = res["spec"]["runs"]
    lines = [f"reach/constant, {runs} runs x {res['spec']['episodes']} episodes (thesis figure 5.2); over the last "
             f"{res['last5_episodes']} episodes of each run, mean over runs [bootstrap 95 % CI]:", "",
             "| method | hyperparameters | final distance (link lengths) | sampled hit rate |", "|---|---|---|---|"]
    for name, m in res["methods"].items():
        params = ", ".join(f"{k} {v}" for k, v in m["params"].items())
        distance = stats.fmt_ci(*stats.bootstrap_ci(m["last5_final_distance_per_run"]), digits=2)
        hits = stats.fmt_ci(*stats.bootstrap_ci(m["last5_hit_rate_per_run"]), percent=True)
        lines.append(f"| {name} | {params} | {distance} | {hits} |")
    return "\n".join(lines)


def _rests_on(root: pathlib.Path, row: dict) -> str:
    """'N runs x E episodes: ' of a claim about one spec, from its committed summary ('' for others)."""
    if "spec" not in row:
        return ""
    spec = _json(root, REPORT / row["spec"] / "results.json")["spec"]
    return f"{spec['runs']} runs x {spec['episodes']} episodes: "


def beyond_claims(root: pathlib.Path) -> str:
    """The targets of the report's parts beyond the thesis, each with its verdict and evidence (and
    the runs it rests on, for a claim about one spec)."""
    verdicts = _json(root, REPORT / "verdicts.json")
    lines = []
    for part, data in verdicts.items():
        if part == "thesis":
            continue
        lines += [f"`{part}` ({data['label']}):", "", "| target | verdict | evidence |", "|---|---|---|"]
        lines += [f"| {row['claim']} | {row['verdict']} | {_rests_on(root, row)}{row['evidence']} |"
                  for row in data["claims"]] + [""]
    return "\n".join(lines).rstrip() if lines else "No part beyond the thesis has results in the committed report yet."


def _verdict(value: float, target: float, at_most: bool = False) -> str:
    """'met', or 'missed by N %': how far ``value`` lies on the wrong side of ``target``, in percent of the target."""
    short = (value - target) / target if at_most else (target - value) / target
    if short <= 0:
        return "met"
    return f"missed by {short:.0%}" if short >= 0.01 else f"missed by {short:.1%}"


def _target(name: str, what: str, target: float, fmt: str, rows, at_most: bool = False, notes=None) -> dict:
    """A target of the speed benchmark, its ``rows`` (task, method, value) judged: + how each prints (and
    ``notes[task, method]`` after it), its verdict."""
    rows = [(task, method, value, fmt.format(value) + (notes or {}).get((task, method), ""),
             _verdict(value, target, at_most)) for task, method, value in rows]
    return {"name": name, "what": what, "target_text": ("<= " if at_most else ">= ") + fmt.format(target),
            "at_most": at_most, "fmt": fmt, "rows": rows}


def _bench_targets(root: pathlib.Path) -> list[dict]:
    """Every target of the speed benchmark (its numbers are snn_arm.bench's), with its measured rows from
    renders/bench.json, the committed report's wall time, renders/reproduce_quick_time.json once it is
    measured: ``{"baseline": {"commit": ..., "seconds": ...}, "this": {"commit": ..., "seconds": ...}}``,
    the wall times of `snn-arm reproduce --quick` at both commits, taken in one sitting, and
    renders/suite_time.json once measured (benchmarks/suite_time.py)."""
    b, data = bench_lib, _json(root, "renders/bench.json")
    on = " and ".join(b.RUN_TARGET_DOMAINS)
    cpu = {(r["task"], r["method"]): f" (CPU {r['run_over_raw_cpu']:.2f})" for r in data["runs"]}
    targets = [_target(f"whole run / raw mj_step, {key}", f"a whole `snn-arm run`, one worker, against raw `mj_step` "
                       f"of as many physics steps, {key}, on {on}", value, "{:.2f}",
                       [(r["task"], r["method"], r["run_over_raw"]) for r in data["runs"] if b.run_target(r) == key],
                       notes=cpu) for key, value in b.RUN_OVER_RAW.items()]
    targets += [
        _target("workers 2 / workers 1", "workers 2 against workers 1 on the same spec (wall time)", b.WORKERS_SPEEDUP,
                "{:.2f}x", [(r["task"], r["method"], r["speedup"]) for r in data["workers"]],
                notes={(r["task"], r["method"]): f" (CPU: workers 1 {r['workers_1_cpu_seconds']:.1f} s, workers 2 "
                       f"{r['workers_2_cpu_seconds']:.1f} s)" for r in data["workers"]}),
        _target("batched / one env", "the batched vector env (N = 16) against one Gymnasium env",
                b.BATCHED_OVER_SINGLE, "{:.2f}x", [(r["task"], "-", r["batched_over_single"]) for r in data["vector"]]),
        _target("env.step / raw mj_step", "a single `env.step` against raw `mj_step(n)`", b.ENV_OVER_RAW, "{:.0%}",
                [(r["task"], "-", r["env_over_raw"]) for r in data["physics"]]),
        _target("SyncVectorEnv / direct", "Gymnasium's SyncVectorEnv against calling the env directly",
                b.SYNC_OVER_DIRECT, "{:.0%}", [(r["task"], "-", r["sync_over_direct"]) for r in data["vector"]]),
        _target("traces / gamma 0", "a VF global decision with traces (gamma > 0) against one with gamma = 0",
                b.TRACES_OVER_ONE_STEP, "{:.2f}x",
                [("navigate/default_sparse", "VF global", data["ratios"]["traces_over_one_step_default_sparse"])],
                at_most=True),
        _target("hidden layer / two layers", "a hidden-layer decision (8 populations) against a two-layer one",
                b.HIDDEN_OVER_TWO_LAYER, "{:.2f}x",
                [("reach/complex_xor", "VF global", data["ratios"]["hidden_8_over_two_layer_complex_xor"])],
                at_most=True),
        _target("`snn-arm reproduce`", "`snn-arm reproduce`, the thesis's settings (the committed report's wall time, "
                "run while other work shared the machine)", b.REPRODUCE_MINUTES, "{:.1f} min",
                [("chapter 5", "-", _thesis_minutes(root))], at_most=True)]
    timed = _json_if_measured(root, "renders/reproduce_quick_time.json")
    targets.append(_target("`reproduce --quick` speed-up", f"`snn-arm reproduce --quick` against commit "
                           f"{b.REPRODUCE_QUICK_BASELINE}'s (wall time, one sitting)", b.REPRODUCE_QUICK_SPEEDUP,
                           "{:.2f}x", [] if timed is None else [
                               ("chapter 5, quick", f"{timed['this']['commit']} against {timed['baseline']['commit']}",
                                timed["baseline"]["seconds"] / timed["this"]["seconds"])]))
    tests = _json_if_measured(root, "renders/suite_time.json")
    targets.append(_target("the README's test command", "the README's test command in a fresh clone, install and "
                           "tests (`python benchmarks/suite_time.py`)", b.SUITE_MINUTES, "{:.1f} min",
                           [] if tests is None else [("the suite", tests["commit"], tests["seconds"] / 60)],
                           at_most=True, notes=None if tests is None else {
                               ("the suite", tests["commit"]): _suite_note(tests)}))
    return targets


def _suite_note(tests: dict) -> str:
    """The tests' share of the test command's time, and the sittings the median was taken from."""
    sittings = [s["seconds"] / 60 for s in tests.get("sittings", [])]
    spread = (f"the median of {len(sittings)} sittings, {min(sittings):.1f} to {max(sittings):.1f} min; "
              if len(sittings) > 1 else "")
    return f" ({spread}the tests {tests['tests_seconds'] / 60:.1f} min: {tests['pytest_summary'].strip('= ')})"


def _worst(target: dict):
    """The row of ``target`` furthest from it (None before any is measured)."""
    sign = -1 if target["at_most"] else 1
    return min(target["rows"], key=lambda row: sign * row[2], default=None)


def _bench_caption(root: pathlib.Path) -> str:
    data = _json(root, "renders/bench.json")
    load = ", ".join(f"{x:.1f}" for x in data["loadavg_before"])
    quick = " --quick" if data["quick"] else ""
    return f"`snn-arm bench{quick} --out renders/bench.json` on {data['cores']} cores (load average before: {load})"


def bench(root: pathlib.Path) -> str:
    """Every row of the speed benchmark against its target, met or missed by how much (docs/experiments.md)."""
    data = _json(root, "renders/bench.json")
    lines = [f"{_bench_caption(root)}:", "", "| measurement | task | method | measured | target | verdict |",
             "|---|---|---|---|---|---|"]
    for t in _bench_targets(root):
        for task, method, _, text, verdict in t["rows"] or [("-", "-", None, "not measured yet", "-")]:
            lines.append(f"| {t['name']} | {task} | {method} | {text} | {t['target_text']} | {verdict} |")
    for r in data["runs"]:
        if bench_lib.run_target(r) is None:
            why = "none: not the arm's physics" if r["task"].split("/")[0] not in bench_lib.RUN_TARGET_DOMAINS else \
                "none: deep RL, the extra .[baselines]"
            lines.append(f"| whole run / raw mj_step | {r['task']} | {r['method']} | {r['run_over_raw']:.2f} "
                         f"(CPU {r['run_over_raw_cpu']:.2f}) | {why} | - |")
    return "\n".join(lines)


def bench_targets(root: pathlib.Path) -> str:
    """One row per target of the speed benchmark: its worst row, met or missed by how much (docs/results.md)."""
    lines = [f"{_bench_caption(root)}; each target's worst row ([every row](experiments.md#speed-snn-arm-bench)):", "",
             "| target | measured | verdict |", "|---|---|---|"]
    for t in _bench_targets(root):
        worst = _worst(t)
        where = "" if worst is None else f" ({worst[0]}" + ("" if worst[1] == "-" else f", {worst[1]}") + ")"
        measured, verdict = ("not measured yet", "-") if worst is None else (t["fmt"].format(worst[2]) + where,
                                                                             worst[4])
        lines.append(f"| {t['what']}: {t['target_text']} | {measured} | {verdict} |")
    return "\n".join(lines)


def bench_summary(root: pathlib.Path) -> str:
    """The README's line on speed (one line: the README is held to 150): how many targets are met, and the
    first one's worst row, a whole run with VF global against its physics."""
    targets = _bench_targets(root)
    worst = [_worst(t) for t in targets]
    met = sum(w is not None and w[4] == "met" for w in worst)
    first = targets[0]
    return (f"  {met} of {len(targets)} targets met ([each](docs/results.md#speed)); a whole run with VF global at "
            f"{first['fmt'].format(worst[0][2])} of raw `mj_step` ({first['target_text']}).")


def bench_profile(root: pathlib.Path) -> str:
    """Where a whole run's time goes, by part, from the profiled runs of renders/bench.json (docs/experiments.md)."""
    data = _json(root, "renders/bench.json")
    parts = list(data["profile"][0]["parts"])
    runs = {(r["task"], r["method"]): r for r in data["runs"]}
    lines = [f"{_bench_caption(root)}: the runs of each whole-run row under cProfile, whose own cost per call "
             "inflates the Python parts; a decision's time from the same row unprofiled:", "",
             "| task | method | runs | episodes | a decision | " + " | ".join(parts) + " |",
             "|---|---|---|---|---|" + "---|" * len(parts)]
    for r in data["profile"]:
        run = runs[r["task"], r["method"]]
        lines.append(f"| {r['task']} | {r['method']} | {run['runs']} | {r['episodes']} | "
                     f"{1e6 * run['run_seconds'] / run['decisions']:.0f} us | "
                     + " | ".join(f"{r['parts'][part]:.0%}" for part in parts) + " |")
    return "\n".join(lines)


def leaderboard(root: pathlib.Path) -> str:
    """The sweeps behind the committed leaderboard (renders/leaderboard.md) with their budgets, and per
    task its rankings before and after tuning (a task with one method: its best against its spec setting)."""
    found = sorted((root / "renders/sweeps").glob("*/sweep.json"),
                   key=lambda p: leaderboard_lib.figure_order(p.parent.name))
    summaries = [_json(root, p) for p in found]
    lines = ["- Sweeps run: " + ", ".join(
        f"`{d['sweep']['name']}` ({d['sweep']['spec']['runs']} runs x {d['sweep']['spec']['episodes']} episodes "
        "per configuration)" for d in summaries if d["status"] == "finished")]
    tasks: dict = {}
    task, unfinished = None, []
    for line in (root / "renders/leaderboard.md").read_text().splitlines():
        if line.startswith("## "):
            task = line[3:]
        elif task and line.startswith("- "):
            tasks.setdefault(task, []).append(line[2:])
        elif line.startswith(("Not run yet:", "In progress")):
            unfinished.append(f"- {line}")
    for task, entries in tasks.items():
        ranked = [t for t in entries if t.startswith(("Ranking", "... with every", "The order"))]
        lines += [f"- {task}: {t}" for t in (ranked or [t for t in entries if ", best minus spec setting" in t])]
    return "\n".join(lines + unfinished)


def ranking(root: pathlib.Path) -> str:
    """The README's short ranking: the committed leaderboard's families table (each family's best method on
    the tasks every family has, by IQM of the normalised scores), in one line."""
    lines = (root / "renders/leaderboard.md").read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("Families on the "))
    n, tasks = re.fullmatch(r"Families on the (\d+) tasks every family has: (.*)\.", lines[start]).groups()
    rows = []
    for line in lines[start + 2:]:  # after the blank line: the table
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] not in ("family", "---"):
            rows.append(f"{cells[0]} ({cells[1]}) {cells[3]}")
    where = f"the task every family has, {tasks}" if n == "1" else f"the {n} tasks every family has"
    return f"  {'; '.join(rows)} (on {where})."


def sweep_scaling(root: pathlib.Path) -> str:
    """Ray's speed-up from 1 to 2 cores and its overhead against the process pool, from
    benchmarks/sweep_scaling.py's committed output."""
    data = _json(root, "renders/sweep_scaling.json")
    wall, load = data["wall_seconds"], data["load_average_before"][0]
    speedup, overhead, jobs = data["speedup_1_to_2_cores"], data["ray_overhead_vs_pool"], data["job_seconds"]
    lines = [f"{data['jobs']} jobs (9 configurations x {data['runs']} runs x {data['episodes']} episodes of VF global "
             f"on reach/constant), `python benchmarks/sweep_scaling.py --runs {data['runs']} "
             f"--episodes {data['episodes']} --repeats {data['repeats']}` (2-core rows: medians of {data['repeats']}; "
             f"load average before: {load:.1f}):", "",
             "| | wall time | the jobs' own time, summed |", "|---|---|---|"]
    lines += [f"| {name} | {seconds:.1f} s | {jobs[name]:.1f} s |" for name, seconds in wall.items()]
    lines += ["", f"Speed-up from 1 to 2 cores on Ray: {speedup:.4f}x (target >= 1.8: "
                  f"{'met' if speedup >= 1.8 else f'missed by {1.8 - speedup:.1g}x'}); Ray's overhead against the "
                  f"process pool on 2 cores: {overhead:+.1%} (target <= +10 %: "
                  f"{'met' if overhead <= 0.10 else f'missed by {overhead - 0.10:.1%}'}; each pair: "
                  + ", ".join(f"{r / p - 1:+.1%}" for r, p in data["ray_and_pool_2_cores"]) + ")."]
    if jobs["ray, 1 core"] > jobs["ray, 2 cores"]:  # why a speed-up can pass 2x
        lines[-1] += " On 1 core Ray's own processes share the jobs' core: the jobs' own time is longer there."
    lines[-1] += " Same arrays and summaries in every folder (checked)."
    return "\n".join(lines)


def reliability(root: pathlib.Path) -> str:
    """Faults tried end to end by benchmarks/reliability.py, from its committed output."""
    data = _json(root, "renders/reliability.json")
    lines = ["| fault | tried | what happens | runs lost | arrays differing |", "|---|---|---|---|---|"]
    for r in data["rows"]:
        differ = f"{r['differ']} of {r['arrays']}" if r["arrays"] else "-"
        lines.append(f"| {r['fault']} | {r['tried']} | {r['outcome']} | {r['lost']} | {differ} |")
    return "\n".join(lines)


# The pages with generated blocks; every block of BLOCKS is on exactly one of them.
PAGES = ("README.md", "docs/results.md", "docs/experiments.md")
BLOCKS = {"verdicts": verdicts, "thesis-claims": thesis_claims, "thesis-constant": thesis_constant,
          "beyond-claims": beyond_claims, "bench": bench, "bench-targets": bench_targets,
          "bench-summary": bench_summary, "bench-profile": bench_profile, "sweep-scaling": sweep_scaling,
          "leaderboard": leaderboard, "ranking": ranking, "reliability": reliability}
_BLOCK = re.compile(r"(<!-- begin generated: ([\w-]+) -->\n)(.*?)(<!-- end generated: \2 -->)", re.S)


def render(text: str, root: pathlib.Path = ROOT) -> str:
    """``text`` with every generated block rewritten from the files under ``root``."""
    def fill(match):
        name = match.group(2)
        if name not in BLOCKS:
            raise ValueError(f"generated block {name!r} has no generator; known: {', '.join(BLOCKS)}")
        return match.group(1) + BLOCKS[name](root) + "\n" + match.group(4)
    return _BLOCK.sub(fill, text)


def block_names(text: str) -> list[str]:
    """The generated blocks of a page's text, in order."""
    return [m.group(2) for m in _BLOCK.finditer(text)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Rewrite (or --check) the generated result tables of "
                                     + " and ".join(PAGES) + ".")
    parser.add_argument("--check", action="store_true", help="exit 1 if a page differs from the files")
    args = parser.parse_args(argv)
    stale = []
    for page in PAGES:
        path = ROOT / page
        text = path.read_text()
        new = render(text)
        if new != text:
            stale.append(page)
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print(f"{', '.join(stale)} out of date: run `python -m snn_arm.readme`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
