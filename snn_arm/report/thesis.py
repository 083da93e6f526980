"""The thesis part of the report: chapter 5's experiments (``tasks/fig*.toml``) and a verdict
on each of the thesis's claims, computed from the result files by the rules in ``CLAIM_RULES``
(fixed before any full run was looked at; nothing is typed by hand)."""

from __future__ import annotations

import math
import pathlib

import numpy as np

from snn_arm import files, runner
from snn_arm import network as net
from snn_arm import results as results_lib
from snn_arm import spec as spec_lib
from snn_arm.learners import params as learner_params
from snn_arm.suite import reach

TITLE = "Reproduction of the thesis's chapter 5"
SPEC_GLOB = "fig*.toml"

# The verdict rules, stated once; the report prints them beside the verdicts.
KEEPS_TOLERANCE = 0.5      # "keeps its performance": binary no worse than constant by more than this (link lengths)
HIT_CONSTANTLY = 0.9       # "hits the target constantly": sampled hit rate over the last 5 % of episodes
LEARNED = 0.9              # a complex target rule "is learned": sampled hit rate over the last 5 %
ABOUT_EQUAL = 1.5          # "about equally": the worse of two is within this factor of the better
NEARLY = 2.0               # "nearly the other": mean greedy distance to the missed target, link lengths
NAVIGATE_NEAR = 2.0        # "shrinks towards 0": last-5 % mean BFS distance at most this many cells ...
NAVIGATE_SHRINK = 0.5      # ... and at most this fraction of the first-5 % mean
NAVIGATE_WALLS = 0.1       # "without hitting walls": wall-hit rate over the last 5 % of episodes
CLAIM_RULES = f"""\
- *Claim 1*: VF global has the lowest final distance (mean over the last 5 % of episodes) on reach/constant,
  and its sampled episodes hit the target at least {HIT_CONSTANTLY:.0%} of the time over the last 5 %; VF local
  has the second-lowest; CMA-ES and REINFORCE are both worse than VF local and within a factor {ABOUT_EQUAL}
  of each other.
- *Claim 2*: on fig 5.3's runs, each VF method's softmax variant has a lower final distance than its
  epsilon-greedy variant.
- *Claim 3*: on reach/binary, every Hebbian method's final distance is at most {KEEPS_TOLERANCE} above its
  reach/constant value, and CMA-ES's is more than {KEEPS_TOLERANCE} above.
- *Claim 4* (**Decision**: "hits one target" is read per target, over both of its bit patterns):
  complex_constant, complex_bit and complex_or each reach a sampled hit rate of at least
  {LEARNED:.0%} over the last 5 %; complex_xor does not; and the final greedy policy of every XOR run hits
  one target (mean distance < 0.5 over that target's two bit patterns) and gets within {NEARLY} of the other.
- *Claim 5*: on navigate, the mean final BFS distance over the last 5 % of episodes is at most
  {NAVIGATE_NEAR} cells and at most {NAVIGATE_SHRINK:.0%} of the first 5 %'s; the wall-hit rate over the last 5 %
  is at most {NAVIGATE_WALLS:.0%}; and every run has at least one episode that reaches the target.
"""


# --- numbers behind the verdicts -----------------------------------------------------

def _results(out, spec):
    return files.read_json(pathlib.Path(out) / spec.name / "results.json", "results file")


def greedy_by_pattern(out, spec: spec_lib.Spec, method: spec_lib.Method, episodes: int = 200) -> np.ndarray:
    """Per run, the final greedy policy's mean distance to the target for each value of the
    state bits the task's rule reads (two for XOR: 00, 01, 10, 11; three for parity), over
    ``episodes`` states drawn with a fixed evaluation seed: shape (runs, 2 ** bits)."""
    bits = reach.RULE_BITS[spec.task]
    rows = []
    for r, run in enumerate(results_lib.load_runs(pathlib.Path(out) / spec.name, spec, method)):
        env = spec_lib.make_env(spec, seed=10_000 + r)
        network = net.Network.from_env(env, hidden=learner_params.hidden_of(method.params))
        act = network.policy(run["snapshots"][-1], np.random.default_rng(r))
        by_pattern = [[] for _ in range(2 ** bits)]
        for _ in range(episodes):
            step = env.reset()
            pattern = int("".join(str(int(b)) for b in step.observation["state"][:bits]), 2)
            by_pattern[pattern].append(runner.play_episode(env, act, first=step)["final_distance"])
        rows.append([np.mean(d) if d else math.nan for d in by_pattern])
    return np.array(rows)


def _last5(results, method_name):
    return results["methods"][method_name]["last5_final_distance_mean"]


def _by_learner(results, learner, activation="softmax"):
    for name, m in results["methods"].items():
        greedy = "epsilon" in m["params"]
        if m["learner"] == learner and greedy == (activation == "epsilon_greedy"):
            return name
    raise ValueError(f"no {learner} ({activation}) method in {results['spec']['name']}")


def _verdict(holds: bool) -> str:
    return "**holds**" if holds else "**does not hold**"


def claims(out, specs) -> list[dict]:
    """For each claim of the thesis whose results exist: ``claim`` (its text), ``verdict``,
    ``evidence`` (the numbers behind it) and ``details`` (more numbers, for the report)."""
    by_name = {s.name: s for s in specs}
    have = {s.name for s in specs if (pathlib.Path(out) / s.name / "results.json").exists()}
    rows = []

    def missing(*names):
        """True when some of the named experiments have no results (the claim is skipped)."""
        return not have.issuperset(names)

    text = "On reach/constant, VF global beats all others and hits the target constantly; VF local is second; " \
           "CMA-ES and REINFORCE stall at a local optimum, about equally."
    if not missing("fig5_2_constant"):
        res = _results(out, by_name["fig5_2_constant"])
        d = {lr: _last5(res, _by_learner(res, lr)) for lr in ("vf_global", "vf_local", "cma_es", "reinforce")}
        hit = res["methods"][_by_learner(res, "vf_global")]["last5_hit_rate_mean"]
        order = sorted(d, key=d.get)
        worse, better = max(d["cma_es"], d["reinforce"]), min(d["cma_es"], d["reinforce"])
        parts = [order[0] == "vf_global", hit >= HIT_CONSTANTLY, order[1] == "vf_local",
                 better > d["vf_local"], worse <= ABOUT_EQUAL * better]
        evidence = (f"final distance VF global {d['vf_global']:.3f}, VF local {d['vf_local']:.3f}, CMA-ES "
                    f"{d['cma_es']:.3f}, REINFORCE {d['reinforce']:.3f}; VF global hit rate {hit:.1%}; "
                    f"CMA-ES/REINFORCE ratio {worse / max(better, 1e-12):.2f}")
        rows.append({"claim": text, "verdict": _verdict(all(parts)), "evidence": evidence})

    text = "Softmax beats epsilon-greedy for both VF methods."
    if not missing("fig5_3_epsilon_greedy"):
        res = _results(out, by_name["fig5_3_epsilon_greedy"])
        pairs = {lr: (_last5(res, _by_learner(res, lr)), _last5(res, _by_learner(res, lr, "epsilon_greedy")))
                 for lr in ("vf_local", "vf_global")}
        evidence = "; ".join(f"{lr}: softmax {s:.3f} vs epsilon-greedy {e:.3f}" for lr, (s, e) in pairs.items())
        rows.append({"claim": text, "verdict": _verdict(all(s < e for s, e in pairs.values())), "evidence": evidence})

    text = "On reach/binary every Hebbian method keeps its performance; CMA-ES gets worse."
    if not missing("fig5_2_constant", "fig5_2_binary"):
        const, binary = _results(out, by_name["fig5_2_constant"]), _results(out, by_name["fig5_2_binary"])
        change = {lr: _last5(binary, _by_learner(binary, lr)) - _last5(const, _by_learner(const, lr))
                  for lr in ("reinforce", "vf_local", "vf_global", "cma_es")}
        holds = all(change[lr] <= KEEPS_TOLERANCE for lr in ("reinforce", "vf_local", "vf_global")) and \
            change["cma_es"] > KEEPS_TOLERANCE
        evidence = "change of final distance, binary minus constant: " + ", ".join(
            f"{lr} {v:+.3f}" for lr, v in change.items())
        rows.append({"claim": text, "verdict": _verdict(holds), "evidence": evidence})

    text = "With complex states, constant/bit/OR targets are learned; XOR is not: the best the two-layer " \
           "network finds hits one target and nearly the other."
    names = ["fig5_4_complex_constant", "fig5_5_complex_bit", "fig5_6_complex_or", "fig5_7_complex_xor"]
    if not missing(*names):
        hits = {}
        for n in names:
            res = _results(out, by_name[n])
            hits[n.split("complex_")[1]] = res["methods"][_by_learner(res, "vf_global")]["last5_hit_rate_mean"]
        xor_spec = by_name["fig5_7_complex_xor"]
        per_pattern = greedy_by_pattern(out, xor_spec, xor_spec.methods[0])
        # XOR = 0 (target (+R, 0)) for patterns 00 and 11, XOR = 1 for 01 and 10.
        per_target = np.stack([per_pattern[:, [0, 3]].mean(axis=1), per_pattern[:, [1, 2]].mean(axis=1)], axis=1)
        shape = sum(np.nanmin(row) < 0.5 and np.nanmax(row) <= NEARLY for row in per_target)
        holds = all(hits[k] >= LEARNED for k in ("constant", "bit", "or")) and hits["xor"] < LEARNED \
            and shape == len(per_target)
        evidence = ("sampled hit rate over the last 5 %: " + ", ".join(f"{k} {v:.1%}" for k, v in hits.items())
                    + f"; XOR's final greedy policy hits one target and nearly the other in {shape} of "
                    f"{len(per_target)} runs")
        details = ("XOR final greedy mean distance to (+R,0) / (-R,0) per run: "
                   + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in per_target)
                   + "; the same per pattern of the first two bits (00/01/10/11), per run: "
                   + ", ".join("/".join(f"{d:.2f}" for d in row) for row in per_pattern))
        rows.append({"claim": text, "verdict": _verdict(holds), "evidence": evidence, "details": details})

    text = "On navigate, the final distance shrinks towards 0 over 1000 episodes without hitting walls, and " \
           "some episodes hit the target in every run."
    if not missing("fig5_12_navigate"):
        spec = by_name["fig5_12_navigate"]
        runs = results_lib.load_runs(pathlib.Path(out) / spec.name, spec, spec.methods[0])
        tail = results_lib.last5_episodes(spec)
        first = np.mean([r["final_distance"][:tail].mean() for r in runs])
        last = np.mean([r["final_distance"][-tail:].mean() for r in runs])
        walls = np.mean([r["wall_hit"][-tail:].mean() for r in runs])
        runs_with_hits = sum(bool(r["hit"].any()) for r in runs)
        holds = last <= NAVIGATE_NEAR and last <= NAVIGATE_SHRINK * first and walls <= NAVIGATE_WALLS \
            and runs_with_hits == len(runs)
        evidence = (f"mean final BFS distance first 5 % {first:.2f}, last 5 % {last:.2f} cells; wall-hit rate "
                    f"last 5 % {walls:.1%}; runs with a target hit {runs_with_hits}/{len(runs)}")
        rows.append({"claim": text, "verdict": _verdict(holds), "evidence": evidence})
    return rows


def figures(out, specs) -> None:
    """Figure 5.8: the learning curves of the four complex-state tasks in one figure."""
    from snn_arm import plots

    complex_dirs = [pathlib.Path(out) / s.name for s in specs if s.task.startswith("complex_")]
    if complex_dirs:
        plots.learning_curves_figure(complex_dirs, pathlib.Path(out) / "fig5_8_complex.png",
                                     labels=[d.name.split("complex_")[-1] for d in complex_dirs],
                                     title="reach/complex_*: VF global (softmax), the four target rules (fig 5.8)")


RULES_TITLE = "How the verdicts are decided:"  # every part's rules follow this line


def section(out, specs, rows) -> list[str]:
    """The claims (``rows`` of ``claims``) with their verdicts and the rules behind them, as markdown lines."""
    lines = ["### Claims of the thesis", ""]
    for row in rows:
        details = f" ({row['details']})" if row.get("details") else ""
        lines += [f"- {row['claim']} — {row['verdict']}: {row['evidence']}{details}"]
    lines += ["", RULES_TITLE, "", CLAIM_RULES, ""]
    if (pathlib.Path(out) / "fig5_8_complex.png").exists():
        lines += ["Figure 5.8, the complex-state tasks together:", "", "![fig5_8](fig5_8_complex.png)", ""]
    return lines
