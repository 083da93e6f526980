"""Experiment specs (``tasks/*.toml``) and the runner behind ``snn-arm run``.

A spec names a task, the methods (learner + hyperparameters) and how many runs of how
many episodes; every method x run is one job. Seeds (SPEC: same seed, same result):
``seed`` and the run number fix the task's randomness (the state sequence, shared by all
methods of that run, so they compare on the same states) and the greedy evaluation's;
``seed``, the run and the method's name fix the learner's (winner-take-all sampling and
CMA-ES's candidates). Nothing depends on the worker count or on interruptions.

Output folder::

    spec.json                    the resolved spec (checked again by --resume)
    runs/<method>/run_<r>.npz    per episode: return, final_distance, hit, steps, wall_hit;
                                 greedy evaluations; weight snapshots; seeds; wall time
    runs/<method>/run_<r>.ckpt   a finished run's predecessor: state at an episode boundary
    results.json                 summary over runs (see ``summarise``)
    wall_time.json               seconds spent by every invocation, interrupted ones included
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import pathlib
import pickle
import platform
import re
import signal
import sys
import time
import tomllib
import zlib

import numpy as np

import snn_arm
from snn_arm import learners as learners_lib
from snn_arm import network as net
from snn_arm import suite

SNAPSHOT_EPISODES = (1, 10, 100, 1000)  # and the last one
CHECKPOINT_SECONDS = 30.0
_SPEC_KEYS = {"title", "figure", "domain", "task", "task_kwargs", "runs", "episodes", "seed", "eval_every",
              "eval_episodes", "methods"}
_METHOD_KEYS = {"name", "learner", "alpha", "beta", "epsilon", "sigma0", "options"}
_LEARNER_KEYS = {"cma_es": ("beta", "sigma0", "options"), "reinforce": ("alpha", "beta"),
                 "vf_local": ("alpha", "beta", "epsilon"), "vf_global": ("alpha", "beta", "epsilon")}


@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    learner: str
    params: dict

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
        return cls(**{**d, "methods": tuple(Method(**m) for m in d["methods"])})


class SpecError(ValueError):
    """A spec field is wrong; the message names the field."""


def _number(value, field, low=None, low_open=False, high=None, integer=False):
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        raise SpecError(f"{field}: must be {kind}, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(f"{field}: must be finite, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise SpecError(f"{field}: must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise SpecError(f"{field}: must be <= {high}, got {value!r}")
    return value


def parse_spec(data: dict, name: str = "spec", runs=None, episodes=None, seed=None) -> Spec:
    """Checks a spec (as loaded from TOML) field by field; overrides win over the file."""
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
    task_kwargs = data.get("task_kwargs", {})
    if not isinstance(task_kwargs, dict) or "random" in task_kwargs:
        raise SpecError("task_kwargs: must be a table without 'random' (the runner seeds the task)")
    if not isinstance(data["methods"], list) or not data["methods"]:
        raise SpecError("methods: must be a non-empty list of [[methods]] tables")
    methods = []
    for k, m in enumerate(data["methods"]):
        where = f"methods[{k}]"
        unknown = set(m) - _METHOD_KEYS
        if unknown:
            raise SpecError(f"{where}: unknown field {sorted(unknown)[0]!r}; valid fields: "
                            f"{', '.join(sorted(_METHOD_KEYS))}")
        learner = m.get("learner")
        if learner not in learners_lib.LEARNERS:
            raise SpecError(f"{where}.learner: unknown learner {learner!r}; valid learners: "
                            f"{', '.join(learners_lib.LEARNERS)}")
        params = {key: value for key, value in m.items() if key not in ("name", "learner")}
        for key in params:
            if key not in _LEARNER_KEYS[learner]:
                raise SpecError(f"{where}.{key}: {learner} does not use {key}; it takes "
                                f"{', '.join(_LEARNER_KEYS[learner])}")
        if "alpha" in params:
            _number(params["alpha"], f"{where}.alpha", low=0)
        if "beta" in params:
            _number(params["beta"], f"{where}.beta", low=0, low_open=True)
        if "sigma0" in params:
            _number(params["sigma0"], f"{where}.sigma0", low=0, low_open=True)
        if "epsilon" in params:
            _number(params["epsilon"], f"{where}.epsilon", low=0, high=1)
            if "beta" in params:
                raise SpecError(f"{where}: give beta (softmax) or epsilon (epsilon-greedy), not both")
        if "options" in params and not isinstance(params["options"], dict):
            raise SpecError(f"{where}.options: must be a table of pycma options")
        # Stored resolved: table 5.1's values for what the spec leaves out.
        defaults = {k: v for k, v in learners_lib.DEFAULTS[learner].items()
                    if not ("epsilon" in params and k == "beta")}
        params = {**defaults, **params}
        name_ = m.get("name", learner)
        if not isinstance(name_, str) or not name_:
            raise SpecError(f"{where}.name: must be a non-empty string")
        methods.append(Method(name_, learner, params))
    slugs = [m.slug for m in methods]
    if len(set(slugs)) != len(slugs):
        raise SpecError("methods: names must differ (after lower-casing and dropping punctuation)")
    spec = Spec(name=name, title=data.get("title", name), figure=str(data.get("figure", "")),
                domain=data["domain"], task=data["task"], task_kwargs=task_kwargs, runs=runs, episodes=episodes,
                seed=seed, eval_every=eval_every, eval_episodes=eval_episodes, methods=tuple(methods))
    # Build the task and every learner once, so a bad kwarg fails now, not in a worker.
    try:
        env = make_env(spec, 0)
    except (ValueError, TypeError) as error:
        raise SpecError(f"task_kwargs: {error}") from None
    for k, method in enumerate(spec.methods):
        try:
            make_learner(method, env, 0)
        except ValueError as error:
            raise SpecError(f"methods[{k}]: {error}") from None
    return spec


def load_spec(path, **overrides) -> Spec:
    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no spec file {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{path}: not valid TOML: {error}") from None
    return parse_spec(data, name=path.stem, **overrides)


# --- one episode ---------------------------------------------------------------------

def make_env(spec: Spec, seed):
    return suite.load(spec.domain, spec.task, task_kwargs={**spec.task_kwargs, "random": seed})


def make_learner(method: Method, env, seed):
    network = net.Network.from_env(env)
    return learners_lib.make(method.learner, network, method.params, seed=seed)


def play_episode(env, act, observe=None, first=None) -> dict:
    """One episode: ``act(observation) -> action``; ``observe(reward, last)`` if learning.
    ``first`` is the episode's first TimeStep when the caller has already reset ``env``."""
    step = env.reset() if first is None else first
    total, steps = 0.0, 0
    while not step.last():
        step = env.step(act(step.observation))
        total += step.reward
        steps += 1
        if observe is not None:
            observe(step.reward, step.last())
    task = env.task
    return {"return": total, "final_distance": task.distance_to_target(env.physics),
            "hit": task.target_hit(env.physics), "steps": steps, "wall_hit": bool(task.hit_wall)}


# --- one run -------------------------------------------------------------------------

def run_seeds(spec: Spec, method: Method, run: int) -> dict:
    def draw(*keys):
        return int(np.random.SeedSequence([spec.seed, run, *keys]).generate_state(1)[0])
    return {"env": draw(0), "eval": draw(1), "learner": draw(2, zlib.crc32(method.name.encode()))}


def run_path(out: pathlib.Path, method: Method, run: int) -> pathlib.Path:
    return out / "runs" / method.slug / f"run_{run}.npz"


def atomic_write(path: pathlib.Path, write) -> None:
    """Writes through a temporary file and renames it, so no file is ever half-written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


_FIELDS = ("return", "final_distance", "hit", "steps", "wall_hit")
_DTYPES = {"return": np.float64, "final_distance": np.float64, "hit": bool, "steps": np.int32, "wall_hit": bool}


def run_job(spec: Spec, method_index: int, run: int, out: pathlib.Path, progress=None) -> pathlib.Path:
    """Runs (or resumes from its checkpoint) one method x run and writes its .npz.

    ``progress(n)`` is told every hundred episodes how many more are done.
    """
    method = spec.methods[method_index]
    path = run_path(out, method, run)
    if path.exists():
        return path
    ckpt = path.with_suffix(".ckpt")
    seeds = run_seeds(spec, method, run)
    env, eval_env = make_env(spec, seeds["env"]), make_env(spec, seeds["eval"])
    # Everything that changes during a run, so a checkpoint is this dict pickled.
    if ckpt.exists():
        state = pickle.loads(ckpt.read_bytes())
        env.task.random.set_state(state["env_random"])
        eval_env.task.random.set_state(state["eval_random"])
    else:
        state = {"episode": 0, "learner": make_learner(method, env, seeds["learner"]),
                 "eval_rng": np.random.default_rng(seeds["eval"]), "elapsed": 0.0, "evals": [], "snapshots": {},
                 "log": {k: np.zeros(spec.episodes, _DTYPES[k]) for k in _FIELDS}}
    learner, log = state["learner"], state["log"]
    began = last_ckpt = time.perf_counter()
    reported = state["episode"]
    for episode in range(state["episode"], spec.episodes):
        result = play_episode(env, learner.act, learner.observe)
        for key in _FIELDS:
            log[key][episode] = result[key]
        n = episode + 1
        if n in SNAPSHOT_EPISODES or n == spec.episodes:
            state["snapshots"][n] = learner.weights.copy()
        if n % spec.eval_every == 0 or n == spec.episodes:
            greedy = learner.network.policy(learner.weights, state["eval_rng"])
            outcomes = [play_episode(eval_env, greedy) for _ in range(spec.eval_episodes)]
            state["evals"].append((n, np.mean([o["final_distance"] for o in outcomes]),
                                   np.mean([o["hit"] for o in outcomes])))
        if progress is not None and (n - reported >= 100 or n == spec.episodes):
            progress(n - reported)
            reported = n
        if time.perf_counter() - last_ckpt > CHECKPOINT_SECONDS and n < spec.episodes:
            now = time.perf_counter()
            state.update(episode=n, elapsed=state["elapsed"] + now - began, env_random=env.task.random.get_state(),
                         eval_random=eval_env.task.random.get_state())
            atomic_write(ckpt, lambda f: pickle.dump(state, f))
            began = last_ckpt = now
    elapsed = state["elapsed"] + time.perf_counter() - began
    evals, snapshots = state["evals"], state["snapshots"]
    network = learner.network
    arrays = {k: log[k] for k in _FIELDS}
    arrays.update(
        eval_episode=np.array([e[0] for e in evals], np.int64),
        eval_distance=np.array([e[1] for e in evals]),
        eval_hit_rate=np.array([e[2] for e in evals]),
        snapshot_episodes=np.array(sorted(snapshots), np.int64),
        snapshots=np.stack([snapshots[k] for k in sorted(snapshots)]),
        state_population_names=np.array([p.name for p in network.state_populations]),
        state_population_starts=np.array([p.start for p in network.state_populations]),
        state_population_sizes=np.array([p.size for p in network.state_populations]),
        action_population_size=np.array(network.population_size),
        seeds=np.array([seeds["env"], seeds["eval"], seeds["learner"]], np.uint64),
        wall_time=np.array(elapsed),
    )
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
    ckpt.unlink(missing_ok=True)
    return path


# --- all runs ------------------------------------------------------------------------

_counter = None  # in a worker process: the episode counter shared with the main process


def _init_worker(counter):
    global _counter
    _counter = counter


def _count(n):
    with _counter.get_lock():
        _counter.value += n


def _worker(args):
    spec_dict, method_index, run, out = args
    return str(run_job(Spec.from_dict(spec_dict), method_index, run, pathlib.Path(out), _count))


def _versions() -> dict:
    import cma
    import dm_control
    import mujoco

    from snn_arm import __version__
    return {"snn_arm": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "mujoco": mujoco.__version__, "dm_control": getattr(dm_control, "__version__", "unknown"),
            "cma": cma.__version__}


def run_spec(spec: Spec, out, workers: int | None = None, resume: bool = False, progress_bar: bool = True) -> dict:
    """Runs every method x run of ``spec`` into ``out`` and writes ``results.json``."""
    from tqdm import tqdm

    out = pathlib.Path(out)
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    spec_file = out / "spec.json"
    wanted = json.loads(json.dumps(spec.to_dict()))
    if (out / "runs").exists():  # results to protect (a spec.json alone holds none)
        if not resume:
            raise ValueError(f"{out} already holds results; pass --resume to continue them or choose another --out")
        stored = json.loads(spec_file.read_text()) if spec_file.exists() else {}
        if stored != wanted:
            diff = sorted(k for k in wanted if stored.get(k) != wanted.get(k))
            raise ValueError(f"{out} holds results of a different spec (fields differ: {', '.join(diff)}); "
                             "choose another --out")
    else:
        atomic_write(spec_file, lambda f: f.write(json.dumps(wanted, indent=1).encode()))
    jobs = [(k, r) for k in range(len(spec.methods)) for r in range(spec.runs)
            if not run_path(out, spec.methods[k], r).exists()]
    workers = min(workers or os.cpu_count() or 1, max(1, len(jobs)))
    done_before = len(spec.methods) * spec.runs - len(jobs)
    started = time.perf_counter()
    bar = tqdm(total=len(spec.methods) * spec.runs * spec.episodes, initial=done_before * spec.episodes,
               unit="ep", desc=spec.name, disable=not progress_bar, file=sys.stderr)
    try:
        if workers == 1:
            for k, r in jobs:
                run_job(spec, k, r, out, bar.update)
        else:
            # Threaded eigendecompositions (CMA-ES) in every worker would fight over the cores.
            snn_arm.single_thread_blas()
            # spawn, not fork: workers start clean of the parent's MuJoCo/GL state.
            ctx = multiprocessing.get_context("spawn")
            counter = ctx.Value("q", 0)
            with ctx.Pool(workers, initializer=_init_worker, initargs=(counter,)) as pool:
                pending = pool.map_async(_worker, [(spec.to_dict(), k, r, str(out)) for k, r in jobs], chunksize=1)
                seen = 0
                while not pending.ready():
                    pending.wait(0.5)
                    bar.update(counter.value - seen)
                    seen = counter.value
                pending.get()
                bar.update(counter.value - seen)
    finally:
        bar.close()
        # Counted also when interrupted: a resumed run's wall time covers every invocation.
        seconds = _wall_time(out) + time.perf_counter() - started
        atomic_write(out / WALL_TIME_FILE, lambda f: f.write(json.dumps(seconds).encode()))
    return summarise(spec, out)


WALL_TIME_FILE = "wall_time.json"


def _wall_time(out: pathlib.Path) -> float:
    """Seconds spent so far by ``run_spec`` on this folder, over all its invocations."""
    path = out / WALL_TIME_FILE
    return float(json.loads(path.read_text())) if path.exists() else 0.0


def load_runs(out, spec: Spec, method: Method) -> list[dict]:
    """The .npz files of one method's runs, as dicts of arrays; a missing or unreadable
    file is named in the error."""
    out = pathlib.Path(out)
    result = []
    for r in range(spec.runs):
        path = run_path(out, method, r)
        if not path.exists():
            raise FileNotFoundError(
                f"{path.relative_to(out).as_posix()} missing: the run is unfinished; resume it with `snn-arm run "
                f"tasks/{spec.name}.toml --out {out} --runs {spec.runs} --episodes {spec.episodes} "
                f"--seed {spec.seed} --resume`")
        try:
            with np.load(path) as z:
                result.append({k: z[k] for k in z.files})
        except (OSError, ValueError, EOFError) as error:
            raise ValueError(f"{path} is not a readable run file ({error})") from None
    return result


def last5_episodes(spec: Spec) -> int:
    """How many final episodes the "last 5 %" figures average over (at least one)."""
    return max(1, math.ceil(0.05 * spec.episodes))


def summarise(spec: Spec, out) -> dict:
    """Writes ``results.json``: per method, mean and std over runs of the final distance at
    every episode, the mean over the last 5 % of episodes, and when the greedy policy first
    hit the target in each run (an evaluation episode index, or null)."""
    out = pathlib.Path(out)
    tail = last5_episodes(spec)
    methods = {}
    for method in spec.methods:
        runs = load_runs(out, spec, method)
        final = np.stack([r["final_distance"] for r in runs])
        last5 = final[:, -tail:].mean(axis=1)
        first_hits = []
        for r in runs:
            hits = np.nonzero(r["eval_hit_rate"] >= 1.0)[0]
            first_hits.append(int(r["eval_episode"][hits[0]]) if hits.size else None)
        methods[method.name] = {
            "learner": method.learner, "params": method.params,
            "final_distance_mean": np.round(final.mean(axis=0), 5).tolist(),
            "final_distance_std": np.round(final.std(axis=0), 5).tolist(),
            "last5_final_distance_per_run": np.round(last5, 5).tolist(),
            "last5_final_distance_mean": float(last5.mean()), "last5_final_distance_std": float(last5.std()),
            "last5_hit_rate_mean": float(np.mean([r["hit"][-tail:].mean() for r in runs])),
            "last5_wall_hit_rate_mean": float(np.mean([r["wall_hit"][-tail:].mean() for r in runs])),
            "first_greedy_hit_episode": first_hits,
            "wall_time_per_run": [float(r["wall_time"]) for r in runs],
            "seeds": [dict(zip(("env", "eval", "learner"), map(int, r["seeds"]))) for r in runs],
        }
    results = {
        "spec": spec.to_dict(), "versions": _versions(),
        "wall_time": _wall_time(out),
        "cpu_time_of_runs": float(sum(sum(m["wall_time_per_run"]) for m in methods.values())),
        "last5_episodes": tail, "methods": methods,
    }
    atomic_write(out / "results.json", lambda f: f.write(json.dumps(results).encode()))
    return results


def _terminate(signum, frame):
    raise KeyboardInterrupt  # so `kill` unwinds like Ctrl-C: the pool's exit stops its workers


@contextlib.contextmanager
def interrupt_message(out):
    """Ctrl-C or SIGTERM: stop the workers, keep what is finished, say how to resume."""
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished runs are kept in {out}; continue with --resume", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
