"""Experiment specs (``tasks/*.toml``): parsing and checking, before any work.

A spec names a task, the methods (learner + hyperparameters) and how many runs of how many
episodes; every method x run is one job (run by ``snn_arm.runner``). Seeds (same seed, same
result): ``seed`` and the run number fix the task's randomness (the state sequence, and the map
of a task that draws one, shared by all methods of that run, so they compare on the same states)
and the greedy evaluation's; ``seed``, the run and the method's name fix the learner's
(winner-take-all sampling and CMA-ES's candidates). Nothing depends on the worker count or on
interruptions.

A method whose learner is ``external`` was recorded from an agent outside snn-arm
(``snn_arm.gym.Recorder``): its params are free-form descriptions, it has no learner or weights,
and snn-arm reads its run files but cannot run it (``check_runnable``).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import tomllib
import zlib

import numpy as np

from snn_arm import checks, files, suite
from snn_arm import learners as learners_lib
from snn_arm import network as net
from snn_arm.learners.plugins import EXTERNAL

# Names from files end up in folder names, messages, markdown tables and shell lines: plain text only.
FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")          # a spec's or sweep's name (its file's stem)
METHOD_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9 _.,+()-]*")   # e.g. "VF global, hidden 8 (thesis)"
EXTERNAL_REFUSAL = "recorded from an external agent; snn-arm cannot run it"
_SPEC_KEYS = {"title", "figure", "domain", "task", "task_kwargs", "runs", "episodes", "seed", "eval_every",
              "eval_episodes", "methods"}


@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    learner: str
    params: dict

    @property
    def recorded(self) -> bool:
        """Recorded from an agent outside snn-arm: no learner, no weights in its run files."""
        return self.learner == EXTERNAL

    @property
    def slug(self) -> str:
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")


@dataclasses.dataclass(frozen=True)
class Spec:
    name: str
    title: str
    figure: str
    domain: str
    task: str
    task_kwargs: dict
    runs: int
    episodes: int
    seed: int
    eval_every: int
    eval_episodes: int
    methods: tuple[Method, ...]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["methods"] = [dataclasses.asdict(m) for m in self.methods]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Spec":
        """A spec as ``to_dict`` stored it (spec.json, results.json), checked field by field as a spec file is."""
        if not (isinstance(d, dict) and isinstance(d.get("methods"), list)
                and all(isinstance(m, dict) and isinstance(m.get("params"), dict) for m in d["methods"])):
            raise StoredSpecError("must be a table of spec fields whose methods are tables of name, learner, params")
        data = {key: value for key, value in d.items() if key != "name"}
        data["methods"] = [{"name": m.get("name"), "learner": m.get("learner"), **m["params"]} for m in d["methods"]]
        try:
            return parse_spec(data, name=d.get("name", "spec"), stored=True)
        except SpecError as error:
            raise StoredSpecError(str(error)) from None


class SpecError(ValueError):
    """A spec field is wrong; the message names the field."""


class StoredSpecError(SpecError, TypeError):
    """A stored spec that ``parse_spec`` refuses; also a TypeError, which readers of result files
    catch to name the file."""


def n_evals(episodes: int, eval_every: int) -> int:
    """The greedy evaluations of a run: after every ``eval_every`` episodes and after the last."""
    return episodes // eval_every + (episodes % eval_every != 0)


def _number(value, field, **bounds):
    try:
        return checks.number(value, field, **bounds)
    except ValueError as error:
        raise SpecError(str(error)) from None


def parse_spec(data: dict, name: str = "spec", runs=None, episodes=None, seed=None, stored: bool = False) -> Spec:
    """Checks a spec (as loaded from TOML) field by field; overrides win over the file. ``stored``: a
    spec of a results folder, read as data: a learner whose optional dependencies are not installed
    (``learners.MissingDependency``, e.g. the deep-RL baselines without PyTorch) passes, so that its
    summaries can be read and ranked; it cannot run, nor its run files be read (their weights' shape
    comes from the learner)."""
    if not (isinstance(name, str) and FILE_NAME.fullmatch(name)):
        raise SpecError(f"{name!r}: a spec's name (its file's name) must be letters, digits, '_', '.' or '-'")
    unknown = set(data) - _SPEC_KEYS
    if unknown:
        raise SpecError(f"unknown field {sorted(unknown)[0]!r}; valid fields: {', '.join(sorted(_SPEC_KEYS))}")
    for key in ("title", "figure"):
        if key in data and not isinstance(data[key], str):
            raise SpecError(f"{key}: must be a string, got {data[key]!r}")
    for key in ("domain", "task", "methods"):
        if key not in data:
            raise SpecError(f"{key}: missing")
    if (data["domain"], data["task"]) not in suite.ALL_TASKS:
        raise SpecError(f"task: unknown task {data['domain']}/{data['task']}; valid tasks: "
                        + ", ".join(f"{d}/{t}" for d, t in suite.ALL_TASKS))
    runs = _number(runs if runs is not None else data.get("runs", 10), "runs", low=1, integer=True)
    episodes = _number(episodes if episodes is not None else data.get("episodes", 1000), "episodes", low=1,
                       integer=True)
    seed = _number(seed if seed is not None else data.get("seed", 0), "seed", low=0, integer=True)
    eval_every = _number(data.get("eval_every", max(1, episodes // 100)), "eval_every", low=1, integer=True)
    default_eval = 1 if data["domain"] == "navigate" or data["task"] == "constant" else 10
    eval_episodes = _number(data.get("eval_episodes", default_eval), "eval_episodes", low=1, integer=True)
    evals = n_evals(episodes, eval_every)
    try:
        checks.fits_time(episodes, "episodes", "one run", "allowed: fewer episodes")
        checks.fits_time(episodes + evals * eval_episodes, "eval_episodes", f"one run ({episodes} episodes and {evals} "
                         f"evaluations of {eval_episodes})", "allowed: fewer eval_episodes or a larger eval_every")
    except ValueError as error:
        raise SpecError(str(error)) from None
    task_kwargs = data.get("task_kwargs", {})
    if not isinstance(task_kwargs, dict) or "random" in task_kwargs:
        raise SpecError("task_kwargs: must be a table without 'random' (the runner seeds the task)")
    if not isinstance(data["methods"], list) or not data["methods"]:
        raise SpecError("methods: must be a non-empty list of [[methods]] tables")
    methods = [_method(m, f"methods[{k}]", episodes) for k, m in enumerate(data["methods"])]
    slugs = [m.slug for m in methods]
    if len(set(slugs)) != len(slugs):
        raise SpecError("methods: names must differ (after lower-casing and dropping punctuation)")
    spec = Spec(name=name, title=data.get("title", name), figure=str(data.get("figure", "")),
                domain=data["domain"], task=data["task"], task_kwargs=task_kwargs, runs=runs, episodes=episodes,
                seed=seed, eval_every=eval_every, eval_episodes=eval_episodes, methods=tuple(methods))
    _build(spec, stored)
    return spec


# The builds that passed, by what they were built from: a spec read again (every results folder a
# leaderboard reads, a report's specs at each step) is not built again. Its learners' classes are in
# the key, so a learner name given to another class is built anew.
_BUILDS: dict[tuple, list[tuple[int, str]]] = {}  # -> the methods whose learner misses an optional dependency
_MAX_BUILDS = 1024


def _build(spec: Spec, stored: bool) -> None:
    """Builds the task and every learner once, so that a bad kwarg fails now, not in a worker: SpecError
    naming the field (a learner missing an optional dependency passes when ``stored``)."""
    methods = [(k, m) for k, m in enumerate(spec.methods) if not m.recorded]
    key = (json.dumps([spec.domain, spec.task, spec.task_kwargs, [[k, m.learner, m.params] for k, m in methods]],
                      sort_keys=True, default=repr), *(learners_lib.learner_class(m.learner) for _, m in methods))
    if key in _BUILDS:
        if _BUILDS[key] and not stored:
            k, why = _BUILDS[key][0]
            raise SpecError(f"methods[{k}]: {why}")
        return
    try:
        env = make_env(spec, 0)
    except (ValueError, TypeError) as error:
        message = str(error)  # task checks start with the kwarg's name when they know it
        field = re.match(r"(\w+)(:| must)", message)
        known = field is not None and (field.group(1) in spec.task_kwargs or field.group(1) == "grid")
        raise SpecError(f"task_kwargs.{message}" if known else f"task_kwargs: {message}") from None
    missing = []
    for k, method in methods:
        try:
            make_learner(method, env, 0)
        except learners_lib.MissingDependency as error:
            if not stored:
                raise SpecError(f"methods[{k}]: {error}") from None
            missing.append((k, str(error)))
        except ValueError as error:
            field = "." if str(error).startswith("hidden:") else ": "  # the network's size check names hidden
            raise SpecError(f"methods[{k}]{field}{error}") from None
    if len(_BUILDS) >= _MAX_BUILDS:
        _BUILDS.clear()
    _BUILDS[key] = missing


def _method(m, where: str, episodes: int) -> Method:
    """One [[methods]] table: a name, a learner of ``learners.available()`` and its hyperparameters,
    stored resolved (the learner's defaults for what the spec leaves out)."""
    if not isinstance(m, dict):
        raise SpecError(f"{where}: must be a table with a learner and its hyperparameters")
    learner = m.get("learner")
    try:
        if learner != EXTERNAL:
            learners_lib.learner_class(learner)  # an installed learner (built-in or plug-in), or one line why not
    except ValueError as error:
        raise SpecError(f"{where}.learner: {error}") from None
    name = m.get("name", learner)
    if not isinstance(name, str) or not METHOD_NAME.fullmatch(name):
        raise SpecError(f"{where}.name: must be a string with a letter or digit first, then only letters, digits, "
                        f"spaces or _ . , + ( ) - (it names the method's folder and rows), got {name!r}")
    params = {key: value for key, value in m.items() if key not in ("name", "learner")}
    if learner == EXTERNAL:
        return Method(name, learner, _descriptive(params, where))
    try:
        params = learners_lib.resolve(learner, params, where)
        check_schedule(params, episodes, where)
    except ValueError as error:
        raise SpecError(str(error)) from None
    return Method(name, learner, params)


def _descriptive(params: dict, where: str) -> dict:
    """An external agent's params: a description for the tables (a value each: text, a number, a
    true/false or a flat list of them), which nothing in snn-arm acts on."""
    for key, value in params.items():
        items = value if isinstance(value, list) else [value]
        if not (key.isidentifier() and all(isinstance(v, (str, bool, int)) or isinstance(v, float) and np.isfinite(v)
                                           for v in items)):
            raise SpecError(f"{where}.{key}: an external agent's params describe it: each must be a name whose value "
                            f"is text, a finite number, a boolean or a flat list of them, got {value!r}")
    return params


def check_runnable(spec: Spec) -> None:
    """SpecError (one line) when a method of ``spec`` was recorded from an external agent."""
    for k, method in enumerate(spec.methods):
        if method.recorded:
            raise SpecError(f"methods[{k}] ({method.name}): learner {EXTERNAL!r}: {EXTERNAL_REFUSAL}")


def check_schedule(params: dict, episodes: int, where: str) -> None:
    """A beta schedule (``beta_ramp``) ends within the run's episodes: ValueError naming the field."""
    ramp = params.get("beta_ramp")
    if ramp is not None and ramp[1] > episodes:
        raise ValueError(f"{where}.beta_ramp[1]: the ramp must end within the run's {episodes} episodes, got {ramp[1]}")


def load_spec(path, **overrides) -> Spec:
    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no spec file {path}")
    try:
        data = tomllib.loads(files.read_bytes(path, "spec file").decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SpecError(f"{path}: not valid TOML (UTF-8 text): {error}") from None
    return parse_spec(data, name=path.stem, **overrides)


def make_env(spec: Spec, seed, run: int | None = None):
    """The spec's task seeded with ``seed``; as run ``run``'s if given (``run_task_kwargs``: its map,
    for a task that draws one), so that a run's greedy evaluation, seeded apart, plays its map."""
    kwargs = spec.task_kwargs if run is None else run_task_kwargs(spec, run)
    return suite.load(spec.domain, spec.task, task_kwargs={**kwargs, "random": seed})


def run_task_kwargs(spec: Spec, run: int) -> dict:
    """The task keywords of run ``run``: the spec's, and for a task that draws its map from its seed
    (``maps_per_run``) the map of the run's ``env`` seed, the one its learning env draws."""
    if not maps_per_run(spec):
        return spec.task_kwargs
    return {**spec.task_kwargs, "map_seed": _env_seed(spec, run)}


def maps_per_run(spec: Spec) -> bool:
    """Whether each run of the spec plays its own map: a task that draws its map from its seed,
    given no ``map_seed``."""
    return suite.draws_map(spec.domain, spec.task) and "map_seed" not in spec.task_kwargs


def make_learner(method: Method, env, seed):
    if method.recorded:
        raise ValueError(f"method {method.name!r} (learner {EXTERNAL!r}): {EXTERNAL_REFUSAL}")
    network = net.Network.from_env(env)
    return learners_lib.make(method.learner, network, method.params, seed=seed)


def run_seeds(spec: Spec, method: Method, run: int) -> dict:
    """The seeds of one run: ``env`` (the task's states), ``eval`` (the greedy evaluation's states
    and tie-breaking), ``learner`` (its sampling)."""
    return {"env": _env_seed(spec, run), "eval": _seed(spec, run, 1),
            "learner": _seed(spec, run, 2, zlib.crc32(method.name.encode()))}


def _env_seed(spec: Spec, run: int) -> int:
    """Run ``run``'s ``env`` seed: its task states, and its map where the task draws one."""
    return _seed(spec, run, 0)


def _seed(spec: Spec, run: int, *keys) -> int:
    return int(np.random.SeedSequence([spec.seed, run, *keys]).generate_state(1)[0])
