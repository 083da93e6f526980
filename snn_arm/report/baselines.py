"""The report's page "Deep-RL baselines" (BASELINES.md beside REPORT.md): Stable-Baselines3's PPO
and A2C (``snn_arm.learners.deep``) on the tasks of the SNN specs they sit beside — the same task,
settings, episode budget, seeds and evaluation — and which family is ahead, task by task. Written
from the summaries alone (``write``), so the committed report folder, which keeps no run files, can
be compared with the baselines' runs whenever they are added.

Every verdict is computed by the rules in ``RULES`` from the two specs' summaries (results.json,
made from the run files: per run, its last 5 % of episodes); intervals are 95 % bootstrap ones of
the run-by-run differences (``snn_arm.stats``): run r of both specs met the same task states, its
seeds being the spec's seed and r alone.
"""

from __future__ import annotations

import pathlib

import numpy as np

from snn_arm import files, stats, suite
from snn_arm import results as results_lib
from snn_arm import spec as spec_lib
from snn_arm.learners import plugins
from snn_arm.report import beyond_xor, delayed, thesis

TITLE = "Deep-RL baselines on the same tasks"
SPEC_GLOB = "baselines_*.toml"
PAGE, VERDICTS = "BASELINES.md", "baselines_verdicts.json"
DEEP = "deep RL"  # the family of snn_arm.learners.deep's learners (plugins.FAMILIES)

# The spec each baselines spec sits beside: the same task, task settings, episodes, seed and evaluation
# (tests/test_baselines.py checks it).
BESIDE = {
    "baselines_reach_constant": "fig5_2_constant",
    "baselines_reach_binary": "fig5_2_binary",
    "baselines_reach_complex_constant": "fig5_4_complex_constant",
    "baselines_reach_complex_bit": "fig5_5_complex_bit",
    "baselines_reach_complex_or": "fig5_6_complex_or",
    "baselines_reach_complex_xor": "fig5_7_complex_xor",
    "baselines_reach_complex_parity": "beyond_parity_hidden",
    "baselines_navigate_default": "fig5_12_navigate",
    "baselines_navigate_sparse": "beyond_navigate_sparse",
    "baselines_navigate_generated": "beyond_navigate_generated",
    "baselines_navigate_maze": "beyond_maze",
    "baselines_cartpole_balance": "beyond_cartpole",
    "baselines_cartpole_swingup": "beyond_cartpole_swingup",
    "baselines_pendulum_swingup": "beyond_pendulum",
}
SOLVED_HITS = 0.9  # reach and navigate/default: solved at a mean sampled hit rate >= this over the last 5 %
MISSED = ("**missed**", "**not reached**")  # the report's verdicts of a target its methods miss
TARGET_GROUPS = (beyond_xor.HIDDEN, beyond_xor.EXPLORATION)  # its targets of learning (not its cost's)
WRAPPER_COST = "wrapper_cost"  # benchmarks/wrapper_cost.py's folder in the report folder: PPO without the wrapper
# Report targets on a spec no baselines spec sits beside, whose task one poses at the same or a larger
# budget: the exploration targets (5 000 episodes) beside the constant reach tasks' baselines (25 000 and
# 50 000), and the novelty variant on the generated maps (the same 30 maps and episodes as the spec the
# generated maps' baselines sit beside), and the hidden layer's symmetry breaking on parity (the same
# task, episodes and seed as the parity spec the parity baselines sit beside).
ALSO_BESIDE = {"beyond_constant_exploration": "baselines_reach_constant",
               "beyond_constant_exploration_complex": "baselines_reach_complex_constant",
               "beyond_navigate_generated_novelty": "baselines_navigate_generated",
               "beyond_parity_hidden_init": "baselines_reach_complex_parity"}

RULES = f"""\
- Each baselines spec is compared with the spec it sits beside ({", ".join(f"`{b}`" for b in BESIDE.values())}),
  whose methods are the *SNN rules* (the spiking network's reward-modulated rules) and the *black box* (CMA-ES);
  the *deep-RL* family is PPO and A2C. A family's entry on a task is its method with the best mean.
- The metric: the mean return over the last 5 % of episodes on dm_control's tasks; the sampled hit rate over the
  last 5 % on sparse navigation and the maze (their goals are about hits); the final distance over the last 5 %
  (lower is better) on reach and navigate/default. *Ahead*: the 95 % bootstrap interval of the run-by-run difference
  of the two families' entries (run r against run r, the same task states, over the runs both specs have)
  excludes 0; otherwise *level*.
- *Solved*: dm_control's return targets ({", ".join(f"{v:.0f} on {d}/{t}"
                                           for (d, t), v in delayed.RETURN_TARGETS.items())}); sparse navigation
  when >= {delayed.NAVIGATE_RUNS:.0%} of the runs hit in >= {delayed.NAVIGATE_HITS:.0%} of their last 5 %;
  the maze at a mean hit rate >= {delayed.MAZE_HITS:.0%}; reach and navigate/default at a mean sampled hit rate
  >= {SOLVED_HITS:.0%} over the last 5 %.
- *The report's missed targets*: each target of REPORT.md (its `verdicts.json`) that the report's methods miss (a
  beyond-XOR target: that none of its methods meets), on a spec a baselines spec sits beside, or whose task one
  runs at the same or a larger budget ({", ".join(f"`{b}` beside `{t}`" for t, b in ALSO_BESIDE.items())}):
  *the learning rules are the limit* when a deep-RL method solves the task by the rule above (the report's own
  target rule on dm_control's tasks and the maze), else *the task as posed is the limit* (as far as these
  baselines, at their spec's hyperparameters, show).
- *Is the wrapper the bottleneck?* (dm_control's tasks): PPO with the spec's hyperparameters, `repeat` and run seeds
  on dm_control's own task — its float observation flattened, its continuous force from a Gaussian policy
  (`benchmarks/wrapper_cost.py`) — against the spec's PPO through the bins and bits, run r against run r: *the
  wrapper costs* when the 95 % interval of continuous minus bins is above 0, *helps* when below, else no cost the
  runs resolve.
- *Cost* (each baselines spec's header): its runs' time, each run's own summed (its summary's
  `cpu_time_of_runs`), in core-hours: what rerunning the spec takes on one core.
"""


def _summary(out, name) -> dict | None:
    return results_lib.read_summary(pathlib.Path(out) / name)


def metric(spec: spec_lib.Spec) -> tuple[str, int]:
    """(summary key per run, +1 when higher is better / -1 when lower is)."""
    if suite.score(spec.domain) == "return":
        return "last5_return_per_run", 1
    if spec.domain == "navigate" and (delayed.is_sparse(spec) or spec.task.startswith("maze")):
        return "last5_hit_rate_per_run", 1
    return "last5_final_distance_per_run", -1


def _metric_name(key: str) -> str:
    """A summary key's words: "last5_final_distance_per_run" -> "final distance"."""
    return key.removeprefix("last5_").removesuffix("_per_run").replace("_", " ")


def solved(spec: spec_lib.Spec, m: dict) -> bool:
    """Whether a method's summary meets the task's target (``RULES``)."""
    if suite.score(spec.domain) == "return":
        return float(np.mean(m["last5_return_per_run"])) >= delayed.RETURN_TARGETS[(spec.domain, spec.task)]
    hits = np.asarray(m["last5_hit_rate_per_run"], float)
    if spec.domain == "navigate" and spec.task.startswith("maze"):
        return float(hits.mean()) >= delayed.MAZE_HITS
    if spec.domain == "navigate" and delayed.is_sparse(spec):
        return float((hits >= delayed.NAVIGATE_HITS).mean()) >= delayed.NAVIGATE_RUNS
    return float(hits.mean()) >= SOLVED_HITS


def _entries(spec, summary) -> dict:
    """{family: (method name, its summary)}: per family the method with the best mean."""
    key, sign = metric(spec)
    best = {}
    for name, m in summary["methods"].items():
        fam = plugins.family(m["learner"])
        if fam not in best or sign * np.mean(m[key]) > sign * np.mean(best[fam][1][key]):
            best[fam] = (name, m)
    return best


def compare(spec, beside, ours: dict, theirs: dict) -> dict:
    """The deep-RL entry against each family of the spec beside: per family, the run-by-run
    difference (deep RL minus it, signed so that > 0 means deep RL is better) and the verdict."""
    key, sign = metric(spec)
    deep = _entries(spec, ours).get(DEEP)
    rows = {}
    if deep is None:
        return rows
    for fam, (name, m) in _entries(beside, theirs).items():
        n = min(len(deep[1][key]), len(m[key]))
        d = stats.bootstrap_ci(sign * (np.asarray(deep[1][key][:n], float) - np.asarray(m[key][:n], float)))
        verdict = "deep RL ahead" if d[1] > 0 else f"{fam} ahead" if d[2] < 0 else "level"
        rows[fam] = {"deep": deep[0], "other": name, "runs": n, "difference": d, "verdict": verdict,
                     "deep_solved": solved(spec, deep[1]), "other_solved": solved(beside, m)}
    return rows


def _pairs(out, specs):
    for spec in specs:
        name = BESIDE.get(spec.name)
        theirs = _summary(out, name) if name else None
        beside = results_lib.summary_spec(pathlib.Path(out) / name) if theirs else None
        yield spec, name, beside, _summary(out, spec.name), theirs


def claims(out, specs) -> list[dict]:
    """Per baselines spec: which family is ahead on its task; then which tasks deep RL solves that no
    SNN rule does, and the reverse."""
    rows, deep_only, snn_only = [], [], []
    for spec, name, beside, ours, theirs in _pairs(out, specs):
        if theirs is None:
            rows.append({"claim": f"{spec.name}: deep RL against the SNN rules", "verdict": "**not compared**",
                         "evidence": f"no results of {name or 'a spec beside it'} in this folder", "spec": spec.name})
            continue
        found = compare(spec, beside, ours, theirs)
        for fam, c in found.items():
            key = _metric_name(metric(spec)[0])
            rows.append({"claim": f"{spec.name}: deep RL against the {fam}", "verdict": f"**{c['verdict']}**",
                         "evidence": f"{c['deep']} minus {c['other']} ({name}), {key} over the last 5 %, better "
                                     f"when > 0, run by run over {c['runs']} runs: {stats.fmt_ci(*c['difference'])}",
                         "spec": spec.name})
        snn = found.get("SNN rules")
        if snn is not None:
            task = f"{spec.domain}/{spec.task}"
            if snn["deep_solved"] and not snn["other_solved"]:
                deep_only.append(task)
            if snn["other_solved"] and not snn["deep_solved"]:
                snn_only.append(task)
    compared = [r for r in rows if r["verdict"] != "**not compared**"]
    if compared:
        rows.append({"claim": "Tasks deep RL solves that no SNN rule does", "spec": None,
                     "verdict": f"**{len(deep_only)}**", "evidence": ", ".join(deep_only) or "none"})
        rows.append({"claim": "Tasks an SNN rule solves that deep RL does not", "spec": None,
                     "verdict": f"**{len(snn_only)}**", "evidence": ", ".join(snn_only) or "none"})
    return rows


def _fmt(key: str, m: dict) -> str:
    """A method's metric over its runs: mean and 95 % bootstrap interval."""
    ci = stats.bootstrap_ci(m[key])
    return stats.fmt_ci(*ci, percent=True) if "hit_rate" in key else stats.fmt_ci(*ci, digits=3)


def _missed_targets(verdicts) -> list[tuple[str, str, str]]:
    """(spec, claim, what the report says) per target of the report's ``verdicts.json`` its methods miss.
    The delayed part judges a spec's target once, on its best method (``spec`` field); the beyond_xor part
    judges every method and names the spec first, in backticks: its target is missed when no method meets it."""
    missed, per_target = [], {}
    for part in verdicts.values():
        for c in part["claims"]:
            if "spec" in c:
                if c["verdict"] in MISSED:
                    missed.append((c["spec"], c["claim"],
                                   f"{c['verdict'].strip('*')} by the report's methods: {c['evidence']}"))
            elif c.get("group") in TARGET_GROUPS and c["verdict"].startswith((beyond_xor.MET, beyond_xor.NOT_MET)):
                per_target.setdefault((c["group"], beyond_xor.spec_of(c)), []).append(c)
    for (group, spec), rows in per_target.items():
        if all(c["verdict"].startswith(beyond_xor.NOT_MET) for c in rows):
            closest = min(rows, key=lambda c: beyond_xor.shortfall_points(c["verdict"]))
            by = f"any of its {len(rows)} methods; the closest," if len(rows) > 1 else "its method,"
            missed.append((spec, f"{group}: `{spec}`",
                           f"not met by {by} {closest['claim'].split('), ', 1)[1]}: {closest['evidence']}"))
    return missed


def _budget(out, target, episodes) -> str:
    """A baselines spec's episode budget beside a target's spec: the same for the specs it sits beside (the
    tests check it), else compared with the episodes the target's folder was run with."""
    if target not in ALSO_BESIDE:
        return "the same budget"
    try:
        theirs = results_lib.summary_spec(pathlib.Path(out) / target).episodes
    except FileNotFoundError:  # no folder of the target's: its declared budgets (test_baselines checks them)
        return "the same or a larger budget"
    return "the same budget" if episodes == theirs else "a larger budget" if episodes > theirs else "a smaller budget"


def _run_time(seconds: float) -> str:
    """A baselines spec's runs' time, each run's summed (what rerunning it takes on one core)."""
    return f"{seconds / 3600:.1f} core-hours" if seconds >= 3600 else f"{seconds / 60:.2g} core-minutes"


def target_claims(out, specs) -> list[dict]:
    """The report's targets the SNN rules miss (its ``verdicts.json``), each whose spec a baselines spec
    sits beside or whose task one poses at the same or a larger budget (``specs``: the baselines specs with
    a summary in ``out``, as ``write`` read them): does deep RL, through the same bins and bits, solve the
    task? If it does, the learning rules are the limit; if not, the task as posed is, as far as these
    baselines show."""
    path = pathlib.Path(out) / "verdicts.json"
    if not path.exists():
        return []
    baselines_of = {**{beside: name for name, beside in BESIDE.items()}, **ALSO_BESIDE}
    run = {spec.name: spec for spec in specs}
    rows = []
    for target, claim, said_there in _missed_targets(files.read_json(path, "verdicts file")):
        name = baselines_of.get(target)
        if name is None:
            continue
        row = {"claim": f"{claim} ({said_there})", "spec": name}
        if name not in run:
            rows.append({**row, "verdict": "**not compared**",
                         "evidence": f"`{name}` not run yet: snn-arm run tasks/{name}.toml"})
            continue
        spec, ours = run[name], _summary(out, name)
        key, _ = metric(spec)
        deep = {method: m for method, m in ours["methods"].items() if plugins.family(m["learner"]) == DEEP}
        solvers = [method for method, m in deep.items() if solved(spec, m)]
        said = ", ".join(f"{method} {_fmt(key, m)}" for method, m in deep.items())
        budget = _budget(out, target, spec.episodes)
        rows.append({**row, "verdict": "**the learning rules are the limit**" if solvers
                     else "**the task as posed is the limit**",
                     "evidence": f"deep RL on the same task, bins and bits, at {budget} (`{name}`, {spec.runs} runs x "
                                 f"{spec.episodes} episodes), {_metric_name(key)} over the last 5 %: {said}; "
                                 + (f"{', '.join(solvers)} solves it" if solvers else
                                    "neither solves it (at the hyperparameters of the spec)")})
    return rows


def wrapper_claims(out, specs) -> list[dict]:
    """Per dm_control baselines spec with results: PPO on dm_control's own task (continuous observation and
    force, ``benchmarks/wrapper_cost.py``'s summary) against the spec's PPO through bins and bits, run by run
    (the same run seeds, so run r's episodes start in the same states), beside the published returns."""
    rows = []
    for spec in specs:
        ppo = next((m for m in (_summary(out, spec.name) or {"methods": {}})["methods"].values()
                    if m["learner"] == "ppo"), None)
        if suite.score(spec.domain) != "return" or ppo is None:
            continue
        row = {"claim": f"{spec.domain}/{spec.task}: is the wrapper the bottleneck?", "spec": spec.name}
        path = pathlib.Path(out) / WRAPPER_COST / f"{spec.name}.json"
        ours = files.read_json(path, "wrapper-cost summary") if path.exists() else None
        if ours is None or ours["episodes"] != spec.episodes:
            why = (f"not measured yet: python benchmarks/wrapper_cost.py tasks/{spec.name}.toml" if ours is None
                   else f"{path} holds {ours['episodes']} episodes a run, the spec {spec.episodes}: rerun it")
            rows.append({**row, "verdict": "**not compared**", "evidence": why})
            continue
        continuous = np.asarray(ours["last5_return_per_run"], float)
        wrapped = np.asarray(ppo["last5_return_per_run"], float)
        n = min(continuous.size, wrapped.size)
        d = stats.bootstrap_ci(continuous[:n] - wrapped[:n])
        verdict = ("the wrapper costs" if d[1] > 0 else "the wrapper helps" if d[2] < 0
                   else "no cost the runs resolve")
        published = ", ".join(f"{agent} {v:.1f}" for agent, v in delayed.PUBLISHED[(spec.domain, spec.task)].items())
        rows.append({**row, "verdict": f"**{verdict}**",
                     "evidence": f"PPO on dm_control's own task (its float observation, a Gaussian force), "
                                 f"{n} runs x {spec.episodes} episodes: {stats.fmt_ci(*stats.bootstrap_ci(continuous))}"
                                 f"; through the bins and bits: {stats.fmt_ci(*stats.bootstrap_ci(wrapped))}; "
                                 f"continuous minus bins, run by run: {stats.fmt_ci(*d)} (return over the last 5 %; "
                                 f"published after {delayed.PUBLISHED_EPISODES:,} episodes: {published})"})
    return rows


def target_section(rows) -> list[str]:
    if not rows:
        return []
    return (["### The report's missed targets: is the task as posed the limit?", ""]
            + [f"- {r['claim']} — {r['verdict']}: {r['evidence']}" for r in rows] + [""])


def section(out, specs, rows, wrapper=()) -> list[str]:
    lines = ["### Deep RL beside the spiking network", ""]
    for spec, name, beside, ours, theirs in _pairs(out, specs):
        key, _ = metric(spec)
        label = _metric_name(key)
        seconds = ours.get("cpu_time_of_runs") if ours else None  # what rerunning it costs, for whoever enters
        cost = "" if seconds is None else f"; its runs took {_run_time(seconds)}"
        lines += [f"**{spec.name}** — {spec.domain}/{spec.task}, {spec.runs} runs x {spec.episodes} episodes, beside "
                  f"`{name}`{cost}", "", f"| method | family | spec | {label}, last 5 % [95 % CI] | solved |",
                  "|---|---|---|---|---|"]
        for s, summary in ((spec, ours), (beside, theirs)):
            for method, m in (summary or {"methods": {}})["methods"].items():
                lines.append(f"| {method} | {plugins.family(m['learner'])} | {s.name} | {_fmt(key, m)} | "
                             f"{'yes' if solved(s, m) else 'no'} |")
        lines += [""] + [f"- {r['claim'].split(': ', 1)[1]} — {r['verdict']}: {r['evidence']}"
                         for r in rows if r["spec"] == spec.name] + [""]
    lines += [f"- {r['claim']} — {r['verdict']}: {r['evidence']}" for r in rows if r["spec"] is None]
    if wrapper:
        lines += ["", "### Is the wrapper the bottleneck?", ""]
        lines += [f"- {r['claim']} — {r['verdict']}: {r['evidence']}" for r in wrapper]
    lines += ["", thesis.RULES_TITLE, "", RULES, ""]
    return lines


def figures(out, specs) -> None:
    """Per baselines spec, every method's per-run metric beside the methods of the spec it sits
    beside (one dot per run), into the baselines spec's figures folder."""
    from snn_arm import plots

    for spec, name, _, ours, theirs in _pairs(out, specs):
        key, sign = metric(spec)
        methods = [(method, m) for summary in (ours, theirs) if summary for method, m in summary["methods"].items()]
        fig, ax = plots.plt.subplots(figsize=(8, 0.5 + 0.45 * len(methods)), layout="constrained")
        for k, (_, m) in enumerate(methods):
            values = np.asarray(m[key], float)
            ax.plot(values, np.full(values.size, k) + np.linspace(-0.15, 0.15, values.size), "o", ms=3, alpha=0.6)
            ax.plot([values.mean()] * 2, [k - 0.3, k + 0.3], color="k", lw=1.5)
        ax.set_yticks(range(len(methods)), [f"{method} ({plugins.family(m['learner'])})" for method, m in methods])
        ax.invert_yaxis()
        label = _metric_name(key)
        ax.set(xlabel=f"{label}, last 5 % of episodes ({'higher' if sign > 0 else 'lower'} is better)")
        # "beside" on its own line: a long spec name would be cut at the figure's edge
        ax.set_title(f"{spec.domain}/{spec.task}: one dot per run, bar: mean\nbeside {name}", fontsize=10)
        ax.grid(alpha=0.3, axis="x")
        plots._save(fig, plots.figures_dir(pathlib.Path(out) / spec.name) / "versus_snn.png")


def _label(specs, tasks_dir) -> str:
    """Whether the baselines specs ran with their own runs and episodes, and which have not run."""
    declared = {p.stem: spec_lib.load_spec(p, stored=True) for p in sorted(pathlib.Path(tasks_dir).glob(SPEC_GLOB))}
    scaled = [s for s in specs if s.name in declared and (s.runs, s.episodes) != (declared[s.name].runs,
                                                                                  declared[s.name].episodes)]
    missing = [n for n in declared if n not in {s.name for s in specs}]
    label = ("Scaled down: " + ", ".join(f"{s.name} {s.runs} x {s.episodes}" for s in scaled) + " runs x episodes"
             if scaled else "The specs' own runs and episodes")
    return label + (f"; not run yet: {', '.join(missing)}" if missing else "")


def write(out, tasks_dir="tasks") -> pathlib.Path:
    """``out/BASELINES.md`` and ``out/baselines_verdicts.json`` from the summaries in ``out``: every
    baselines spec of ``tasks_dir`` that has one, against the SNN spec it sits beside."""
    out = pathlib.Path(out)
    names = sorted(p.stem for p in pathlib.Path(tasks_dir).glob(SPEC_GLOB))
    specs = [results_lib.summary_spec(out / n) for n in names if (out / n / "results.json").exists()]
    if not specs:
        raise FileNotFoundError(f"no results in {out} of any baselines spec ({tasks_dir}/{SPEC_GLOB})")
    rows, targets, label = claims(out, specs), target_claims(out, specs), _label(specs, tasks_dir)
    wrapper = wrapper_claims(out, specs)
    lines = [f"# {TITLE}", "", f"> {label}", ""] + target_section(targets) + section(out, specs, rows, wrapper)
    for spec in specs:
        pngs = sorted((out / spec.name).glob("figures/*.png"), key=lambda p: (p.stem != "versus_snn", p.stem))
        lines += [f"![{png.stem}]({png.relative_to(out).as_posix()})" for png in pngs] + [""]
    files.write_json(out / VERDICTS, {"label": label, "claims": rows + targets + wrapper}, indent=1)
    path = out / PAGE
    files.atomic_write(path, lambda f: f.write("\n".join(lines).encode()))
    return path
