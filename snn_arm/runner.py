"""The runner behind ``snn-arm run``: every method x run of a spec is one job, run in parallel,
checkpointed, resumable; result files as ``snn_arm.results`` describes them.

What an interruption costs: a job stops at the next episode boundary after Ctrl-C, ``kill``
(SIGTERM) or the death of the main process, writes its checkpoint and exits; without a
signal (SIGKILL, power loss) at most ``CHECKPOINT_SECONDS`` of a job's work is lost. A
results folder is locked for the whole invocation, so two invocations cannot mix.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import pathlib
import signal
import sys
import time
from typing import NoReturn

import numpy as np

import snn_arm
from snn_arm import checkpoint, checks, files, learners, results, suite
from snn_arm import network as net
from snn_arm.results import Diverged  # noqa: F401 - raised by run_spec, through results.summarise
from snn_arm.spec import Spec, make_env, make_learner, run_seeds

# A job writes its checkpoint this often (SNN_ARM_CHECKPOINT_SECONDS sets it, e.g. longer on a
# shared file system): at most this much of its work is lost to SIGKILL or a power cut.
CHECKPOINT_SECONDS = float(os.environ.get("SNN_ARM_CHECKPOINT_SECONDS", 10.0))
CHECK_SECONDS = 0.2  # how often a job looks for a stop request (and a dead main process)
# Runs in lockstep pay a cost per decision that is shared by the runs: fewer than this many run
# faster alone (measured by `snn-arm bench`'s lockstep rows: break-even 2 runs on reach, 4 on navigate).
LOCKSTEP_MIN_RUNS = 4


class Interrupted(Exception):
    """The invocation was asked to stop; finished runs and checkpoints are kept."""


class LearnerFailed(ValueError):
    """A run stopped because its learner (or its task) raised mid-run; the message names the learner,
    its package and the run. Its last checkpoint and every other run's files are kept."""


def play_episode(env, act, observe=None, first=None) -> dict:
    """One episode: ``act(observation) -> action``; ``observe(reward, last, next_observation)`` if
    learning (``learners.observer``: the observation only where the time limit cut the episode off,
    dm_env's LAST with discount > 0). ``first`` is the episode's first TimeStep when the caller has
    already reset ``env``."""
    step = env.reset() if first is None else first
    total, steps = 0.0, 0
    while not step.last():
        step = env.step(act(step.observation))
        total += step.reward
        steps += 1
        if observe is not None:
            last = step.last()
            observe(step.reward, last, step.observation if last and step.discount > 0 else None)
    task = env.task
    return {"return": total, "final_distance": task.distance_to_target(env.physics),
            "hit": task.target_hit(env.physics), "steps": steps, "wall_hit": bool(task.hit_wall)}


# --- one run -------------------------------------------------------------------------

def _diverged_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(path.stem + ".diverged.json")


def _check_finite(result: dict, learner, method, run: int, episode: int, weights_finite=None) -> str | None:
    """Why the run diverged at this episode (non-finite return or weights), or None;
    ``weights_finite`` when the caller has checked the weights already."""
    weights = learner.weights
    if weights_finite is None:
        weights_finite = bool(np.isfinite(weights).all())
    if weights_finite and np.isfinite(result["return"]):
        return None
    bad = ~np.isfinite(weights)
    params = ", ".join(f"{k} {v}" for k, v in method.params.items())
    what = (f"{int(np.isnan(weights).sum())} NaN and {int(np.isinf(weights).sum())} infinite of {weights.size} "
            f"weights" if bad.any() else f"return {result['return']}")
    return f"{method.name} ({params}) run {run} diverged at episode {episode}: {what}; try a smaller alpha"


class Job:
    """One method x run in progress: its learner, its greedy evaluation, its logs — everything a
    checkpoint holds. ``task_random`` is the RandomState of the task instance it learns on (its
    own dm_control env's, or its arm's in a batch)."""

    def __init__(self, spec: Spec, method_index: int, run: int, out: pathlib.Path, task_random):
        self.spec, self.run, self.method = spec, run, spec.methods[method_index]
        self.path = results.run_path(out, self.method, run)
        self.ckpt = self.path.with_suffix(".ckpt")
        self.seeds = run_seeds(spec, self.method, run)
        self.task_random = task_random
        self.eval_env = make_env(spec, self.seeds["eval"], run)
        self.learner = make_learner(self.method, self.eval_env, self.seeds["learner"])
        self.eval_rng = np.random.default_rng(self.seeds["eval"])
        self.episode, self.elapsed, self.evals, self.snapshots = 0, 0.0, [], {}
        self.log = {k: np.zeros(spec.episodes, results.DTYPES[k]) for k in results.FIELDS}

    @classmethod
    def open(cls, spec, method_index, run, out, task_random) -> "Job":
        """The job, resumed from its checkpoint if it has one; a damaged checkpoint is set aside
        and the job starts afresh."""
        job = cls(spec, method_index, run, out, task_random)
        job.reported = job.began = None
        if job.ckpt.exists():
            try:
                job._restore()
            except checkpoint.DamagedFile as error:
                files.set_aside(job.ckpt, str(error).split(" (", 1)[-1].rstrip(")"))
                task_random.seed(job.seeds["env"])  # as a fresh task instance would be
                job = cls(spec, method_index, run, out, task_random)
        job.reported, job.began = job.episode, time.perf_counter()
        return job

    def _restore(self) -> None:
        data = checkpoint.load(self.ckpt, results.max_file_bytes(self.spec, self.method))
        try:
            n = int(data["episode"])
            log = {k: data["log"][k] for k in results.FIELDS}
            if not 0 < n < self.spec.episodes or any(v.shape != (self.spec.episodes,) for v in log.values()):
                raise ValueError(f"it holds {n} episodes of logs shaped {log['return'].shape}, the spec asks for "
                                 f"{self.spec.episodes}")
            self.learner.restore(data["learner"])
            checkpoint.set_random_state(self.task_random, data["env_random"])
            checkpoint.set_random_state(self.eval_env.task.random, data["eval_random"])
            checkpoint.set_generator_state(self.eval_rng, data["eval_rng"])
            self.snapshots = {int(k): v for k, v in data["snapshots"].items()}
            self.evals = [(int(e), float(d), float(h)) for e, d, h in data["evals"]]
            self.episode, self.elapsed, self.log = n, float(data["elapsed"]), log
        except (KeyError, ValueError, TypeError) as error:
            raise checkpoint.DamagedFile(f"{self.ckpt} does not fit the spec ({type(error).__name__}: "
                                         f"{error})") from None

    def record(self, result: dict, progress=None, weights_finite=None) -> str | None:
        """Books one learning episode: its log, the snapshot and greedy evaluation due after it, and
        a divergence check (``weights_finite``: see ``_check_finite``). Returns "done" (the run
        file is written), "diverged", or None."""
        spec, n = self.spec, self.episode + 1
        for key in results.FIELDS:
            self.log[key][self.episode] = result[key]
        self.episode = n
        why = _check_finite(result, self.learner, self.method, self.run, n, weights_finite)
        if why is not None:
            files.write_json(_diverged_path(self.path), {"method": self.method.name, "run": self.run, "episode": n,
                                                          "params": self.method.params, "message": why})
            self.ckpt.unlink(missing_ok=True)
            return "diverged"
        if n in results.SNAPSHOT_EPISODES or n == spec.episodes:
            self.snapshots[n] = self.learner.weights.copy()
        if n % spec.eval_every == 0 or n == spec.episodes:
            greedy = learners.greedy_policy(self.learner, self.eval_rng)
            outcomes = [play_episode(self.eval_env, greedy) for _ in range(spec.eval_episodes)]
            self.evals.append((n, np.mean([o["final_distance"] for o in outcomes]),
                               np.mean([o["hit"] for o in outcomes])))
        if progress is not None and (n - self.reported >= 100 or n == spec.episodes):
            self.report_progress(progress)
        if n == spec.episodes:
            self._finish()
            return "done"
        return None

    def fail(self, error: Exception) -> NoReturn:
        """Raises for ``error`` raised mid-run: a file system error as it is, else one line naming
        the method, run, episode and learner (a plug-in's bug must not read as snn-arm's)."""
        if isinstance(error, (OSError, Interrupted, LearnerFailed)):
            raise error  # not "from error": an exception that is its own cause sends Ray Tune into a loop
        why = f"learner {learners.describe(self.method.learner)} raised {type(error).__name__}: {error}"
        raise LearnerFailed(f"{self.method.name} run {self.run} failed after {self.episode} episodes: {why}") from error

    def report_progress(self, progress) -> None:
        progress(self.episode - self.reported)
        self.reported = self.episode

    def spent(self, seconds: float) -> None:
        """Adds wall time to this run's account (a batch shares its time among its runs)."""
        self.elapsed += seconds

    def save_checkpoint(self) -> None:
        snapshots = self.snapshots
        try:
            state = learners.data_state(self.learner)
        except Exception as error:  # noqa: BLE001 - named by self.failed
            self.fail(error)
        checkpoint.save(self.ckpt, {
            "episode": np.array(self.episode), "elapsed": np.array(self.elapsed), "log": self.log,
            "evals": np.array(self.evals, float).reshape(-1, 3),
            "snapshot_episodes": np.array(sorted(snapshots), np.int64),
            "snapshots": {str(k): snapshots[k] for k in sorted(snapshots)},
            "env_random": checkpoint.random_state(self.task_random),
            "eval_random": checkpoint.random_state(self.eval_env.task.random),
            "eval_rng": checkpoint.generator_state(self.eval_rng), "learner": state})

    def _finish(self) -> None:
        evals, snapshots, network = self.evals, self.snapshots, self.learner.network
        arrays = dict(self.log)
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
            seeds=np.array([self.seeds["env"], self.seeds["eval"], self.seeds["learner"]], np.uint64),
            wall_time=np.array(self.elapsed),
        )
        files.atomic_write(self.path, lambda f: np.savez_compressed(f, **arrays))
        self.ckpt.unlink(missing_ok=True)


def _finished(spec: Spec, method_index: int, run: int, out: pathlib.Path) -> str | None:
    path = results.run_path(out, spec.methods[method_index], run)
    return "done" if path.exists() else "diverged" if _diverged_path(path).exists() else None


def checkpointed_episodes(spec: Spec, method, run: int, out: pathlib.Path) -> int:
    """Episodes a job has already done: all of them when finished, its checkpoint's count, or 0."""
    path = results.run_path(out, method, run)
    if path.exists() or _diverged_path(path).exists():
        return spec.episodes
    ckpt = path.with_suffix(".ckpt")
    if not ckpt.exists():
        return 0
    try:
        return int(checkpoint.load(ckpt, results.max_file_bytes(spec, method))["episode"])
    except Exception:  # noqa: BLE001 - a damaged checkpoint counts as nothing done
        return 0


class _Clock:
    """When a loop of jobs should look for a stop request, and when their checkpoints are due."""

    def __init__(self):
        self.last_check = self.last_checkpoint = time.perf_counter()

    def check_due(self, now) -> bool:
        if now - self.last_check <= CHECK_SECONDS:
            return False
        self.last_check = now
        return True

    def checkpoint_due(self, now) -> bool:
        if now - self.last_checkpoint <= CHECKPOINT_SECONDS:
            return False
        self.last_checkpoint = now
        return True


def run_job(spec: Spec, method_index: int, run: int, out: pathlib.Path, progress=None, should_stop=None,
            tick=None) -> str:
    """Runs (or resumes from its checkpoint) one method x run on its own dm_control env and
    writes its .npz.

    Returns "done", or "diverged" (a ``run_<r>.diverged.json`` says why). ``progress(n)`` is
    told every hundred episodes how many more are done; ``should_stop()`` is asked every
    ``CHECK_SECONDS`` — when true the job checkpoints and raises Interrupted; ``tick()`` is
    called as often.
    """
    finished = _finished(spec, method_index, run, out)
    if finished:
        return finished
    env = make_env(spec, run_seeds(spec, spec.methods[method_index], run)["env"], run)
    job = Job.open(spec, method_index, run, out, env.task.random)
    observe, clock = learners.observer(job.learner), _Clock()
    while True:
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging learner is caught by name
                result = play_episode(env, job.learner.act, observe)
            now = time.perf_counter()
            job.spent(now - job.began)
            job.began = now
            status = job.record(result, progress)
        except Exception as error:  # noqa: BLE001 - named by job.failed
            job.fail(error)
        if status is not None:
            return status
        if clock.check_due(now):
            if tick is not None:
                tick()
            if should_stop is not None and should_stop():
                job.save_checkpoint()
                if progress is not None:
                    job.report_progress(progress)
                raise Interrupted
            if clock.checkpoint_due(now):
                job.save_checkpoint()


def lockstep_methods(spec: Spec) -> list[int]:
    """The methods whose runs step in lockstep (``learners.lockstep``): on the arm's domains (one map
    for every run), a learner that lockstep supports. The others' runs go one by one."""
    from snn_arm import batch
    from snn_arm.learners import lockstep

    if spec.domain not in batch.DOMAINS or (suite.draws_map(spec.domain, spec.task)
                                            and "map_seed" not in spec.task_kwargs):
        return []
    candidates = [k for k, m in enumerate(spec.methods) if not m.recorded
                  and learners.learner_class(m.learner) in lockstep.RULES]  # no plug-in built for nothing
    if not candidates:
        return []
    env, most = make_env(spec, 0, 0), checks.MEMORY / 4 / (net.RUN_COPIES * 8 * spec.runs)
    made = {k: make_learner(spec.methods[k], env, 0) for k in candidates}
    # a method's weights all at once, as one run's fit in memory (network._check_size) or run alone
    return [k for k, learner in made.items() if lockstep.supports(learner) and learner.weights.size <= most]


def run_lockstep(spec: Spec, jobs, out: pathlib.Path, progress=None, should_stop=None, tick=None) -> list[str]:
    """Runs (or resumes) method x run jobs of ``lockstep_methods`` together: their physics on one
    batch of arms (``snn_arm.batch``: every arm's substeps inside MuJoCo), each method's learners
    as one ``Lockstep`` (weights with a leading run axis), each job with its own seeds and random
    streams: the run files of ``run_job`` on each, bit for bit. Jobs checkpoint and stop at their
    own episode boundaries; returns each job's outcome ("done", "diverged")."""
    from snn_arm import batch as batch_lib
    from snn_arm.learners import lockstep

    outcomes = [_finished(spec, k, r, out) for k, r in jobs]
    todo = [job for job, outcome in zip(jobs, outcomes) if outcome is None]
    outcomes = [o for o in outcomes if o is not None]
    if not todo:
        return outcomes
    seeds = [run_seeds(spec, spec.methods[k], r)["env"] for k, r in todo]
    with batch_lib.Batch(spec.domain, spec.task, seeds, spec.task_kwargs, threads=1) as arms:
        group = [Job.open(spec, k, r, out, arms.randoms[i]) for i, (k, r) in enumerate(todo)]
        members = {}  # a team per learner setting (a method's runs)
        for i, job in enumerate(group):
            members.setdefault(lockstep.key(job.learner), []).append(i)
        teams = [(np.array(m), lockstep.group([group[i].learner for i in m])) for m in members.values()]
        n = len(group)
        active, needs_reset = np.ones(n, bool), np.ones(n, bool)
        totals, steps = np.zeros(n), np.zeros(n, np.int64)
        actions = np.zeros((n, arms.action_spec().shape[0]), np.int8)
        weights_finite = np.ones(n, bool)
        clock, stopping, checkpoint_due = _Clock(), False, np.zeros(n, bool)
        began = time.perf_counter()
        while active.any():
            starting = needs_reset & active
            if starting.any():
                observations = arms.reset(starting)
                totals[starting], steps[starting], needs_reset[starting] = 0.0, 0, False
            live = np.flatnonzero(active)
            acting = []  # (team, the jobs of its members that act)
            for jobs_of_team, team in teams:
                runs = np.flatnonzero(active[jobs_of_team])
                if len(runs):
                    acting_jobs = jobs_of_team[runs]
                    try:
                        actions[acting_jobs] = team.act(runs, {k: v[acting_jobs] for k, v in observations.items()})
                    except Exception as error:  # noqa: BLE001 - named by job.failed
                        group[acting_jobs[0]].fail(error)
                    acting.append((team, acting_jobs))
            with np.errstate(over="ignore", invalid="ignore"):
                step = arms.step(actions, active)
                observations = step.observation
                ended = step.terminated | step.truncated
                for team, acting_jobs in acting:  # traces also bootstrap from s' where the time limit cut off
                    cut = step.truncated[acting_jobs]
                    following = {k: v[acting_jobs] for k, v in observations.items()} if cut.any() else None
                    try:
                        team.observe(step.reward[acting_jobs], ended[acting_jobs], following, cut)
                    except Exception as error:  # noqa: BLE001 - named by job.failed
                        group[acting_jobs[0]].fail(error)
                    weights_finite[acting_jobs] = np.isfinite(team.theta[team.runs]).all(axis=(1, 2))
            totals[live] += step.reward[live]
            steps[live] += 1
            needs_reset[live] = ended[live]
            now = time.perf_counter()
            for i in live:
                group[i].spent((now - began) / len(live))
            began = now
            for i in live[needs_reset[live]]:  # the jobs at an episode boundary
                job = group[i]
                try:
                    status = job.record({"return": totals[i], "final_distance": step.distance[i], "hit": bool(
                        step.hit[i]), "steps": int(steps[i]), "wall_hit": bool(step.wall[i])}, progress,
                        bool(weights_finite[i]))
                except Exception as error:  # noqa: BLE001 - named by job.failed
                    job.fail(error)
                if status is None and (stopping or checkpoint_due[i]):
                    job.save_checkpoint()
                    checkpoint_due[i] = False
                    if stopping:
                        status = "interrupted"
                        if progress is not None:
                            job.report_progress(progress)
                if status is not None:
                    outcomes.append(status)
                    active[i] = False
            if clock.check_due(now):
                if tick is not None:
                    tick()
                stopping = stopping or (should_stop is not None and should_stop())
                if clock.checkpoint_due(now):
                    checkpoint_due[:] = True
    if "interrupted" in outcomes:
        raise Interrupted
    return outcomes


# --- workers -------------------------------------------------------------------------

_worker_state = {}  # in a worker process: the shared counter and stop event, its parent's pid


def _init_worker(counter, stop, main):
    # Ctrl-C reaches every process of the terminal's group: the main process handles it and
    # sets `stop`; a worker that died of it would lose its work and print a traceback. SIGTERM
    # keeps its default: it is how the pool ends idle workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The parent is the fork server, which exits when the main process does: unless a worker keeps
    # open the server's "alive" pipe, which each inherits, so it is closed.
    from multiprocessing import forkserver

    with contextlib.suppress(OSError, TypeError, AttributeError):
        os.close(forkserver._forkserver._forkserver_alive_fd)
    parent = os.getppid()
    _worker_state.update(counter=counter, stop=stop, parent=parent, busy=False, orphaned=False)
    # When the main process dies, however it dies, the kernel tells its workers (Linux): an idle
    # one exits, a busy one checkpoints its job first.
    signal.signal(signal.SIGUSR1, _orphaned)
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGUSR1)  # PR_SET_PDEATHSIG
    if os.getppid() != parent or not _alive(main):  # died before the request was made
        os._exit(0)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):  # gone, or its number taken by someone else's process
        return False
    return True


def _orphaned(signum, frame):
    _worker_state["orphaned"] = True
    if not _worker_state["busy"]:
        os._exit(0)


def _count(n):
    counter = _worker_state["counter"]
    with counter.get_lock():
        counter.value += n


def _worker_should_stop() -> bool:
    # A dead main process (even SIGKILLed) leaves its workers to the init process.
    return (_worker_state["stop"].is_set() or _worker_state["orphaned"]
            or os.getppid() != _worker_state["parent"])


def _work(spec: Spec, group, out: pathlib.Path, together: bool, progress=None, should_stop=None,
          tick=None) -> list[str]:
    """Runs a group of jobs: ``together`` in lockstep, or one after another."""
    if together:
        return run_lockstep(spec, group, out, progress, should_stop, tick)
    return [run_job(spec, k, r, out, progress, should_stop, tick) for k, r in group]


def _worker(args):
    spec_dict, group, out, together = args
    _worker_state["busy"] = True
    try:
        return _work(Spec.from_dict(spec_dict), group, pathlib.Path(out), together, _count, _worker_should_stop)
    except Interrupted:
        if _worker_state["orphaned"] or os.getppid() != _worker_state["parent"]:
            os._exit(0)  # checkpointed; nobody is left to take the result
        return ["interrupted"]
    finally:
        _worker_state["busy"] = False
        # The main process died while this job ran and the job still finished (its files are written):
        # the signal came while busy, and no other will come to end this worker waiting for work.
        if _worker_state["orphaned"]:
            os._exit(0)


# --- all runs ------------------------------------------------------------------------

class Stop:
    """Turns Ctrl-C and SIGTERM into a stop request while jobs run; a second Ctrl-C stops at once."""

    def __init__(self):
        self.requested = False

    def _handle(self, signum, frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self):
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)


class WallClock:
    """This invocation's entry in ``wall_time.json``, rewritten every few seconds, so that even a
    SIGKILLed invocation keeps (nearly) all of its time: it loses at most what its jobs lose."""

    EVERY = min(5.0, CHECKPOINT_SECONDS)

    def __init__(self, out: pathlib.Path):
        self.path = out / results.WALL_TIME_FILE
        self.invocations = results.read_wall_time(out)["invocations"]
        for entry in self.invocations:  # "running" left by an invocation that could not say how it ended
            if entry["status"] == "running":
                entry["status"] = "killed"
        self.entry = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "seconds": 0.0, "status": "running"}
        self.invocations.append(self.entry)
        self._start = self._written = time.perf_counter()
        self.write()

    def write(self, status: str | None = None) -> None:
        now = time.perf_counter()
        self.entry["seconds"] = now - self._start
        if status is not None:
            self.entry["status"] = status
        self._written = now
        files.write_json(self.path, {"seconds": sum(e["seconds"] for e in self.invocations),
                                     "invocations": self.invocations}, indent=1)

    def tick(self) -> None:
        if time.perf_counter() - self._written > self.EVERY:
            self.write()


def prepare(spec: Spec, out: pathlib.Path, resume: bool) -> None:
    """Checks the folder against the spec (before any work) and writes spec.json; on resume,
    sets aside every run file that cannot be read or does not fit the spec."""
    spec_file = out / "spec.json"
    wanted = json.loads(json.dumps(spec.to_dict()))
    runs_dir = out / results.RUNS
    files.check_inside(out, runs_dir)
    for method in spec.methods:
        files.check_inside(out, runs_dir / method.slug)
        files.remove_leftovers(runs_dir / method.slug)
    files.remove_leftovers(out)
    if runs_dir.exists():  # results to protect (a spec.json alone holds none)
        if not resume:
            raise ValueError(f"{out} already holds results; pass --resume to continue them or choose another --out")
        stored = files.read_json(spec_file, "spec file") if spec_file.exists() else {}
        diff = sorted(k for k in wanted.keys() | stored.keys() if stored.get(k) != wanted.get(k))
        if diff == ["runs"] and isinstance(stored["runs"], int) and wanted["runs"] > stored["runs"]:
            # a run's seeds depend on its index only (spec.run_seeds), so more runs extend the folder
            files.write_json(spec_file, wanted, indent=1)
        elif diff == ["runs"]:
            raise ValueError(f"{out} holds {stored['runs']} runs per method; on resume the number of runs "
                             f"can only grow (asked for {wanted['runs']}); choose another --out")
        elif diff:
            raise ValueError(f"{out} holds results of a different spec (fields differ: {', '.join(diff)}); "
                             "choose another --out")
        for method in spec.methods:
            expected, max_bytes = results.expected_arrays(spec, method), results.max_file_bytes(spec, method)
            for r in range(spec.runs):
                path = results.run_path(out, method, r)
                if path.exists():
                    try:
                        results.read_run(path, spec, expected, max_bytes)
                    except checkpoint.DamagedFile as error:
                        files.set_aside(path, str(error).split(" (", 1)[-1].rstrip(")"))
    else:
        files.write_json(spec_file, wanted, indent=1)


def run_spec(spec: Spec, out, workers: int | None = None, resume: bool = False, progress_bar: bool = True,
             lockstep: bool = True) -> dict:
    """Runs every method x run of ``spec`` into ``out`` and writes ``results.json``.

    Each worker steps its share of the runs of ``lockstep_methods`` together (``run_lockstep``)
    and runs the others one after another; ``lockstep=False`` runs every job alone (the same
    files, slower: the reference lockstep is checked against). Raises Interrupted when asked to
    stop (what is done is kept; ``resume=True`` continues), and Diverged, after every other job
    has finished, when some runs diverged.
    """
    from tqdm import tqdm

    out = pathlib.Path(out)
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    together = set(lockstep_methods(spec)) if lockstep else set()
    workers = workers or os.cpu_count() or 1
    every_job = [(k, r) for k in range(len(spec.methods)) for r in range(spec.runs)]
    results.check_memory(spec, sum(sorted(len(g) for _, g in _groups(every_job, together, workers))[-workers:]))
    with files.FolderLock(out), Stop() as stop:
        prepare(spec, out, resume)
        clock = WallClock(out)
        jobs = [(k, r) for k, r in every_job if not results.run_path(out, spec.methods[k], r).exists()]
        done = sum(checkpointed_episodes(spec, spec.methods[k], r, out)
                   for k in range(len(spec.methods)) for r in range(spec.runs))
        bar = tqdm(total=len(spec.methods) * spec.runs * spec.episodes, initial=done, unit="ep", desc=spec.name,
                   disable=not progress_bar, file=sys.stderr, mininterval=0.5 if sys.stderr.isatty() else 30.0)
        groups = _groups(jobs, together, workers)
        workers = min(workers, max(1, len(groups)))
        status = "interrupted"
        try:
            run = _run_in_process if workers == 1 else _run_in_pool
            outcomes = run(spec, out, groups, workers, bar, stop, clock)
            status = "interrupted" if "interrupted" in outcomes else "finished"
        except WorkerDied:
            status = "worker died"
            raise
        finally:
            bar.close()
            clock.write(status)  # counted also when interrupted: a resumed run's wall time covers every invocation
        if status == "interrupted":
            raise Interrupted
        return results.summarise(spec, out)


def _groups(jobs, together: set, workers: int) -> list[tuple[bool, list]]:
    """The units of work, (in lockstep, jobs): the jobs of the methods ``together`` shared among
    the workers, at least LOCKSTEP_MIN_RUNS to a share, then every other job alone."""
    steps_together = [job for job in jobs if job[0] in together]
    shares = min(workers, len(steps_together) // LOCKSTEP_MIN_RUNS)
    groups = [(True, steps_together[w::shares]) for w in range(shares)]
    return groups + [(False, [job]) for job in jobs if job[0] not in together or not shares]


def _run_in_process(spec, out, groups, workers, bar, stop, clock) -> list[str]:
    try:
        return [outcome for together, group in groups
                for outcome in _work(spec, group, out, together, bar.update, lambda: stop.requested, clock.tick)]
    except Interrupted:
        return ["interrupted"]


class WorkerDied(RuntimeError):
    """A worker process died (killed, out of memory); finished runs and checkpoints are kept."""


def _context(spec: Spec):
    """Workers forked from a fork server that has imported the runner once (a spawned worker spends a
    second or more of CPU importing it), and the modules the spec's learners name in ``PRELOAD``
    (pycma: another second), never from the main process: they start clean of its MuJoCo/GL state.
    The server lives as long as the main process, with the preload of the first spec it ran."""
    preload = [m for method in spec.methods if not method.recorded
               for m in getattr(learners.learner_class(method.learner), "PRELOAD", ())]
    multiprocessing.set_forkserver_preload(list(dict.fromkeys([__name__, *preload])))
    return multiprocessing.get_context("forkserver")


def _run_in_pool(spec, out, groups, workers, bar, stop, clock) -> list[str]:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # Threaded eigendecompositions (CMA-ES) in every worker would fight over the cores.
    snn_arm.single_thread_blas()
    ctx = _context(spec)
    counter, stop_event = ctx.Value("q", 0), ctx.Event()
    seen, outcomes = 0, []
    # An executor, not a Pool: a worker that dies breaks it loudly instead of hanging the run.
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(counter, stop_event, os.getpid())) as pool:
        pending = {pool.submit(_worker, (spec.to_dict(), group, str(out), together)) for together, group in groups}
        try:
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                outcomes += [outcome for f in done for outcome in f.result()]
                if stop.requested and not stop_event.is_set():
                    stop_event.set()  # workers checkpoint at their next episode boundary and return
                    for f in pending:
                        if f.cancel():  # never started: nothing to checkpoint
                            outcomes.append("interrupted")
                    pending = {f for f in pending if not f.cancelled()}
                value = counter.value  # read once: increments between two reads would be lost
                bar.update(value - seen)
                seen = value
                clock.tick()
        except BrokenProcessPool:
            raise WorkerDied("a worker process died (killed, or out of memory?)") from None
    bar.update(counter.value - seen)
    return outcomes


@contextlib.contextmanager
def interrupt_message(out):
    """An interrupted invocation: one line saying what is kept and how to continue, exit code 130."""
    try:
        yield
    except (Interrupted, KeyboardInterrupt):
        print(f"\ninterrupted: finished runs and checkpoints are kept in {out}; continue with --resume",
              file=sys.stderr)
        raise SystemExit(130) from None
    except WorkerDied as error:
        print(f"\n{error}: finished runs and checkpoints are kept in {out}; continue with --resume", file=sys.stderr)
        raise SystemExit(1) from None
