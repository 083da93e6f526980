"""The result tables of the README and of docs/results.md, generated from committed result files (never
typed by hand).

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

from snn_arm import leaderboard as leaderboard_lib
from snn_arm import stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
REPORT = pathlib.Path("renders/report")


def _json(root: pathlib.Path, path) -> dict:
    return json.loads((root / path).read_text())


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


# The targets of the physics benchmark: (what, measured value's key, target, how a value prints).
BENCH_TARGETS = (("single env.step against raw mj_step(n)", "env_over_raw", 0.90, "{:.0%}"),
                 ("Gymnasium SyncVectorEnv against calling the env directly", "sync_over_direct", 0.90, "{:.0%}"),
                 ("batched vector env (N = 16) against one Gymnasium env", "batched_over_single", 1.7, "{:.2f}x"))


def bench(root: pathlib.Path) -> str:
    """The physics benchmark's targets, met or missed by how much, from ``snn-arm bench --json``."""
    data = _json(root, "renders/bench.json")
    load = ", ".join(f"{x:.1f}" for x in data["loadavg_before"])
    lines = [f"`snn-arm bench --json renders/bench.json` on {data['cores']} cores (load average before: {load}):", "",
             "| measurement | task | measured | target | verdict |", "|---|---|---|---|---|"]
    rows = {r["task"]: {**r} for r in data["physics"]}
    for r in data["vector"]:
        rows[r["task"]].update(r)
    for what, key, target, fmt in BENCH_TARGETS:
        for task, r in rows.items():
            value = r[key]
            verdict = "met" if value >= target else f"missed by {fmt.format(target - value)}"
            lines.append(f"| {what} | {task} | {fmt.format(value)} | >= {fmt.format(target)} | {verdict} |")
    for what, key in (("a decision with traces (gamma > 0) against one with gamma = 0",
                       "traces_over_one_step_default_sparse"),
                      ("a hidden-layer decision (8 populations) against a two-layer one",
                       "hidden_8_over_two_layer_complex_xor")):
        value = data["ratios"][key]
        task = "navigate/default_sparse" if "sparse" in key else "reach/complex_xor"
        lines.append(f"| {what} | {task} | {value:.2f}x | <= 2x | {'met' if value <= 2 else 'missed'} |")
    minutes = _thesis_minutes(root)
    verdict = "met" if minutes <= 9 else f"missed by {minutes - 9:.1f} min"
    lines.append(f"| `snn-arm reproduce`, the thesis's settings (the committed report's wall time, run while other "
                 "work shared the machine) | chapter 5 | "
                 f"{minutes:.1f} min | <= 9 min | {verdict} |")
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
PAGES = ("README.md", "docs/results.md")
BLOCKS = {"verdicts": verdicts, "thesis-claims": thesis_claims, "thesis-constant": thesis_constant,
          "beyond-claims": beyond_claims, "bench": bench, "sweep-scaling": sweep_scaling, "leaderboard": leaderboard,
          "reliability": reliability}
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
