"""The "beyond the thesis" part of the report (its ``SPEC_GLOB`` in ``tasks/``): a hidden layer for
XOR and parity (the thesis's figure 7.1), exploration out of the near-miss trap on the
constant reach tasks, and CMA-ES with one fixed neuron per population (thesis 5.1.1-5.1.2).

Every verdict is computed from the result files by the rules in ``TARGET_RULES`` (fixed before
the full runs); rates over runs carry Wilson 95 % intervals, means over runs bootstrap ones.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np

from snn_arm import results as results_lib
from snn_arm import stats
from snn_arm.learners import params as learner_params
from snn_arm.report import thesis
from snn_arm.suite import reach

TITLE = "Beyond the thesis: a hidden layer for XOR, exploration out of the near-miss trap, CMA-ES with a fixed neuron"
SPEC_GLOB = ("beyond_xor*.toml", "beyond_parity*.toml", "beyond_constant_exploration*.toml", "beyond_cma_half*.toml")

# The targets, stated once; the report prints them beside the verdicts.
LEARNED = 0.9          # a run has learned its task: sampled hit rate over the last 5 % of episodes at least this
RUNS_LEARNED = 0.9     # the hidden-layer target: at least this fraction of runs learned it
RUNS_CONVERGED = 1.0   # the exploration target: this fraction of runs at greedy distance 0 and LEARNED
MIN_RUNS = 30          # runs per method the targets ask for
COST_FACTOR = 2.0      # a hidden-layer decision costs at most this many two-layer decisions
COST_DECISIONS = 3000  # decisions the learner cost is timed over
SAME = thesis.KEEPS_TOLERANCE  # "qualitatively the same": final distances within this (link lengths)
TARGET_RULES = f"""\
- *Hidden layer* (every `beyond_*` spec on a complex XOR or parity task): a method with a hidden layer
  meets the target when at least {RUNS_LEARNED:.0%} of its runs (and at least {MIN_RUNS} runs) reach a sampled hit
  rate of at least {LEARNED:.0%} over the last 5 % of the spec's episodes.
- *Exploration* (`beyond_constant_exploration*`): a method meets the target when {RUNS_CONVERGED:.0%} of its runs (at
  least {MIN_RUNS}) end the spec's episodes with the greedy policy on the target (evaluation distance < half a
  link) and a sampled hit rate of at least {LEARNED:.0%} over the last 5 %. **Decision**: the specs run 5 000
  episodes, so "by episode 5 000" is read at the end of the run, for both conditions.
- *Cost*: the learner's CPU time per decision (its act + observe alone, on the spec's task) of a hidden-layer method
  is at most {COST_FACTOR:g} times that of the two-layer VF global of the same spec. It is measured when the report is
  written, as `snn-arm bench` times learners (`bench.learner_cost`: the best of 3 x {COST_DECISIONS} decisions, process
  CPU time, the environment's steps timed apart, the two learners in turns, since the same loop's CPU time drifts
  on a shared machine); a run's wall time would mix in the machine's load.
- *CMA-ES with a fixed neuron* (thesis 5.1.1-5.1.2: "despite a small speed up ... qualitatively the same"):
  holds when the final distances (last 5 %) of CMA-ES with and without the fixed neuron differ by at most
  {SAME} link lengths; the speed-up is the difference of the mean distance over every episode.
"""


# --- numbers behind the verdicts -----------------------------------------------------

def _folder(out, spec) -> pathlib.Path:
    return pathlib.Path(out) / spec.name


def _has_results(out, spec) -> bool:
    return (_folder(out, spec) / "results.json").exists()


def _is_pattern_task(spec) -> bool:
    return reach.RULE_BITS.get(spec.task, 0) >= 2


def _hidden(method) -> int:
    return learner_params.hidden_of(method.params)


def _fmt_rate(successes: int, n: int) -> str:
    return f"{successes}/{n} runs = " + stats.fmt_ci(*stats.wilson_ci(successes, n), percent=True)


def _runs(out, spec, method) -> list[dict]:
    return results_lib.load_runs(_folder(out, spec), spec, method)


def last5_hit_rates(out, spec, method) -> np.ndarray:
    """Per run, the sampled hit rate over the last 5 % of episodes."""
    tail = results_lib.last5_episodes(spec)
    return np.array([r["hit"][-tail:].mean() for r in _runs(out, spec, method)])


def converged(out, spec, method) -> np.ndarray:
    """Per run: greedy policy on the target at the last evaluation, and sampled hits >= LEARNED."""
    runs = _runs(out, spec, method)
    greedy = np.array([r["eval_distance"][-1] < reach.HIT_RADIUS for r in runs])
    return greedy & (last5_hit_rates(out, spec, method) >= LEARNED)


# --- verdicts ------------------------------------------------------------------------

MET, NOT_MET = "**met**", "**not met**"  # how a verdict starts (the baselines page reads them)


def _verdict(met: bool, enough_runs: bool, shortfall: str = "") -> str:
    verdict = MET if met else f"{NOT_MET}{shortfall}"
    return verdict if enough_runs else f"{verdict} (fewer than {MIN_RUNS} runs: not the target's test)"


def _share_verdict(succeeded: int, runs: int, target: float) -> str:
    """The verdict of a "this share of runs" target; a miss says by how much."""
    share = succeeded / runs
    met = succeeded >= target * runs
    shortfall = "" if met else f" by {100 * (target - share):.0f} points ({share:.0%} of runs, target {target:.0%})"
    return _verdict(met, runs >= MIN_RUNS, shortfall)


def shortfall_points(verdict: str) -> int:
    """The points a missed share-of-runs verdict of ``_share_verdict`` says it is short by."""
    return int(re.search(r" by (\d+) points", verdict).group(1))


def _row(group, claim, verdict, evidence) -> dict:
    return {"group": group, "claim": claim, "verdict": verdict, "evidence": evidence}


HIDDEN = "Hidden layer: sampled hit rate over the last 5 %"
EXPLORATION = "Exploration on the constant reach tasks"
COST = "Cost of a hidden-layer decision"
CMA = "CMA-ES with a fixed neuron (thesis 5.1.1-5.1.2)"


def hidden_rows(out, specs) -> list[dict]:
    """One row per method of every XOR / parity spec with results; a verdict for the hidden-layer
    methods (the two-layer ones are the comparison, verdict '-')."""
    rows = []
    for spec in specs:
        if not (_is_pattern_task(spec) and _has_results(out, spec)):
            continue
        bits = spec.task_kwargs.get("n_state_bits", reach.N_STATE_BITS)
        for method in spec.methods:
            rates = last5_hit_rates(out, spec, method)
            learned = int((rates >= LEARNED).sum())
            verdict = _share_verdict(learned, len(rates), RUNS_LEARNED) if _hidden(method) else "-"
            rows.append(_row(HIDDEN, f"`{spec.name}` ({spec.task}, {bits} state bits), {method.name}", verdict,
                             f"runs with sampled hits >= {LEARNED:.0%}: {_fmt_rate(learned, len(rates))}; mean "
                             f"sampled hit rate {stats.fmt_ci(*stats.bootstrap_ci(rates), percent=True)}"))
    return rows


def exploration_rows(out, specs) -> list[dict]:
    rows = []
    for spec in specs:
        if not (spec.name.startswith("beyond_constant_exploration") and _has_results(out, spec)):
            continue
        for method in spec.methods:
            ok = converged(out, spec, method)
            rows.append(_row(EXPLORATION, f"`{spec.name}` ({spec.task}, {spec.episodes} episodes), {method.name}",
                             _share_verdict(int(ok.sum()), len(ok), RUNS_CONVERGED),
                             f"runs at greedy distance 0 with sampled hits >= {LEARNED:.0%}: "
                             f"{_fmt_rate(int(ok.sum()), len(ok))}"))
    return rows


def cost_rows(out, specs) -> list[dict]:
    from snn_arm import bench

    def us(spec, method, two):  # the method's and the two-layer one's, timed in turns
        r = bench.learner_cost(spec.domain, spec.task, method.learner, method.params, decisions=COST_DECISIONS,
                               task_kwargs=spec.task_kwargs, base=(two.learner, two.params))
        return r["learner_us_per_decision"], r["base_us_per_decision"]

    rows = []
    for spec in specs:
        if not _has_results(out, spec):
            continue
        two = [m for m in spec.methods if not _hidden(m) and m.learner == "vf_global"]
        if not two:
            continue
        for method in spec.methods:
            if _hidden(method) and method.learner != "cma_es":
                cost, base = us(spec, method, two[0])
                rows.append(_row(COST, f"`{spec.name}`, {method.name}", _verdict(cost <= COST_FACTOR * base, True),
                                 f"learner CPU time per decision {cost:.0f} us, {cost / base:.2f} x that of "
                                 f"{two[0].name} ({base:.0f} us)"))
    return rows


def _last5_and_mean(out, spec, method):
    tail = results_lib.last5_episodes(spec)
    runs = _runs(out, spec, method)
    return (stats.bootstrap_ci([r["final_distance"][-tail:].mean() for r in runs]),
            stats.bootstrap_ci([r["final_distance"].mean() for r in runs]))


def cma_rows(out, specs) -> list[dict]:
    rows = []
    for spec in specs:
        plain = [m for m in spec.methods if m.learner == "cma_es" and not m.params.get("fixed_neuron")]
        fixed = [m for m in spec.methods if m.learner == "cma_es" and m.params.get("fixed_neuron")]
        if not (plain and fixed and _has_results(out, spec)):
            continue
        (p_last, p_all), (f_last, f_all) = (_last5_and_mean(out, spec, plain[0]), _last5_and_mean(out, spec, fixed[0]))
        same = abs(f_last[0] - p_last[0]) <= SAME
        rows.append(_row(CMA, f"`{spec.name}` ({spec.task}): with a fixed neuron, qualitatively the same",
                         "**holds**" if same else "**does not hold**",
                         f"final distance {plain[0].name} {stats.fmt_ci(*p_last)}, {fixed[0].name} "
                         f"{stats.fmt_ci(*f_last)}; mean distance over every episode {stats.fmt_ci(*p_all)} vs "
                         f"{stats.fmt_ci(*f_all)} (speed-up {p_all[0] - f_all[0]:+.3f})"))
    return rows


GROUPS = (HIDDEN, EXPLORATION, COST, CMA)  # the targets, in the report's order
RUN_GROUPS = (HIDDEN, EXPLORATION, CMA)    # read from the run files; COST times the learners on the spec's task


def spec_of(row: dict) -> str:
    """The spec a row is about: its claim starts with the spec's name in backticks."""
    return row["claim"].split("`")[1]


def claims(out, specs, kept=None) -> list[dict]:
    """Every target's rows whose results exist: ``group`` (the target), ``claim`` (spec and
    method), ``verdict`` and ``evidence`` (the numbers, with 95 % intervals). A spec of ``kept``
    (its run files gone) brings its rows of RUN_GROUPS as written before; its cost is timed again."""
    kept = kept or {}
    fresh = [s for s in specs if s.name not in kept]
    rows = hidden_rows(out, fresh) + exploration_rows(out, fresh) + cost_rows(out, specs) + cma_rows(out, fresh)
    rows += [row for name in kept for row in kept[name]]
    order = {s.name: i for i, s in enumerate(specs)}
    return sorted(rows, key=lambda row: (GROUPS.index(row["group"]), order[spec_of(row)]))  # stable: methods stay


def kept_specs(lines: list[str], rows: list[dict], names) -> dict[str, list[dict]]:
    """{spec: its rows of RUN_GROUPS among ``rows`` (this part's claims in an earlier verdicts.json)}
    for the specs of ``names`` that have any (``lines``, the earlier section, is not needed: the
    section is made from the rows)."""
    kept = {}
    for row in rows:
        if row["group"] in RUN_GROUPS and spec_of(row) in names:
            kept.setdefault(spec_of(row), []).append(row)
    return kept


# --- figures -------------------------------------------------------------------------

def figures(out, specs) -> None:
    """Per XOR / parity spec: the final greedy policy's distance per bit pattern, per method."""
    from snn_arm import plots

    for spec in specs:
        if _is_pattern_task(spec) and _has_results(out, spec):
            table = {m.name: thesis.greedy_by_pattern(out, spec, m) for m in spec.methods}
            plots.per_pattern_figure(spec, table, _folder(out, spec) / plots.FIGURES / "per_pattern.png")


def section(out, specs, rows, kept=None) -> list[str]:
    """The targets' rows (``claims``, kept ones included) grouped by target, and the rules behind the verdicts."""
    lines = ["### Targets of the hidden layer, the exploration and CMA-ES with a fixed neuron", ""]
    for group in GROUPS:
        mine = [r for r in rows if r["group"] == group]
        if mine:
            lines += [f"**{group}**", ""] + [f"- {r['claim']} — {r['verdict']}: {r['evidence']}" for r in mine] + [""]
    lines += [thesis.RULES_TITLE, "", TARGET_RULES, ""]
    return lines
