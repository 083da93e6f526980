"""Sweeps (``snn-arm sweep``): a spec's methods at many hyperparameter settings, many runs each,
every configuration x run one job, run on Ray Tune (``snn_arm.sweep.ray_tune``).

A sweep file (``tasks/sweeps/*.toml``)::

    spec = "../fig5_2_constant.toml"   # the experiment spec, relative to the sweep file
    runs = 30                          # runs (seeds) per configuration (default: the spec's)
    episodes = 5000                    # optional override of the spec's
    [grid]                             # "method name.field" = values
    "VF global.alpha" = [0.01, 0.02, 0.04]
    "VF global.beta" = [1.5, 2.5, 4.0]
    "CMA-ES.options.popsize" = [8, 30] # a field of a table parameter: "method.table.field"
    [confirm]                          # optional: the chosen settings again, on fresh seeds
    seed = 1

**Configurations.** Methods never interact (each run of each method is its own job), so one
method's fields are crossed with each other and never with another method's: the example has
3 x 3 configurations of VF global and 2 of CMA-ES. A configuration is the method at one setting
of its fields, the spec's other fields unchanged. A method the grid does not name runs at the
spec's setting (with ``[confirm]``: only in the confirmation stage, there being nothing to choose).

**Seeds.** A configuration keeps its method's name, so its run r has the seeds of run r of the
spec's method (``spec.run_seeds``: the task's states, the greedy evaluation's, the learner's
sampling) - every configuration of a method meets the same states and the same sampling noise,
and the configuration at the spec's setting gives exactly the run files of ``snn-arm run``.

**Choosing on other seeds than the ones reported.** The best of many configurations, measured on
the seeds it was chosen on, looks better than it is. With ``[confirm]``, once every grid job is
done, each tuned method's best configuration (lowest mean final distance over the last 5 % of
episodes, or highest return: ``metric``) and its spec setting run again with ``confirm.seed``
(fresh seeds for every run), and the leaderboard reports those.

Output folder::

    sweep.json                  the sweep as resolved and, per configuration, its per-run results
                                (while it runs: of each configuration finished so far; ``Ledger``)
    grid/<method>/<setting>/    one ``snn-arm run`` folder per configuration (spec.json with its one
    confirm/<method>/<setting>/ method, runs/, results.json), read by ``snn-arm plot``
    wall_time.json              seconds spent by every invocation of the sweep

A killed sweep continues with ``--resume``: a job whose run file exists is not run again, an
unfinished one continues from its checkpoint, and the files are those of an uninterrupted sweep;
on another machine, from sweep.json alone (``Ledger``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import pathlib
import re
import tomllib

import numpy as np

from snn_arm import checks, files, results, runner, suite
from snn_arm import learners as learners_lib
from snn_arm import spec as spec_lib

MAX_CONFIGURATIONS = 100  # default guard against a grid larger than meant (``max_configurations``)
METRICS = {"final_distance": -1, "return": +1}  # what "best" means: +1 the highest mean, -1 the lowest
SUMMARY_FILE = "sweep.json"
SEARCH_KINDS = ("uniform", "log_uniform")
_KEYS = ("spec", "runs", "episodes", "seed", "methods", "metric", "max_configurations", "grid", "search", "confirm")


class SweepError(ValueError):
    """A sweep field is wrong; the message names the field."""


@dataclasses.dataclass(frozen=True)
class Configuration:
    """One method of the spec at one setting of its swept fields, run into its own folder."""

    stage: str                      # "grid" or "confirm"
    setting: tuple                  # ((field path, value), ...) in the grid's order; None: the learner's default
    spec: spec_lib.Spec             # the spec with this one method, the stage's seed and runs

    @property
    def method(self) -> spec_lib.Method:
        return self.spec.methods[0]

    @property
    def folder(self) -> str:
        return f"{self.stage}/{self.method.slug}/{setting_name(self.setting)}"

    def unfinished_runs(self, out: pathlib.Path) -> list[int]:
        """The runs with neither a run file nor a divergence record in ``out/<folder>``."""
        return [r for r in range(self.spec.runs)
                if runner.checkpointed_episodes(self.spec, self.method, r, out / self.folder) < self.spec.episodes]


@dataclasses.dataclass(frozen=True)
class Sweep:
    name: str
    base: spec_lib.Spec             # the spec with the sweep's runs, episodes and seed, its selected methods
    metric: str
    fields: dict                    # method name -> ((field path, values), ...)
    confirm: dict | None            # {"seed", "runs"} of the confirmation stage
    definition: dict                # the sweep as stored in sweep.json (compared by --resume)
    configurations: tuple           # the grid stage's Configurations


def setting_name(setting) -> str:
    """A configuration's folder name: ``alpha_0.01-beta_1.5`` (``spec``: no swept field)."""
    def text(value):
        if value is None:
            return "default"
        if isinstance(value, bool):
            return str(value).lower()
        return re.sub(r"[^A-Za-z0-9.+-]+", "_", str(value))
    return "-".join(f"{path}_{text(value)}" for path, value in setting) or "spec"


def describe(setting) -> str:
    return ", ".join(f"{path} {'default' if v is None else v}" for path, v in setting) or "the spec's setting"


# --- the sweep file ------------------------------------------------------------------

def load_sweep(path) -> Sweep:
    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no sweep file {path}")
    try:
        data = tomllib.loads(files.read_bytes(path, "sweep file").decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SweepError(f"{path}: not valid TOML (UTF-8 text): {error}") from None
    return parse_sweep(data, path)


def _number(value, field, **bounds):
    try:
        return checks.number(value, field, **bounds)
    except ValueError as error:
        raise SweepError(str(error)) from None


def _table(data, key, allowed):
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise SweepError(f"{key}: must be a table ([{key}])")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise SweepError(f"{key}.{unknown[0]}: unknown field; valid fields: {', '.join(allowed)}")
    return table


def parse_sweep(data: dict, path) -> Sweep:
    """Checks a sweep (as loaded from TOML) field by field, and builds every configuration of its
    grid stage (each learner once), so that a bad sweep fails before any work."""
    path = pathlib.Path(path)
    if not spec_lib.FILE_NAME.fullmatch(path.stem):
        raise SweepError(f"{path}: a sweep's name (its file's name) must be letters, digits, '_', '.' or '-'")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise SweepError(f"{unknown[0]}: unknown field; valid fields: {', '.join(_KEYS)}")
    if not isinstance(data.get("spec"), str):
        raise SweepError("spec: missing; the path of an experiment spec, relative to the sweep file")
    spec_path = path.parent / data["spec"]
    if not spec_path.is_file():
        raise SweepError(f"spec: no spec file {spec_path} (the path is relative to the sweep file {path})")
    overrides = {key: _number(data[key], key, low=0 if key == "seed" else 1, integer=True)
                 for key in ("runs", "episodes", "seed") if key in data}
    try:
        base = spec_lib.load_spec(spec_path, **overrides)
    except spec_lib.SpecError as error:
        raise SweepError(f"spec {spec_path}: {error}") from None
    names = [m.name for m in base.methods]
    selected = data.get("methods", names)
    if not isinstance(selected, list) or not selected or not all(isinstance(n, str) for n in selected):
        raise SweepError(f"methods: must be a non-empty list of the spec's method names ({', '.join(names)})")
    for name in selected:
        if name not in names:
            raise SweepError(f"methods: no method {name!r} in {spec_path}; its methods: {', '.join(names)}")
    base = dataclasses.replace(base, methods=tuple(m for m in base.methods if m.name in selected))
    metric = data.get("metric", suite.score(base.domain))
    if metric not in METRICS:
        raise SweepError(f"metric: must be one of {', '.join(METRICS)}, got {metric!r}")
    limit = _number(data.get("max_configurations", MAX_CONFIGURATIONS), "max_configurations", low=1, integer=True)
    search = _table(data, "search", ("samples", "seed")) or None
    if search is not None:
        search = {"samples": _number(search.get("samples"), "search.samples", low=1, integer=True),
                  "seed": _number(search.get("seed", 0), "search.seed", low=0, integer=True)}
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise SweepError('grid: must be a table of "method name.field" = [values]')
    fields = _fields(grid, base, search)
    confirm = None
    if "confirm" in data:
        table = _table(data, "confirm", ("seed", "runs"))
        if "seed" not in table:
            raise SweepError("confirm.seed: missing; the spec seed of the fresh runs")
        confirm = {"seed": _number(table["seed"], "confirm.seed", low=0, integer=True),
                   "runs": _number(table.get("runs", base.runs), "confirm.runs", low=1, integer=True)}
        if confirm["seed"] == base.seed:
            raise SweepError(f"confirm.seed: must differ from the sweep's seed ({base.seed}): the chosen settings "
                             "are confirmed on fresh seeds")
        if not fields:
            raise SweepError("confirm: the grid tunes no method, so there is nothing to confirm; drop [confirm]")
    # Counted before any setting is made: a grid's product, or [search]'s draws (before repeats are dropped).
    count = sum((math.prod(len(v) for _, v in fields[m.name]) if search is None else search["samples"])
                if m.name in fields else int(confirm is None) for m in base.methods)
    if count > limit:
        what = "draws (search.samples per tuned method)" if search is not None else "configurations"
        raise SweepError(f"grid: {count} {what}, more than max_configurations = {limit}; shrink the grid or "
                         "raise max_configurations")
    settings = _settings(base, fields, search, confirm is not None)
    env = spec_lib.make_env(base, 0)
    configurations = tuple(_configuration(base, "grid", method, setting, base.seed, base.runs, env)
                           for method in base.methods for setting in settings.get(method.name, ()))
    definition = {"name": path.stem, "spec": base.to_dict(), "metric": metric, "grid": grid, "search": search,
                  "confirm": confirm, "configurations": [c.folder for c in configurations]}
    return Sweep(path.stem, base, metric, fields, confirm, definition, configurations)


def _fields(grid: dict, base: spec_lib.Spec, search) -> dict:
    """The grid's keys, method by method: ((field path, values), ...), values checked as a list (or,
    with [search], a range) of TOML scalars."""
    fields: dict = {}
    for key, values in grid.items():
        matches = [m for m in base.methods if key.startswith(m.name + ".")]
        if not matches:
            raise SweepError(f'grid."{key}": not "method name.field" with a method of the sweep '
                             f"({', '.join(m.name for m in base.methods)})")
        method = max(matches, key=lambda m: len(m.name))  # "VF global x.alpha" before "VF global"
        field = key[len(method.name) + 1:]
        where = f'grid."{key}"'
        if isinstance(values, dict):
            if search is None:
                raise SweepError(f"{where}: a range ({', '.join(SEARCH_KINDS)}) needs a [search] table "
                                 "(random search); a grid takes a list of values")
            if len(values) != 1 or next(iter(values)) not in SEARCH_KINDS:
                raise SweepError(f"{where}: a range is {{uniform = [low, high]}} or {{log_uniform = [low, high]}}")
            kind, bounds = next(iter(values.items()))
            if not (isinstance(bounds, list) and len(bounds) == 2):
                raise SweepError(f"{where}.{kind}: must be [low, high]")
            low = _number(bounds[0], f"{where}.{kind}[0]", low=0, low_open=kind == "log_uniform")
            _number(bounds[1], f"{where}.{kind}[1]", low=low, low_open=True)
            values = {kind: [float(b) for b in bounds]}
        elif isinstance(values, list):
            if not values:
                raise SweepError(f"{where}: an empty list of values; give at least one")
            for k, value in enumerate(values):
                if isinstance(value, (list, dict)):
                    raise SweepError(f"{where}[{k}]: must be a number, true/false or a string, got {value!r}")
                if value in values[:k]:
                    raise SweepError(f"{where}: {value!r} is listed twice")
            values = tuple(values)
        else:
            raise SweepError(f"{where}: must be a list of values, e.g. [0.01, 0.02], got {values!r}")
        fields.setdefault(method.name, []).append((field, values))
        # Every value (a range: both ends) on its own, now, so that the message names this key.
        for value in next(iter(values.values())) if isinstance(values, dict) else values:
            try:
                learners_lib.resolve(method.learner, _with_setting(method.params, ((field, value),)), "")
            except ValueError as error:
                raise SweepError(f"{where}: {str(error).lstrip('.: ')}") from None
    return {name: tuple(f) for name, f in fields.items()}


def _draws(values, n, rng) -> list:
    """``n`` values of a field for random search: drawn from its list, or from its range (three
    significant digits, so that folder names stay readable)."""
    if not isinstance(values, dict):
        return [values[i] for i in rng.integers(0, len(values), n)]
    kind, (low, high) = next(iter(values.items()))
    x = rng.uniform(low, high, n) if kind == "uniform" else np.exp(rng.uniform(math.log(low), math.log(high), n))
    return [float(f"{v:.3g}") for v in x]


def _settings(base, fields, search, confirming) -> dict:
    """Per method of the grid stage, its settings: the product of its fields' values, or with
    [search] ``samples`` random draws (repeats dropped); the spec's own for a method not swept
    (none when it waits for the confirmation stage)."""
    settings = {}
    for method in base.methods:
        swept = fields.get(method.name)
        if not swept:
            if not confirming:
                settings[method.name] = [()]
            continue
        paths = [path for path, _ in swept]
        if search is None:
            combos = itertools.product(*(values for _, values in swept))
        else:
            # One generator per method, so that adding a method to the grid leaves another's draws alone.
            rng = np.random.default_rng([search["seed"], *method.name.encode()])
            combos = zip(*(_draws(values, search["samples"], rng) for _, values in swept))
        settings[method.name] = list(dict.fromkeys(tuple(zip(paths, combo)) for combo in combos))  # in order
    return settings


def _with_setting(params: dict, setting) -> dict:
    """``params`` with the setting's fields set; a path ``table.field`` sets a field of a table parameter;
    None (the learner's default) leaves a field as it is."""
    params = dict(params)
    for path, value in setting:
        if value is None:
            continue
        head, _, field = path.partition(".")
        params[head] = {**params.get(head, {}), field: value} if field else value
    return params


def _value_at(params: dict, path: str):
    head, _, field = path.partition(".")
    value = params.get(head)
    return value.get(field) if field and isinstance(value, dict) else value


def _configuration(base, stage, method, setting, seed, runs, env) -> Configuration:
    """The method at ``setting`` (its spec's setting when the values are its own), checked as the
    spec checker would: the learner's fields, then the learner built once."""
    where = f"grid.{method.name}"
    try:
        params = learners_lib.resolve(method.learner, _with_setting(method.params, setting), where)
        spec_lib.check_schedule(params, base.episodes, where)
        spec_lib.make_learner(spec_lib.Method(method.name, method.learner, params), env, 0)
    except ValueError as error:
        raise SweepError(f"{where} at {describe(setting)}: {error}") from None
    title = f"{base.title} - {method.name} at {describe(setting)}"
    spec = dataclasses.replace(base, title=title, seed=seed, runs=runs,
                               methods=(spec_lib.Method(method.name, method.learner, params),))
    return Configuration(stage, setting, spec)


# --- the confirmation stage -----------------------------------------------------------

def select(sweep: Sweep, grid: list[dict], method: spec_lib.Method) -> dict | None:
    """The method's best grid configuration by the sweep's metric (its mean over runs; the first of
    equals in grid order), among those that did not diverge; None when every one diverged."""
    done = [c for c in grid if c["method"] == method.name and c["status"] == "done"]
    if not done:
        return None
    sign = METRICS[sweep.metric]
    return max(done, key=lambda c: sign * c["mean"])  # max keeps the first of equals


def spec_setting(sweep: Sweep, method: spec_lib.Method) -> tuple:
    """The spec's own values of the method's swept fields (None where the learner's default applies)."""
    return tuple((path, _value_at(method.params, path)) for path, _ in sweep.fields.get(method.name, ()))


def confirm_configurations(sweep: Sweep, grid: list[dict]) -> list[Configuration]:
    """Per method, its spec setting and (for a tuned method) its best grid setting, on the
    confirmation seed; built from the grid stage's summaries, so the same files give the same stage."""
    env = spec_lib.make_env(sweep.base, 0)
    seed, runs = sweep.confirm["seed"], sweep.confirm["runs"]
    found = []
    for method in sweep.base.methods:
        found.append(_configuration(sweep.base, "confirm", method, spec_setting(sweep, method), seed, runs, env))
        best = select(sweep, grid, method) if method.name in sweep.fields else None
        if best is not None:
            setting = tuple((path, best["setting"][path]) for path, _ in sweep.fields[method.name])
            if setting != found[-1].setting:
                found.append(_configuration(sweep.base, "confirm", method, setting, seed, runs, env))
    return found


# --- the summary file (sweep.json) -----------------------------------------------------

PER_RUN = ("final_distance", "return", "hit_rate", "final_greedy_hit_rate", "first_greedy_hit", "wall_time")


def read_summary(path) -> dict:
    """A sweep.json, checked before anything reads it (``--resume``, the leaderboard): ValueError
    naming the file and the field that is missing or wrong, and what is allowed."""
    data = files.read_json(path, "sweep summary")

    def need(ok, where, allowed, value):
        if not ok:
            raise ValueError(f"{path}: {where}: must be {allowed}, got {value!r:.80}; it is not a sweep summary "
                             "written by `snn-arm sweep` (repair it, or move it aside to start the sweep anew)")

    def table(d, where, keys):
        need(isinstance(d, dict), where, "a table", d)
        for key in keys:
            need(key in d, f"{where}.{key}", "present", None)
        return d

    def integer(v, where, low):
        need(isinstance(v, int) and not isinstance(v, bool) and v >= low, where, f"an integer >= {low}", v)

    def numbers(v, where, n, missing_ok=False):
        need(isinstance(v, list) and len(v) == n, where, f"a list of {n} values (one per run)", v)
        for k, x in enumerate(v):
            ok = (missing_ok and x is None) or (isinstance(x, (int, float)) and not isinstance(x, bool)
                                                and math.isfinite(x))
            need(ok, f"{where}[{k}]", "a finite number" + (" or null" if missing_ok else ""), x)

    table(data, "the file", ("sweep", "status"))
    need(data["status"] in ("running", "finished"), "status", "'running' or 'finished'", data["status"])
    finished = data["status"] == "finished"
    sweep = table(data["sweep"], "sweep", ("name", "metric", "spec") if finished else ("name", "configurations"))
    need(isinstance(sweep["name"], str) and spec_lib.FILE_NAME.fullmatch(sweep["name"]), "sweep.name",
         "a name of letters, digits, '_', '.' or '-' (a sweep file's)", sweep["name"])
    if finished:
        need(sweep["metric"] in METRICS, "sweep.metric", f"one of {', '.join(METRICS)}", sweep["metric"])
        spec = table(sweep["spec"], "sweep.spec", ("domain", "task", "task_kwargs"))
        need(isinstance(spec["task_kwargs"], dict), "sweep.spec.task_kwargs", "a table", spec["task_kwargs"])
    folders = sweep.get("configurations", [])
    need(isinstance(folders, list) and all(isinstance(f, str) for f in folders), "sweep.configurations",
         "a list of folder names", folders)
    found = data.get("configurations", [])
    need(isinstance(found, list), "configurations", "a list of tables", found)
    for k, c in enumerate(found):
        where = f"configurations[{k}]"
        table(c, where, ("folder", "method", "status", "runs", "seed", "episodes", "params", "setting"))
        need(isinstance(c["folder"], str), f"{where}.folder", "a folder name", c["folder"])
        need(isinstance(c["method"], str) and spec_lib.METHOD_NAME.fullmatch(c["method"]), f"{where}.method",
             "a method name (letters, digits, spaces, _ . , + ( ) -)", c["method"])
        need(c["status"] in ("done", "diverged"), f"{where}.status", "'done' or 'diverged'", c["status"])
        integer(c["runs"], f"{where}.runs", 1)
        integer(c["seed"], f"{where}.seed", 0)
        integer(c["episodes"], f"{where}.episodes", 1)
        for key in ("params", "setting"):
            need(isinstance(c[key], dict), f"{where}.{key}", "a table", c[key])
        if c["status"] == "diverged":
            need(isinstance(c.get("diverged"), list), f"{where}.diverged", "a list of messages", c.get("diverged"))
            continue
        table(c, where, ("mean", "per_run"))
        numbers([c["mean"]], f"{where}.mean", 1)
        per_run = table(c["per_run"], f"{where}.per_run", PER_RUN)
        for key in PER_RUN:
            numbers(per_run[key], f"{where}.per_run.{key}", c["runs"], missing_ok=key == "first_greedy_hit")
    if finished:
        folders = {c["folder"] for c in found}
        for method, m in table(data.get("methods"), "methods", ()).items():
            where = f"methods.{method}"
            table(m, where, ("spec", "best"))
            for key in ("spec", "best"):
                need(m[key] is None or m[key] in folders, f"{where}.{key}", "null or a folder of configurations",
                     m[key])
            if m["best"] is not None:  # a best row says what it was chosen from
                table(m, where, ("grid_configurations", "best_on_its_selection_seeds"))
                integer(m["grid_configurations"], f"{where}.grid_configurations", 1)
    return data


# --- running and summarising -----------------------------------------------------------

def _check_folder(sweep: Sweep, out: pathlib.Path, resume: bool) -> None:
    """Before any work: the folder holds no sweep (or, on --resume, this sweep); every grid folder
    checked and its spec.json written."""
    path = out / SUMMARY_FILE
    if path.exists():
        if not resume:
            raise ValueError(f"{out} already holds a sweep; pass --resume to continue it or choose another --out")
        stored = read_summary(path)["sweep"]
        wanted = _json(sweep.definition)
        if stored != wanted:
            differ = sorted(k for k in wanted if stored.get(k) != wanted[k])
            raise ValueError(f"{out} holds a different sweep (fields differ: {', '.join(differ)}); choose another "
                             "--out")
    else:
        files.write_json(path, {"sweep": sweep.definition, "status": "running"}, indent=1)
    for c in sweep.configurations:
        runner.prepare(c.spec, files.check_inside(out, out / c.folder), resume)


def _json(data):
    import json

    return json.loads(json.dumps(data))


def run_sweep(sweep: Sweep, out, address: str | None = None, workers: int | None = None, resume: bool = False,
              progress_bar: bool = True) -> dict:
    """Runs every job of the sweep (then of its confirmation stage) on Ray and writes ``sweep.json``.

    Ray starts on this machine's cores (``workers`` of them), or joins the cluster at ``address``
    (default: ``RAY_ADDRESS``; the folder must then be on a file system every node sees). Raises
    ImportError (one line) without Ray, runner.Interrupted when asked to stop.
    """
    from snn_arm.sweep import ray_tune  # ImportError, saying how to install Ray, before any work

    out = pathlib.Path(out).resolve()  # the Ray workers run elsewhere (other folders, other machines)
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    results.check_memory(sweep.base, workers or os.cpu_count() or 1)
    cluster = ray_tune.Cluster(address, workers)  # an address nothing answers on: ValueError before any work
    with files.FolderLock(out), runner.Stop() as stop:
        _check_folder(sweep, out, resume)
        ledger = Ledger(sweep, out)
        clock = runner.WallClock(out)
        status = "interrupted"
        try:
            with cluster:
                finished = ledger.run(cluster, sweep.configurations, stop, clock, progress_bar)
                if finished and sweep.confirm is not None:
                    stage = confirm_configurations(sweep, [ledger.entry(c) for c in sweep.configurations])
                    for c in stage:
                        runner.prepare(c.spec, files.check_inside(out, out / c.folder), resume=True)
                    finished = ledger.run(cluster, stage, stop, clock, progress_bar)
                status = "finished" if finished else "interrupted"
        except runner.WorkerDied:
            status = "worker died"
            raise
        finally:
            clock.write(status)
        if status == "interrupted":
            raise runner.Interrupted
        return summarise(sweep, out, ledger)


def _summary(c: Configuration, out: pathlib.Path, metric: str) -> dict:
    """One configuration's entry of sweep.json, from its run files (results.json written on the way)."""
    folder = out / c.folder
    entry = {"stage": c.stage, "method": c.method.name, "learner": c.method.learner, "params": c.method.params,
             "setting": {path: value for path, value in c.setting}, "folder": c.folder, "seed": c.spec.seed,
             "runs": c.spec.runs, "episodes": c.spec.episodes}
    try:
        summary = results.summarise(c.spec, folder)
    except results.Diverged as error:
        return {**entry, "status": "diverged", "diverged": str(error).splitlines()}
    m = summary["methods"][c.method.name]
    greedy = [float(r["eval_hit_rate"][-1]) for r in results.load_runs(folder, c.spec, c.method)]
    per_run = {"final_distance": m["last5_final_distance_per_run"], "return": m["last5_return_per_run"],
               "hit_rate": m["last5_hit_rate_per_run"], "final_greedy_hit_rate": greedy,
               "first_greedy_hit": m["first_greedy_hit_episode"], "wall_time": m["wall_time_per_run"]}
    return {**entry, "status": "done", "mean": float(np.mean(per_run[metric])), "per_run": per_run}


class Ledger:
    """The entries of sweep.json of the configurations finished so far, written as each finishes.

    sweep.json is the one file of a sweep small enough to keep (commit) when its run folders cannot
    follow it to another machine: on --resume, a configuration it lists is not run again, and its
    entry stands in for its run files where they are absent. So a sweep longer than one machine's
    time continues elsewhere from that file (and wall_time.json), losing at most the
    configurations that were not finished."""

    def __init__(self, sweep: Sweep, out: pathlib.Path):
        self.sweep, self.out = sweep, out
        path = out / SUMMARY_FILE
        stored = read_summary(path) if path.exists() else {}
        self.entries = {c["folder"]: c for c in stored.get("configurations", [])}

    def entry(self, c: Configuration) -> dict:
        """The configuration's entry as recorded when it finished (here or on another machine), else
        from its run files."""
        return self.entries.get(c.folder) or _summary(c, self.out, self.sweep.metric)

    def _record(self, c: Configuration) -> None:
        if c.folder not in self.entries and not c.unfinished_runs(self.out):
            self.entries[c.folder] = _summary(c, self.out, self.sweep.metric)
            files.write_json(self.out / SUMMARY_FILE, {"sweep": self.sweep.definition, "status": "running",
                                                      "configurations": list(self.entries.values())}, indent=1)

    def run(self, cluster, configurations, stop, clock, progress_bar) -> bool:
        """Every job of the configurations not yet recorded, each recorded once its last job is done
        (one finished by an invocation killed before it could say so: now); True when all finished."""
        for c in configurations:
            self._record(c)
        todo = {c.folder: c for c in configurations if c.folder not in self.entries}
        return cluster.run(list(todo.values()), self.out, stop, clock, progress_bar,
                           lambda folder: self._record(todo[folder])) == "finished"


def summarise(sweep: Sweep, out, ledger: Ledger | None = None) -> dict:
    """Writes ``sweep.json``: the sweep's definition; per configuration (grid stage, then confirmation
    stage) its method, setting, resolved params, folder, seed and per-run results over the last 5 %
    of episodes (final distance, return, sampled hit rate), the final greedy evaluation's hit rate
    and the first episode the greedy policy hit, or its divergence messages; per method the folders
    of its spec setting and of its chosen setting (``best``), and whether the best was measured on
    the seeds it was chosen on."""
    out = pathlib.Path(out)
    ledger = ledger or Ledger(sweep, out)
    grid = [ledger.entry(c) for c in sweep.configurations]
    stage = [ledger.entry(c) for c in (confirm_configurations(sweep, grid) if sweep.confirm is not None else [])]
    methods = {}
    for method in sweep.base.methods:
        tuned = method.name in sweep.fields
        best = select(sweep, grid, method) if tuned else None
        own = spec_setting(sweep, method)
        # With [confirm] both rows come from the fresh seeds.
        pool = [c for c in (stage if sweep.confirm is not None else grid) if c["method"] == method.name]
        spec_row = next((c["folder"] for c in pool if tuple(c["setting"].items()) == own), None)
        best_row = None if best is None else next(c["folder"] for c in pool if c["setting"] == best["setting"])
        methods[method.name] = {
            "tuned": tuned, "spec": spec_row, "best": best_row,
            "chosen_from": best["folder"] if best is not None else None,
            "grid_configurations": sum(c["method"] == method.name for c in grid),
            "grid_diverged": sum(c["method"] == method.name and c["status"] == "diverged" for c in grid),
            "best_on_its_selection_seeds": tuned and sweep.confirm is None}
    data = {"sweep": sweep.definition, "status": "finished", "versions": results.versions(),
            "wall_time": results.wall_time(out), "last5_episodes": results.last5_episodes(sweep.base),
            "methods": methods, "configurations": grid + stage}
    data["cpu_time_of_runs"] = float(sum(sum(c["per_run"]["wall_time"]) for c in data["configurations"]
                                         if c["status"] == "done"))
    files.write_json(out / SUMMARY_FILE, data, indent=1)
    return data


def report_lines(summary: dict) -> str:
    """What ``snn-arm sweep`` prints at the end: per configuration its mean metric over runs."""
    definition = summary["sweep"]
    metric = definition["metric"]
    chosen = {m["chosen_from"] for m in summary["methods"].values()}
    lines = [f"{definition['name']}: {metric} over the last {summary['last5_episodes']} episodes, mean over runs "
             "(* the best of its method's grid):"]
    for c in summary["configurations"]:
        value = f"{c['mean']:10.3f}" if c["status"] == "done" else f"{'diverged':>10s}"
        mark = "*" if c["folder"] in chosen else " "
        lines.append(f"  {mark} {c['folder']:60s} {value}  ({c['runs']} runs, seed {c['seed']})")
    return "\n".join(lines)
