"""The result files of a run folder, and the summary over runs (``results.json``).

Output folder of ``snn-arm run``::

    spec.json                    the resolved spec (checked again by --resume)
    runs/<method>/run_<r>.npz    per episode: return, final_distance, hit, steps, wall_hit;
                                 greedy evaluations; weight snapshots (none for an agent
                                 recorded by snn_arm.gym.Recorder); seeds; wall time
    runs/<method>/run_<r>.ckpt   an unfinished run's state at an episode boundary (data only)
    runs/<method>/run_<r>.diverged.json   a run stopped by non-finite weights or returns
    results.json                 summary over runs (see ``summarise``)
    wall_time.json               seconds spent by every invocation, interrupted and killed ones included
    .lock                        held by the invocation writing into the folder
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import pathlib
import platform

import numpy as np

from snn_arm import checkpoint, checks, files, learners
from snn_arm.spec import Method, Spec, make_env, make_learner, n_evals

FIELDS = ("return", "final_distance", "hit", "steps", "wall_hit")
DTYPES = {"return": np.float64, "final_distance": np.float64, "hit": bool, "steps": np.int32, "wall_hit": bool}
WALL_TIME_FILE = "wall_time.json"
SNAPSHOT_EPISODES = (1, 10, 100, 1000)  # after which episodes a run file holds the weights (and after the last)


class Diverged(ValueError):
    """A learner produced non-finite weights or returns; the messages name method, run, episode."""


def _spec_in(path: pathlib.Path, what: str, key: str | None = None) -> Spec:
    """The spec stored in a JSON file of a results folder (under ``key``); errors name the file."""
    data = files.read_json(path, f"{what} file")
    try:
        return Spec.from_dict(data[key] if key else data)
    except (TypeError, KeyError, AttributeError) as error:
        raise ValueError(f"{path} is not a {what} written by `snn-arm run` ({type(error).__name__}: {error})") from None


def read_spec(out) -> Spec:
    """The spec a results folder was run with (its spec.json); errors name the file."""
    path = pathlib.Path(out) / "spec.json"
    if not path.exists():
        raise FileNotFoundError(f"no spec.json in {out}: is it a `snn-arm run` output folder?")
    return _spec_in(path, "spec")


def summary_spec(out) -> Spec:
    """The spec of a folder's summary (results.json), else its spec.json. They differ while a folder
    is grown with more runs (``--resume --runs``): plots and the report keep showing the runs the
    summary was made from until the new one is written."""
    path = pathlib.Path(out) / "results.json"
    return _spec_in(path, "results", key="spec") if path.exists() else read_spec(out)


def read_summary(out) -> dict | None:
    """A folder's summary (results.json, ``summarise``), or None while it has none (not run, or unfinished)."""
    path = pathlib.Path(out) / "results.json"
    return files.read_json(path, "results file") if path.exists() else None


RUNS = "runs"  # a folder's run files, in one subfolder per method


def run_path(out: pathlib.Path, method: Method, run: int) -> pathlib.Path:
    return pathlib.Path(out) / RUNS / method.slug / f"run_{run}.npz"


def read_wall_time(out: pathlib.Path) -> dict:
    """``{"seconds": total, "invocations": [{"started", "seconds", "status"}, ...]}`` of a folder;
    a damaged file is set aside (it holds bookkeeping, not results) and counting starts anew."""
    path = pathlib.Path(out) / WALL_TIME_FILE
    if not path.exists():
        return {"seconds": 0.0, "invocations": []}
    try:
        data = files.read_json(path, "wall-time file")
        if not isinstance(data, dict) or not all(isinstance(e.get("seconds"), (int, float)) and "status" in e
                                                 for e in data["invocations"]):
            raise ValueError("not a list of invocations")
        return data
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        files.set_aside(path, f"{error}; wall time counts from now")
        return {"seconds": 0.0, "invocations": []}


def wall_time(out: pathlib.Path) -> float:
    """Seconds spent so far by ``run_spec`` on this folder, over all its invocations."""
    return float(read_wall_time(out)["seconds"])


def expected_arrays(spec: Spec, method: Method | None = None) -> dict[str, tuple]:
    """The arrays of a finished run file and their shapes (None: any length), for this spec and
    method (by default its first; methods with a hidden layer have other weight shapes). A method
    recorded from an external agent (``snn_arm.gym.Recorder``) has no network: no weight snapshots
    and no populations."""
    method = method or spec.methods[0]
    shapes = {k: (spec.episodes,) for k in FIELDS}
    evals = (n_evals(spec.episodes, spec.eval_every),)
    shapes.update(eval_episode=evals, eval_distance=evals, eval_hit_rate=evals,
                  seeds=(3,), wall_time=())
    if method.recorded:
        return shapes
    weights = weights_shape(spec, method)
    n_snap = len({n for n in SNAPSHOT_EPISODES if n <= spec.episodes} | {spec.episodes})
    shapes.update(snapshot_episodes=(n_snap,), snapshots=(n_snap, *weights), state_population_names=(None,),
                  state_population_starts=(None,), state_population_sizes=(None,), action_population_size=())
    return shapes


_WEIGHTS_SHAPES: dict = {}


def weights_shape(spec: Spec, method: Method) -> tuple:
    """The shape of the method's weights on the spec's task, from a learner built on it once per
    task, learner and params (building the task and the learner costs tens of milliseconds, and
    every reading of a run file or checkpoint asks)."""
    key = (spec.domain, spec.task, json.dumps(spec.task_kwargs, sort_keys=True, default=repr), method.learner,
           learners.learner_class(method.learner), json.dumps(method.params, sort_keys=True, default=repr))
    if key not in _WEIGHTS_SHAPES:
        _WEIGHTS_SHAPES[key] = make_learner(method, make_env(spec, 0), 0).weights.shape
    return _WEIGHTS_SHAPES[key]


def max_file_bytes(spec: Spec, method: Method) -> int:
    """The most a run file or checkpoint of this spec and method holds, with room to spare: a file from
    someone else declaring more is refused before it is read (``checkpoint.load``)."""
    weights = 0 if method.recorded else 8 * math.prod(weights_shape(spec, method))
    # per episode: its log, a greedy evaluation, and a learner's record (CMA-ES: a sampler state, about
    # 0.5 kB, per generation of at least one episode)
    per_episode = BYTES_PER_EPISODE + 3 * 8 + 4096
    return 2**20 + spec.episodes * per_episode + 16 * weights  # 16: snapshots, the learner's state


def read_run(path: pathlib.Path, spec: Spec | None = None, expected: dict | None = None,
             max_bytes: int = checkpoint.MAX_BYTES) -> dict:
    """A run file's arrays, read as data only; DamagedFile naming the file when it is unreadable, holds
    more than ``max_bytes`` (``max_file_bytes``), or (given the spec) lacks an array or has one of the
    wrong shape."""
    run = checkpoint.load(path, max_bytes)
    if spec is not None:
        expected = expected or expected_arrays(spec)
        missing = [k for k in expected if k not in run]
        if missing:
            raise checkpoint.DamagedFile(f"{path} is not a run file of this spec (it lacks {', '.join(missing)})")
        for key, shape in expected.items():
            got = run[key].shape
            if len(got) != len(shape) or any(e is not None and e != g for e, g in zip(shape, got)):
                raise checkpoint.DamagedFile(f"{path} is not a run file of this spec ({key} has shape {got}, "
                                             f"expected {tuple('any' if e is None else e for e in shape)})")
    return run


def diverged_runs(out, spec: Spec) -> list[dict]:
    """The records of the spec's runs that stopped on non-finite weights or returns."""
    found = []
    for method in spec.methods:
        for r in range(spec.runs):
            path = run_path(out, method, r)
            marker = path.with_name(path.stem + ".diverged.json")
            if marker.exists():
                found.append(files.read_json(marker, "divergence record"))
    return found


def load_runs(out, spec: Spec, method: Method) -> list[dict]:
    """The .npz files of one method's runs, as dicts of arrays; a missing, diverged or damaged
    run file is named in the error."""
    out = pathlib.Path(out)
    expected, max_bytes = expected_arrays(spec, method), max_file_bytes(spec, method)
    result = []
    for r in range(spec.runs):
        path = run_path(out, method, r)
        marker = path.with_name(path.stem + ".diverged.json")
        if marker.exists():
            raise ValueError(files.read_json(marker, "divergence record")["message"])
        if not path.exists():
            how = ("record it with snn_arm.gym.Recorder" if method.recorded else f"resume it with `snn-arm run "
                   f"tasks/{spec.name}.toml --out {out} --runs {spec.runs} --episodes {spec.episodes} "
                   f"--seed {spec.seed} --resume`")
            raise FileNotFoundError(f"{path.relative_to(out).as_posix()} missing: the run is unfinished; {how}")
        result.append(read_run(path, spec, expected, max_bytes))
    return result


BYTES_PER_EPISODE = sum(np.dtype(t).itemsize for t in DTYPES.values())


def check_memory(spec: Spec, at_once: int) -> None:
    """ValueError (before any work) when the per-episode logs of ``at_once`` jobs (at most all of
    them) would not fit in half of this machine's memory."""
    at_once = min(at_once, len(spec.methods) * spec.runs)
    checks.fits_memory(3 * BYTES_PER_EPISODE * spec.episodes * at_once,  # log, checkpoint, file
                       "episodes", f"the logs of {at_once} runs of {spec.episodes} episodes at once",
                       "fewer episodes or --workers")


def last5_episodes(spec: Spec) -> int:
    """How many final episodes the "last 5 %" figures average over (at least one)."""
    return max(1, math.ceil(0.05 * spec.episodes))


def versions() -> dict:
    import mujoco

    from snn_arm import __version__
    return {"snn_arm": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "mujoco": mujoco.__version__, "dm_control": importlib.metadata.version("dm-control"),  # no __version__
            "cma": importlib.metadata.version("cma")}  # not importing pycma, which costs seconds


def summarise(spec: Spec, out) -> dict:
    """Writes ``results.json``: per method and per run, the means over the last 5 % of episodes
    of the final distance, the return (the score of tasks without a target, dm_control's), the
    sampled hit and wall-hit rates; their mean (and std)
    over runs; and when the greedy policy first hit the target in each run (an evaluation
    episode, or null). Refuses (ValueError naming them) when runs diverged: no summary averages
    a diverged run."""
    out = pathlib.Path(out)
    diverged = diverged_runs(out, spec)
    if diverged:
        raise Diverged("\n".join(d["message"] for d in diverged))
    tail = last5_episodes(spec)
    methods = {}
    for method in spec.methods:
        runs = load_runs(out, spec, method)
        per_run = {k: np.array([r[k][-tail:].mean() for r in runs]) for k in FIELDS if k != "steps"}
        first_hits = []
        for r in runs:
            hits = np.nonzero(r["eval_hit_rate"] >= 1.0)[0]
            first_hits.append(int(r["eval_episode"][hits[0]]) if hits.size else None)
        last5 = per_run["final_distance"]
        methods[method.name] = {
            "learner": method.learner, "params": method.params,
            "last5_final_distance_per_run": np.round(last5, 5).tolist(),
            "last5_final_distance_mean": float(last5.mean()), "last5_final_distance_std": float(last5.std()),
            "last5_return_per_run": np.round(per_run["return"], 5).tolist(),
            "last5_return_mean": float(per_run["return"].mean()), "last5_return_std": float(per_run["return"].std()),
            "last5_hit_rate_per_run": np.round(per_run["hit"], 5).tolist(),
            "last5_hit_rate_mean": float(per_run["hit"].mean()),
            "last5_wall_hit_rate_mean": float(per_run["wall_hit"].mean()),
            "first_greedy_hit_episode": first_hits,
            "wall_time_per_run": [float(r["wall_time"]) for r in runs],
            "seeds": [dict(zip(("env", "eval", "learner"), map(int, r["seeds"]))) for r in runs],
        }
    results = {
        "spec": spec.to_dict(), "versions": versions(),
        "wall_time": wall_time(out),
        "cpu_time_of_runs": float(sum(sum(m["wall_time_per_run"]) for m in methods.values())),
        "last5_episodes": tail, "methods": methods,
    }
    files.write_json(out / "results.json", results)
    return results
