"""The leaderboard across tasks: every run's score normalised per task, 0 = the random policy's mean on
the task and 1 = the task's target or optimum, and aggregated per family and per method the way the field
reports RL benchmarks (``stats.aggregate_ci``: interquartile mean and optimality gap with stratified
bootstrap intervals; ``stats.improvement_ci``: probability of improvement; ``stats.performance_profile``;
all by rliable, Agarwal et al., NeurIPS 2021). docs/leaderboard.md, "Across tasks", says why each choice.

- ``TARGETS``: per domain the value a score of 1 stands for, and where it comes from.
- The random policy's mean is measured, never typed: ``snn-arm random-policy`` plays the network at zero
  weights (every action bit a fair coin) on each task of the board (``write_random``); the committed
  means are in renders/random_policy.json.
- A *task* of the aggregate is a section of the board (a task with its arguments, at one training
  budget); a method's runs on it are those of its tuned row (its best setting, confirmed on fresh seeds;
  its spec's setting where it is not tuned). A family's runs on a task are those of its best method there.
  Tasks with other numbers of runs keep all their runs and weigh alike (``by_tasks``; ``stats``).
"""

from __future__ import annotations

import ast
import hashlib
import json
import math
import pathlib

import numpy as np

from snn_arm import files, stats, suite
from snn_arm.learners import plugins

FIGURE_SUFFIX = "_aggregate.png"
# The random policy's mean is measured until its standard error is at most PRECISION of the score's scale
# |target - mean|, so a normalised score's zero is known to +-0.01 (one standard error).
PRECISION = 0.01
MIN_EPISODES, MAX_EPISODES, BLOCK = 100, 20_000, 100
PROFILE_TAUS = np.linspace(0.0, 1.0, 101)

# What a normalised score of 1 is, per domain (the metric is suite.score's): the value and where it comes from.
TARGETS = {
    "reach": (0.0, "final distance 0: the end effector on the target, which a pose of quarter-turn joints "
                   "reaches exactly (docs/tasks.md, reach)"),
    "navigate": (0.0, "final distance 0 cells: the end effector in the target cell, which ends the episode "
                      "(docs/tasks.md, navigate)"),
    "cartpole": (1000.0, "return 1000: dm_control's reward is at most 1 per control step, over its 1000 control "
                         "steps; an upper bound, below reach on the swing-up, which starts hanging"),
    "pendulum": (1000.0, "return 1000: dm_control's reward is at most 1 per control step, over its 1000 control "
                         "steps; an upper bound, below reach: the pendulum starts hanging"),
}


def target(domain: str, task: str) -> tuple[float, str]:
    """(value, where it comes from) of a normalised score of 1 on ``domain/task``; ValueError for a task
    without a stated target."""
    if domain not in TARGETS:
        raise ValueError(f"{domain}/{task} has no stated target for the normalised score: add one to "
                         f"snn_arm.aggregate.TARGETS (known: {', '.join(TARGETS)})")
    return TARGETS[domain]


def task_key(domain: str, task: str, task_kwargs: dict) -> tuple:
    """A task with its arguments, as the leaderboard groups rows: (domain, task, repr of the sorted arguments)."""
    return domain, task, repr(sorted(task_kwargs.items()))


def task_text(key: tuple) -> str:
    """A task key as text: "domain/task (argument value, ...)"; a map (a string of several lines) by its size
    and the start of its SHA-256, so that two maps have two names."""
    domain, name, kwargs = key
    items = ast.literal_eval(kwargs)  # task_key's repr of the sorted arguments

    def argument(k, v):
        if isinstance(v, str) and "\n" in v.strip("\n"):
            rows = v.strip("\n").split("\n")
            digest = hashlib.sha256(v.encode()).hexdigest()[:8]
            return f"{k}: a {max(map(len, rows))} x {len(rows)} map, sha256 {digest}"
        return f"{k} {v if isinstance(v, str) else json.dumps(v)}"

    return f"{domain}/{name}" + (f" ({', '.join(argument(k, v) for k, v in items)})" if items else "")


def normalise(values, random_mean: float, goal: float) -> np.ndarray:
    """(value - random mean) / (target - random mean): 0 at the random policy's mean, 1 at the target; for a
    final distance (target 0) that is 1 - value / random mean."""
    if not (math.isfinite(random_mean) and math.isfinite(goal)) or goal == random_mean:
        raise ValueError(f"cannot normalise: the random policy's mean {random_mean} must differ from the target "
                         f"{goal}, both finite")
    return (np.asarray(values, float) - random_mean) / (goal - random_mean)


# --- the random policy ---------------------------------------------------------------

def measure_random(domain: str, task: str, task_kwargs: dict, seed: int = 0, precision: float = PRECISION,
                   max_episodes: int = MAX_EPISODES) -> dict:
    """The random policy's mean of the task's metric (``suite.score``) per episode: the network at zero weights
    (a softmax over equal potentials, so every action bit a fair coin) played by the runner's own episode
    loop, in blocks of BLOCK episodes until the standard error is at most ``precision`` of |target - mean|
    (at least MIN_EPISODES, at most ``max_episodes``)."""
    from snn_arm import network as net
    from snn_arm import runner

    metric, goal = suite.score(domain), target(domain, task)[0]
    env = suite.load(domain, task, task_kwargs={**task_kwargs, "random": seed})
    network = net.Network.from_env(env)
    act = network.policy(np.zeros_like(network.theta), np.random.default_rng(seed), beta=1.0)
    values: list[float] = []
    while True:
        values += [float(runner.play_episode(env, act)[metric]) for _ in range(BLOCK)]
        x = np.array(values)
        se = float(x.std(ddof=1) / math.sqrt(x.size))
        if x.size >= max(MIN_EPISODES, max_episodes) or (x.size >= MIN_EPISODES
                                                        and se <= precision * abs(goal - x.mean())):
            break
    return {"domain": domain, "task": task, "task_kwargs": task_kwargs, "metric": metric, "mean": float(x.mean()),
            "std": float(x.std(ddof=1)), "standard_error": se, "episodes": int(x.size), "seed": seed,
            "target": goal}


def read_random(path) -> dict:
    """The measured random-policy means of ``path`` by task key; {} when there is no such file. ValueError
    naming the file and field when it is not one ``snn-arm random-policy`` wrote."""
    path = pathlib.Path(path)
    if not path.exists():
        return {}
    data = files.read_json(path, "random-policy file")
    tasks = data.get("tasks") if isinstance(data, dict) else None
    if not isinstance(tasks, list):
        raise ValueError(f"{path}: tasks: must be a list, as snn-arm random-policy writes it")
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    found = {}
    for k, t in enumerate(tasks):
        ok = (isinstance(t, dict) and all(isinstance(t.get(f), str) for f in ("domain", "task", "metric"))
              and isinstance(t.get("task_kwargs"), dict) and number(t.get("mean"))
              and number(t.get("standard_error")) and isinstance(t.get("episodes"), int) and t["episodes"] >= 1)
        if not ok:
            raise ValueError(f"{path}: tasks[{k}]: must hold domain, task, task_kwargs, metric, a finite mean and "
                             "standard_error, and episodes, as snn-arm random-policy writes them")
        found[task_key(t["domain"], t["task"], t["task_kwargs"])] = t
    return found


def write_random(tasks: list[tuple[str, str, dict]], path, command: str, progress=print) -> dict:
    """Measures the random policy on each of ``tasks`` ((domain, task, task_kwargs)) that ``path`` lacks and
    writes them all to ``path`` with the ``command`` that made it; returns the file's entries by task key."""
    from snn_arm import results

    path = pathlib.Path(path)
    found = read_random(path)
    for domain, task, kwargs in tasks:
        key = task_key(domain, task, kwargs)
        if key in found:
            continue
        found[key] = measure_random(domain, task, kwargs)
        e = found[key]
        progress(f"{task_text(key)}: random policy's mean {e['metric'].replace('_', ' ')} {e['mean']:.4f} "
                 f"(standard error {e['standard_error']:.4f}, {e['episodes']} episodes)")
        data = {"what": "the random policy's mean per episode of each task's metric (suite.score): the network at "
                        "zero weights, every action bit a fair coin; 0 of the leaderboard's normalised score",
                "command": command, "precision": PRECISION,
                "versions": results.versions(), "tasks": sorted(found.values(), key=lambda t: task_key(
                    t["domain"], t["task"], t["task_kwargs"]))}
        files.write_json(path, data, indent=1)  # after each task: a long measurement keeps what it has
    return found


# --- the aggregate ------------------------------------------------------------------

def tuned_rows(section: list[dict]) -> list[dict]:
    """Per method of a board section its tuned row: the best setting (confirmed on fresh seeds), else its spec
    setting (of several sources' spec rows, a sweep's and a report folder's, the one with the most runs, the
    first of those); finished rows only."""
    by_method: dict = {}
    for r in section:
        if r["status"] == "done":
            by_method.setdefault((r["method"], r["learner"]), []).append(r)
    return [next((r for r in rs if r["role"] in ("best", "spec = best")), max(rs, key=lambda r: r["runs"]))
            for rs in by_method.values()]


def scores(sections: dict, randoms: dict) -> tuple[dict, dict, list]:
    """(tasks, methods, left out) of the board's ``sections`` ({(task key, episodes): rows}):
    tasks {section: {"random": entry, "target": (value, why)}} for each section with a measured random mean;
    methods {(method, learner): {section: normalised scores of its tuned row, one per run}};
    left out [(section, why)] for the sections without one."""
    tasks, methods, left_out = {}, {}, []
    for section_key, section in sections.items():
        key = section_key[0]
        goal = target(key[0], key[1])
        if key not in randoms:
            left_out.append((section_key, "no random-policy mean measured"))
            continue
        tasks[section_key] = {"random": randoms[key], "target": goal}
        for r in tuned_rows(section):
            methods.setdefault((r["method"], r["learner"]), {})[section_key] = normalise(
                r["values"], randoms[key]["mean"], goal[0])
    return tasks, methods, left_out


def by_tasks(by_task: dict, keys) -> list[np.ndarray]:
    """The normalised scores on ``keys``, each task's runs, all of them: with as many runs on every task the stats
    are rliable's on the (runs x tasks) matrix; with other numbers, every task weighs the same (``stats``)."""
    return [np.asarray(by_task[k], float) for k in keys]


def runs_text(tasks: list[np.ndarray]) -> str:
    """How many runs per task: "30", or "10-30" when the tasks have other numbers."""
    sizes = sorted({t.size for t in tasks})
    return str(sizes[0]) if len(sizes) == 1 else f"{sizes[0]}-{sizes[-1]}"


def families(methods: dict) -> dict:
    """{family: {section: (method, normalised scores)}}: per task the family's method with the highest mean
    normalised score there."""
    found: dict = {}
    for (name, learner), by_task in methods.items():
        fam = found.setdefault(plugins.family(learner), {})
        for section_key, values in by_task.items():
            if section_key not in fam or values.mean() > fam[section_key][1].mean():
                fam[section_key] = (name, values)
    return dict(sorted(found.items(), key=lambda kv: _family_order(kv[0])))


def _family_order(name: str) -> int:
    names = [*plugins.FAMILIES, plugins.OTHER]
    return names.index(name) if name in names else len(names)


def summarise(sections: dict, randoms: dict) -> dict:
    """Every number of the page's "Across tasks" section and its figure."""
    tasks, methods, left_out = scores(sections, randoms)
    fams = families(methods)
    common = [k for k in tasks if all(k in by_task for by_task in fams.values())]
    out = {"tasks": tasks, "left_out": left_out, "common": common, "families": {}, "methods": {},
           "improvement": [], "profiles": {}}
    if len(fams) >= 1 and common:
        for fam, by_task in fams.items():
            x = by_tasks({k: v for k, (_, v) in by_task.items()}, common)
            out["families"][fam] = {"aggregate": stats.aggregate_ci(x), "runs": runs_text(x),
                                    "members": sorted({by_task[k][0] for k in common})}
            out["profiles"][fam] = stats.performance_profile(x, PROFILE_TAUS)
    names = list(fams)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = [k for k in tasks if k in fams[a] and k in fams[b]]
            if shared:
                xa = by_tasks({k: v for k, (_, v) in fams[a].items()}, shared)
                xb = by_tasks({k: v for k, (_, v) in fams[b].items()}, shared)
                out["improvement"].append((a, b, len(shared), stats.improvement_ci(xa, xb)))
    for (name, learner), by_task in methods.items():
        keys = [k for k in tasks if k in by_task]
        x = by_tasks(by_task, keys)
        out["methods"][(name, learner)] = {"family": plugins.family(learner), "tasks": len(keys), "runs": runs_text(x),
                                           "aggregate": stats.aggregate_ci(x)}
    return out


# --- the page and the figure ------------------------------------------------------------

def _methods_in_order(agg: dict) -> list:
    """The methods by family, then by IQM (highest first)."""
    return sorted(agg["methods"].items(), key=lambda kv: (_family_order(kv[1]["family"]),
                                                          -kv[1]["aggregate"]["IQM"][0]))


def _ci(t) -> str:
    return stats.fmt_ci(*t, digits=2)


def lines(agg: dict, section_title, figure_name: str, random_file) -> list[str]:
    """The "Across tasks" section of the leaderboard page (markdown lines)."""
    out = ["## Across tasks", "",
           f"![IQM and optimality gap per family and method, and the families' performance profiles]({figure_name})",
           "",
           "Every run's score normalised on its task: 0 = the random policy's mean there, 1 = the task's target or "
           "optimum. Per task and family the family's best method; per method its best setting confirmed on fresh "
           "seeds (its spec's setting where not tuned). *IQM*: the interquartile mean of all runs' normalised "
           "scores on all the tasks (the mean of the middle 50 %); *optimality gap*: the mean shortfall below 1; "
           "both with stratified-bootstrap 95 % intervals (runs resampled within each task). *P(X > Y)*: the "
           "probability that a run of X scores above a run of Y on the same task, averaged over the tasks they "
           "share. All by rliable (Agarwal et al., \"Deep Reinforcement Learning at the Edge of the Statistical "
           f"Precipice\", NeurIPS 2021). The random policy's means come from `{random_file}` "
           "(`snn-arm random-policy`).", ""]
    out += ["| task | metric | random policy's mean ± standard error (episodes) | target = 1 | where the target comes "
            "from |",
            "|---|---|---|---|---|"]
    for section_key, t in agg["tasks"].items():
        e = t["random"]
        out.append(f"| {section_title(section_key)} | {e['metric'].replace('_', ' ')} | {e['mean']:.3f} "
                   f"± {e['standard_error']:.3f} ({e['episodes']}) | {t['target'][0]:g} | {t['target'][1]} |")
    out.append("")
    for section_key, why in agg["left_out"]:
        out.append(f"Not in the aggregate: {section_title(section_key)} ({why}: `snn-arm random-policy` with the "
                   "leaderboard's inputs measures it)")
    if agg["left_out"]:
        out.append("")
    if agg["families"]:  # "; " between items: a task's title and a method's name may hold a comma
        out += [f"Families on the {len(agg['common'])} tasks every family has: "
                + "; ".join(section_title(k) for k in agg["common"]) + ".", "",
                "| family | methods (best per task) | tasks x runs | IQM [95 % CI] | optimality gap [95 % CI] |",
                "|---|---|---|---|---|"]
        for fam, f in agg["families"].items():
            out.append(f"| {fam} | {'; '.join(f['members'])} | {len(agg['common'])} x {f['runs']} | "
                       f"{_ci(f['aggregate']['IQM'])} | {_ci(f['aggregate']['optimality gap'])} |")
        out.append("")
    elif agg["tasks"]:
        out += ["No task has a row of every family: no family aggregate.", ""]
    for a, b, n, p in agg["improvement"]:
        out.append(f"- P({a} > {b}) = {_ci(p)} over the {n} tasks both have"
                   + (" - separated from 1/2" if p[1] > 0.5 or p[2] < 0.5 else " - not separated from 1/2"))
    if agg["improvement"]:
        out.append("")
    if agg["methods"]:
        out += ["Methods, each on the tasks it has (a method on other tasks is not comparable by these numbers):", "",
                "| method | family | tasks x runs | IQM [95 % CI] | optimality gap [95 % CI] |",
                "|---|---|---|---|---|"]
        for (name, _), m in _methods_in_order(agg):
            out.append(f"| {name} | {m['family']} | {m['tasks']} x {m['runs']} | {_ci(m['aggregate']['IQM'])} | "
                       f"{_ci(m['aggregate']['optimality gap'])} |")
        out.append("")
    return out


def figure(agg: dict, path: pathlib.Path) -> pathlib.Path:
    """IQM and optimality gap with their intervals per family (on the tasks they share) and per method (on its
    own tasks), and the families' performance profiles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {name: f"C{k}" for k, name in enumerate([*plugins.FAMILIES, plugins.OTHER])}
    def tasks(n):
        return f"{n} task" + ("" if n == 1 else "s")

    entries = [(f"{fam} (family, {tasks(len(agg['common']))})", fam, f["aggregate"], True)
               for fam, f in agg["families"].items()]
    entries += [(f"{name} ({tasks(m['tasks'])})", m["family"], m["aggregate"], False)
                for (name, _), m in _methods_in_order(agg)]
    height = 1.2 + 0.32 * max(len(entries), 4)
    fig, axes = plt.subplots(1, 3, figsize=(15, height), gridspec_kw={"width_ratios": [1, 1, 1.2]})
    for ax, name in zip(axes[:2], stats.AGGREGATES):
        for y, (_, fam, a, is_family) in enumerate(entries):
            point, low, high = a[name]
            ax.errorbar(point, y, xerr=[[point - low], [high - point]], fmt="s" if is_family else "o", capsize=3,
                        color=colours.get(fam, "k"), markerfacecolor=colours.get(fam, "k") if is_family else "white")
        ax.set_yticks(range(len(entries)), [e[0] for e in entries] if name == "IQM" else [""] * len(entries))
        ax.set_ylim(len(entries) - 0.5, -0.5)
        if agg["families"]:
            ax.axhline(len(agg["families"]) - 0.5, color="grey", linewidth=0.8)
        ax.set_xlabel(f"{name} of normalised scores (95 % CI)" + (", lower is better" if name != "IQM" else ""))
        ax.grid(axis="x", alpha=0.3)
    ax = axes[2]
    for fam, (profile, low, high) in agg["profiles"].items():
        ax.plot(PROFILE_TAUS, profile, color=colours.get(fam, "k"), label=fam)
        ax.fill_between(PROFILE_TAUS, low, high, color=colours.get(fam, "k"), alpha=0.2)
    ax.set_xlabel("normalised score tau")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_title(f"performance profiles, {len(agg['common'])} tasks every family has", fontsize=10)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    if agg["profiles"]:
        ax.legend(fontsize=8)
    fig.suptitle("Across tasks: 0 = the random policy's mean, 1 = the task's target", fontsize=11)
    fig.tight_layout()
    files.atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100))
    plt.close(fig)
    return path
