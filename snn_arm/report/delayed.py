"""The report part "Beyond the thesis: delayed rewards": the learners of ``learners.traces``,
``learners.actor_critic`` and ``learners.reinforce_mc`` against the thesis's gamma = 0 rules
on sparse-reward navigation, the maze, and dm_control's cart-pole and pendulum.

Every verdict is computed from the run files by the rules in ``RULES`` (fixed before the
final runs); every interval is a 95 % one from ``snn_arm.stats`` (bootstrap over runs for
means, Wilson's for the fraction of runs).
"""

from __future__ import annotations

import math
import pathlib
import re

import numpy as np

from snn_arm import maps, stats
from snn_arm import results as results_lib
from snn_arm import spec as spec_lib
from snn_arm.report import thesis

TITLE = "Beyond the thesis: delayed rewards"
SPEC_GLOB = ("beyond_navigate*.toml", "beyond_maze*.toml", "beyond_cartpole*.toml", "beyond_pendulum*.toml")

NAVIGATE_HITS = 0.9         # a run "hits reliably": sampled hit rate over its last 5 % of episodes ...
NAVIGATE_RUNS = 0.9         # ... and the target: this fraction of the runs does
NAVIGATE_MIN_RUNS = 30      # ... over at least this many runs ...
NAVIGATE_MAX_EPISODES = 2000  # ... within this many episodes
MAZE_HITS = 0.5             # the maze's goal: mean sampled hit rate over the last 5 %
RETURN_TARGETS = {("cartpole", "balance"): 900.0, ("cartpole", "swingup"): 500.0, ("pendulum", "swingup"): 400.0}
RULES = f"""\
- A *new learner* is a method with gamma > 0 (VF local/global with traces), the actor-critic or REINFORCE with
  Monte Carlo returns; the *thesis's rules* are the gamma = 0 ones. The best new learner of a spec is the one with the
  most reliable runs (navigate) or the highest mean return (dm_control; the best method when no new learner ran);
  the maze's goal asks what any method reaches, so there the best method is the one with the highest mean hit rate.
- *Sparse navigation* (navigate specs with the sparse reward): a run is reliable when its sampled episodes hit the
  target in at least {NAVIGATE_HITS:.0%} of its last 5 % of episodes; the target is met when at least
  {NAVIGATE_RUNS:.0%} of the best new learner's runs are reliable, with at least {NAVIGATE_MIN_RUNS} runs of at most
  {NAVIGATE_MAX_EPISODES} episodes.
- *Maze*: the goal is a mean sampled hit rate of at least {MAZE_HITS:.0%} over the last 5 % of episodes, over at
  least {NAVIGATE_MIN_RUNS} runs (a spec of fewer is a probe: its numbers are shown, and it reaches nothing).
- *dm_control*: the target is a mean return over the last 5 % of episodes (mean over runs) of at least
  """ + ", ".join(f"{v:.0f} on {d}/{t}" for (d, t), v in RETURN_TARGETS.items()) + """.
- Cost: wall time of a run divided by its decisions (environment and learner together), per method.
"""

# Published deep-RL results on the same tasks, for scale: {(domain, task): {agent: return}} after 1e8
# environment steps (100 000 episodes), from Tassa et al. 2018 as tabulated by the PlaNet and Dreamer
# papers (Hafner et al.), whose baseline scores ship as danijar/dreamer scores/baselines.json; the
# report's own Table 1 (DDPG, and D4PG from state features) could not be read here, so those are absent.
PUBLISHED = {
    ("cartpole", "balance"): {"A3C (state)": 951.6, "D4PG (pixels)": 992.8},
    ("cartpole", "swingup"): {"A3C (state)": 558.4, "D4PG (pixels)": 862.0},
    ("pendulum", "swingup"): {"A3C (state)": 48.6, "D4PG (pixels)": 680.9},
}
PUBLISHED_EPISODES = 100_000  # 1e8 steps of dm_control's 1000-step episodes
PUBLISHED_SOURCE = ("Tassa et al. (2018), *DeepMind Control Suite*, arXiv:1801.00690, after 1e8 environment steps, "
                    "as tabulated by Hafner et al. (PlaNet, 2019, Table 1; Dreamer, 2020, baseline scores); "
                    "DDPG and state-feature D4PG of the report's Table 1 not shown (not read here)")


_BLOCK = "**{}** — "  # a spec's block in the Targets section starts with its name
_BLOCK_START = re.compile(r"\*\*\S+\*\* — ")


def is_new(method: spec_lib.Method) -> bool:
    return method.learner in ("actor_critic", "reinforce_mc") or method.params.get("gamma", 0) > 0


def _runs(out, spec, method):
    return results_lib.load_runs(pathlib.Path(out) / spec.name, spec, method)


def _tail(run, key, spec):
    return np.asarray(run[key][-results_lib.last5_episodes(spec):], float)


def _describe(method: spec_lib.Method) -> str:
    return ", ".join(f"{k} {v:g}" for k, v in method.params.items())


def is_sparse(spec) -> bool:
    return spec.task.endswith("_sparse") or spec.task_kwargs.get("reward") == "sparse"


def _per_method(out, spec, value):
    """{method name: (method, per-run values of ``value(run)``)}."""
    return {m.name: (m, np.array([value(r) for r in _runs(out, spec, m)])) for m in spec.methods}


def _cost_us(run) -> float:
    return 1e6 * float(run["wall_time"]) / max(1, int(np.sum(run["steps"])))


def navigate_rows(out, spec):
    """Per method: (method, reliable runs, n, mean last-5 % hit rate CI, decisions per episode, wall-hit rate, us)."""
    rows = []
    for m in spec.methods:
        runs = _runs(out, spec, m)
        hits = np.array([_tail(r, "hit", spec).mean() for r in runs])
        steps = np.array([_tail(r, "steps", spec).mean() for r in runs])
        walls = np.array([_tail(r, "wall_hit", spec).mean() for r in runs])
        rows.append((m, int((hits >= NAVIGATE_HITS).sum()), len(runs), stats.bootstrap_ci(hits),
                     float(steps.mean()), float(walls.mean()), float(np.mean([_cost_us(r) for r in runs]))))
    return rows


def _best(rows, key):
    new = [row for row in rows if is_new(row[0])]
    return max(new, key=key) if new else None


def most_reliable(rows):
    """The best new learner of navigate ``rows``: most reliable runs, then the highest hit rate's lower bound."""
    return _best(rows, key=lambda row: (row[1], row[3][0]))


def _too_few(n) -> str:
    return f"only {n} runs, < {NAVIGATE_MIN_RUNS}: a probe, not a result"


def navigate_verdict(spec, rows) -> tuple[str, str]:
    best = most_reliable(rows)
    if best is None:
        return "no new learner in this spec", ""
    m, reliable, n = best[0], best[1], best[2]
    rate, low, high = stats.wilson_ci(reliable, n)
    met = rate >= NAVIGATE_RUNS and n >= NAVIGATE_MIN_RUNS and spec.episodes <= NAVIGATE_MAX_EPISODES
    evidence = (f"best new learner {m.name}: {reliable} of {n} runs hit the target in >= {NAVIGATE_HITS:.0%} of "
                f"their last 5 % of episodes ({stats.fmt_ci(rate, low, high, percent=True)}), "
                f"{spec.episodes} episodes")
    if not met:
        short = []
        if rate < NAVIGATE_RUNS:
            short.append(f"{math.ceil(NAVIGATE_RUNS * n) - reliable} more reliable runs needed")
        if n < NAVIGATE_MIN_RUNS:
            short.append(_too_few(n))
        if spec.episodes > NAVIGATE_MAX_EPISODES:
            short.append(f"{spec.episodes} episodes (> {NAVIGATE_MAX_EPISODES})")
        evidence += "; missed: " + ", ".join(short)
    return ("**met**" if met else "**missed**"), evidence


def control_rows(out, spec):
    """Per method: (method, last-5 % mean return CI, first-episode mean return, us per decision)."""
    rows = []
    for m in spec.methods:
        runs = _runs(out, spec, m)
        rows.append((m, stats.bootstrap_ci([_tail(r, "return", spec).mean() for r in runs]),
                     float(np.mean([r["return"][0] for r in runs])), float(np.mean([_cost_us(r) for r in runs]))))
    return rows


def _navigate_section(out, spec) -> list[str]:
    rows = navigate_rows(out, spec)
    grid = (" (a map given in task_kwargs)" if "grid" in spec.task_kwargs
            else " (each run on its own generated map)" if spec_lib.maps_per_run(spec) else "")
    lines = [f"{_BLOCK.format(spec.name)}{spec.domain}/{spec.task}{grid}, {spec.runs} runs x {spec.episodes} episodes",
             "",
             f"| method | hyperparameters | runs hitting >= {NAVIGATE_HITS:.0%} (last 5 %) | mean hit rate, last 5 % "
             "[95 % CI] | decisions per episode | wall-hit rate | us per decision |", "|---|---|---|---|---|---|---|"]
    for m, reliable, n, ci, steps, walls, cost in rows:
        lines.append(f"| {m.name} | {_describe(m)} | {reliable}/{n} | {stats.fmt_ci(*ci, percent=True)} | {steps:.1f} "
                     f"| {walls:.1%} | {cost:.0f} |")
    lines.append("")
    return lines


def discovery(out, spec, method) -> str:
    """On a spec whose runs play their own maps: the reliable runs among the thirds of the runs sorted by
    their map's shortest path to the target, whether the others ever hit it while learning, and how near
    to it those that never did ended an episode. With a sparse reward nothing is learned before a first
    hit, so these say whether finding the target is what fails, and where."""
    runs = _runs(out, spec, method)
    moves = np.array([maps.moves(seed) for seed in _map_seeds(spec)])
    reliable = np.array([_tail(run, "hit", spec).mean() >= NAVIGATE_HITS for run in runs])
    hits = np.array([int(np.sum(run["hit"])) for run in runs])
    thirds = np.array_split(np.argsort(moves, kind="stable"), 3)
    text = "reliable runs by their map's shortest path to the target (thirds of the runs): " + ", ".join(
        f"{moves[t].min()}-{moves[t].max()} moves {reliable[t].sum()}/{t.size}" for t in thirds if t.size)
    others, never = ~reliable, hits == 0
    if others.any():
        text += (f"; {int(never[others].sum())} of the {int(others.sum())} other runs hit the target in no "
                 f"episode of the {spec.episodes}")
    if never.any():  # how near they came: an episode's final distance is its last free cell's
        closest = np.array([np.min(run["final_distance"]) for run, no in zip(runs, never) if no])
        text += (f" (the closest any of their episodes ended to it: {closest.min():.0f}-{closest.max():.0f} moves, "
                 f"median {np.median(closest):g})")
    if reliable.any():
        first = max(int(np.argmax(run["hit"])) + 1 for run, ok in zip(runs, reliable) if ok)
        text += f", every reliable run first hit it by episode {first}"
    return text


def _map_seeds(spec) -> list[int]:
    """The map seed of each run of a spec whose runs play their own maps."""
    return [spec_lib.run_task_kwargs(spec, r)["map_seed"] for r in range(spec.runs)]


def _summary_reliable(out, spec) -> dict[str, np.ndarray] | None:
    """Per new learner of a finished spec, which runs are reliable, read from its summary (a committed
    folder keeps no run files); None while unfinished."""
    summary = results_lib.read_summary(pathlib.Path(out) / spec.name)
    if summary is None:
        return None
    return {m.name: np.asarray(summary["methods"][m.name]["last5_hit_rate_per_run"]) >= NAVIGATE_HITS
            for m in spec.methods if is_new(m) and m.name in summary["methods"]}


def same_maps(out, spec, method, specs) -> str:
    """Beside every other finished spec of ``specs`` whose runs played the same maps (the same map seeds):
    how many maps ``method`` hits reliably and that spec's best new learner (most reliable runs) does not,
    and the reverse, so that a variant's gain is counted map by map ("" when there is none)."""
    here = _summary_reliable(out, spec)
    if here is None:
        return ""
    seeds, mine = _map_seeds(spec), here[method.name]
    texts = []
    for other in specs:
        same = other.name != spec.name and spec_lib.maps_per_run(other) and _map_seeds(other) == seeds
        there = _summary_reliable(out, other) if same else None
        if not there:
            continue
        name, theirs = max(there.items(), key=lambda item: item[1].sum())
        texts.append(f"on the same {len(seeds)} maps as {other.name}'s {name} ({theirs.sum()} reliable runs): "
                     f"reliable here and not there {int((mine & ~theirs).sum())}, there and not here "
                     f"{int((theirs & ~mine).sum())}")
    return "; ".join(texts)


def _navigate_claim(out, spec, specs) -> dict:
    rows = navigate_rows(out, spec)
    if is_sparse(spec) and not spec.task.startswith("maze"):
        verdict, evidence = navigate_verdict(spec, rows)
        best = most_reliable(rows)
        if spec_lib.maps_per_run(spec) and best:
            evidence += "; " + discovery(out, spec, best[0])
            beside = same_maps(out, spec, best[0], specs)
            evidence += f"; {beside}" if beside else ""
        return {"claim": "Target (sparse navigation)", "verdict": verdict, "evidence": evidence}
    best = max(rows, key=lambda row: row[3][0])  # the goal asks what any method reaches
    n = best[2]
    reached = best[3][0] >= MAZE_HITS and n >= NAVIGATE_MIN_RUNS
    few = f" ({_too_few(n)})" if n < NAVIGATE_MIN_RUNS else ""
    return {"claim": f"Goal (maze, >= {MAZE_HITS:.0%} hits)",
            "verdict": "**reached**" if reached else "**not reached**",
            "evidence": f"best method {best[0].name} hits in {stats.fmt_ci(*best[3], percent=True)} of its last 5 % "
                        f"of episodes{few}"}


def _control_claim(out, spec) -> dict | None:
    target = RETURN_TARGETS.get((spec.domain, spec.task))
    if target is None:
        return None
    rows = control_rows(out, spec)
    best = _best(rows, key=lambda row: row[1][0]) or max(rows, key=lambda row: row[1][0])
    mean = best[1][0]
    gap = "" if mean >= target else f", {target - mean:.1f} short"
    return {"claim": f"Target (mean return >= {target:.0f})", "verdict": "**met**" if mean >= target else "**missed**",
            "evidence": f"best method {best[0].name} {stats.fmt_ci(*best[1], digits=1)}{gap}"}


def _control_section(out, spec) -> list[str]:
    rows = control_rows(out, spec)
    lines = [f"{_BLOCK.format(spec.name)}dm_control {spec.domain}/{spec.task}, {spec.runs} runs x {spec.episodes} "
             f"episodes, task_kwargs {spec.task_kwargs or '{}'}", "",
             "| method | hyperparameters | return, last 5 % [95 % CI] | return of episode 1 (all weights 0) | "
             "us per decision |", "|---|---|---|---|---|"]
    for m, ci, first, cost in rows:
        lines.append(f"| {m.name} | {_describe(m)} | {stats.fmt_ci(*ci, digits=1)} | {first:.1f} | {cost:.0f} |")
    lines.append("")
    published = PUBLISHED.get((spec.domain, spec.task))
    if published:
        lines += ["- For scale, deep RL on the same task: " + ", ".join(f"{k} {v:.1f}" for k, v in published.items())
                  + f" ({PUBLISHED_SOURCE}); the runs above have {spec.episodes} episodes, "
                  f"{spec.episodes / PUBLISHED_EPISODES:.1%} of that budget.", ""]
    return lines


def claims(out, specs, kept=None) -> list[dict]:
    """Per spec with a target: ``claim`` (spec name and target), ``verdict``, ``evidence``, ``target`` and ``spec``
    (a spec of ``kept``: its rows as written before)."""
    rows = []
    for spec in specs:
        if spec.name in (kept or {}):
            rows += kept[spec.name][1]
            continue
        row = _navigate_claim(out, spec, specs) if spec.domain == "navigate" else _control_claim(out, spec)
        if row is not None:
            rows.append({**row, "claim": f"{spec.name}: {row['claim']}", "target": row["claim"], "spec": spec.name})
    return rows


def section(out, specs, rows, kept=None) -> list[str]:
    """Per spec, the table behind the verdict and the verdict (``rows`` of ``claims``); the rules at the end
    (a spec of ``kept``: its block as written before)."""
    lines = ["### Targets", ""]
    for spec in specs:
        if spec.name in (kept or {}):
            lines += kept[spec.name][0]
            continue
        lines += _navigate_section(out, spec) if spec.domain == "navigate" else _control_section(out, spec)
        lines += [f"- {row['target']} — {row['verdict']}: {row['evidence']}"
                  for row in rows if row["spec"] == spec.name] + [""]
    lines += [thesis.RULES_TITLE, "", RULES, ""]
    return lines


def kept_specs(lines: list[str], rows: list[dict], names) -> dict[str, tuple[list[str], list[dict]]]:
    """{spec: (its block, its claims)} for the specs of ``names`` whose block is in ``lines`` (this part's
    section of an earlier REPORT.md) and ``rows`` (its claims then)."""
    starts = [i for i, line in enumerate(lines) if _BLOCK_START.match(line) or line == thesis.RULES_TITLE]
    kept = {}
    for name in names:
        at = [i for i in starts if lines[i].startswith(_BLOCK.format(name))]
        if at:
            end = next((i for i in starts if i > at[0]), len(lines))
            kept[name] = lines[at[0]:end], [row for row in rows if row["spec"] == name]
    return kept


def figures(out, specs) -> None:
    """Per spec, the curve its target is about: sampled hit rate (navigate) or return (dm_control)
    per episode, mean over runs and +-1 std, into the spec's own figures folder (the report shows it
    beside the spec's other figures)."""
    from snn_arm import plots

    for spec in specs:
        key, label = ("hit", "sampled hit rate") if spec.domain == "navigate" else ("return", "return of the episode")
        window = plots.smoothing_window(spec.episodes)
        fig, ax = plots.plt.subplots(figsize=(8, 4.5), layout="constrained")
        for m in spec.methods:
            values = np.stack([np.asarray(r[key], float) for r in _runs(out, spec, m)])
            episode, mean, std = plots.smoothed_curves(-values, window)  # smoothed_curves negates (distances)
            line, = ax.plot(episode, mean, lw=1.2, label=m.name)
            ax.fill_between(episode, mean - std, mean + std, color=line.get_color(), alpha=0.2, lw=0)
        target = RETURN_TARGETS.get((spec.domain, spec.task))
        if target is not None:
            ax.axhline(target, color="0.3", ls="--", lw=1, label=f"target {target:.0f}")
        ax.set(xlabel="episode", ylabel=label)
        ax.set_title(f"{spec.title}\nmoving average over {window} episodes; band: +-1 std over {spec.runs} runs",
                     fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        plots._save(fig, plots.figures_dir(pathlib.Path(out) / spec.name) / f"{key}_curves.png")
