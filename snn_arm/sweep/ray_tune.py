"""A sweep's jobs on Ray Tune: a grid search over the jobs, one trial per configuration x run, each
trial ``runner.run_job`` (the job of ``snn-arm run``, writing the same files into the same folders).

Ray starts on this machine's cores, or joins a running cluster (``address``; the results folder
must then be on a file system every node sees at the same path, and snn-arm installed on every
node). A stop (Ctrl-C, SIGTERM) is passed to the running jobs through a small actor on the
driver's node: each checkpoints at its next episode boundary and returns, and no new job starts;
a job whose driver died (even SIGKILLed) finds the actor gone and stops the same way. A job whose
Ray worker or node died is lost since its last checkpoint; the others run on, and the invocation
ends saying to continue with --resume.
"""

from __future__ import annotations

import logging
import os
import pathlib
import shutil
import signal
import socket
import sys
import tempfile
import time

try:
    import ray
    from ray import tune
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
except ImportError:
    raise ImportError("snn-arm sweep runs on Ray Tune, which is not installed: pip install 'snn-arm[ray]' "
                      "(in the repository: pip install '.[ray]')") from None

import snn_arm
from snn_arm import results, runner
from snn_arm.spec import Spec

# Ray Tune's own SIGINT handler would kill running trials: runner.Stop turns the signal into a stop
# request that lets every job checkpoint. The run files are the results, so no per-trial logs.
TUNE_ENV = {"TUNE_DISABLE_SIGINT_HANDLER": "1", "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1",
            "TUNE_RESULT_BUFFER_LENGTH": "0", "RAY_AIR_NEW_OUTPUT": "0"}
ASK_SECONDS = 1.0  # how often a job asks whether to stop (one round trip to the stop actor)
# What a job's failure is when it was not the job's own doing: its worker process or its node died.
LOST = (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
        ray.exceptions.OutOfMemoryError)


class _StopFlag:
    """Set by the driver on a stop request; read by the jobs."""

    def __init__(self):
        self.requested = False

    def request(self):
        self.requested = True

    def is_requested(self) -> bool:
        return self.requested


class _Asked:
    """A job's ``should_stop``: true once the driver asked to stop or is gone."""

    def __init__(self, flag):
        self.flag, self.last, self.answer = flag, -ASK_SECONDS, False

    def __call__(self) -> bool:
        now = time.monotonic()
        if not self.answer and now - self.last >= ASK_SECONDS:
            self.last = now
            try:
                self.answer = ray.get(self.flag.is_requested.remote(), timeout=60)
            except ray.exceptions.RayError:  # the actor died with its driver
                self.answer = True
        return self.answer


def _job(config, specs, out, flag):
    """One trial: one configuration x run."""
    folder, run = config["job"]
    asked = _Asked(flag)
    if asked():
        return {"status": "interrupted"}
    try:
        status = runner.run_job(Spec.from_dict(specs[folder]), 0, run, pathlib.Path(out) / folder, should_stop=asked)
    except runner.Interrupted:
        status = "interrupted"
    return {"status": status}


class _Tracker(tune.Callback, tune.Stopper):
    """Counts finished jobs, keeps the wall clock, passes a stop request to the jobs, and stops the
    experiment once no job runs any more (so that every running one could checkpoint)."""

    def __init__(self, configurations, out, stop, flag, clock, bar, job_done):
        self.paths = {c.folder: (c.spec, out / c.folder) for c in configurations}
        self.stop, self.flag, self.clock, self.bar, self.job_done = stop, flag, clock, bar, job_done
        self.running, self.statuses, self.problem, self.asked = set(), [], None, False

    def __getstate__(self):
        # Tune pickles its callbacks into tuner.pkl for Tuner.restore, which a sweep never uses (its
        # run files are its state); the progress bar and the stop request stay in this process.
        return {}

    def on_step_begin(self, iteration, trials, **info):
        self.clock.tick()
        if (self.stop.requested or self.problem) and not self.asked:
            self.asked = True
            self.flag.request.remote()

    def on_trial_start(self, iteration, trials, trial, **info):
        self.running.add(trial.trial_id)

    def on_trial_result(self, iteration, trials, trial, result, **info):
        status = result.get("status")
        self.statuses.append(status)
        if status in ("done", "diverged"):
            self.bar.update(1)
            folder, run = trial.config["job"]
            spec, path = self.paths[folder]
            written = results.run_path(path, spec.methods[0], run)
            if status == "done" and not written.exists():
                if self.problem is None:
                    self.problem = (f"{written} was written by a Ray worker but is not here: --out must be a folder "
                                    "every Ray node sees at the same path (a shared file system)")
            else:
                self.job_done(folder)

    def on_trial_complete(self, iteration, trials, trial, **info):
        self.running.discard(trial.trial_id)

    def on_trial_error(self, iteration, trials, trial, **info):
        self.running.discard(trial.trial_id)

    # tune.Stopper
    def __call__(self, trial_id, result) -> bool:
        return False

    def stop_all(self) -> bool:
        return self.asked and not self.running


class Cluster:
    """Ray for one invocation: a local Ray on ``workers`` of this machine's cores (default: all), or
    the cluster at ``address`` (or RAY_ADDRESS), running at most ``workers`` jobs at once."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.workers = workers
        if self.address:
            _check_answers(self.address)

    def __enter__(self) -> "Cluster":
        self.owned = False
        return self

    def _start(self):
        """Ray, started (or joined) when there is a first job to run."""
        if ray.is_initialized():
            return
        # One BLAS thread per job, as in snn-arm run's workers: a local Ray's workers inherit it from
        # this process's environment, a cluster's are told.
        snn_arm.single_thread_blas()
        options = dict(log_to_driver=False, logging_level=logging.ERROR)
        # ray.init makes SIGTERM exit the driver at once; the sweep's own handler (runner.Stop) lets
        # the running jobs checkpoint first, so it is put back.
        sigterm = signal.getsignal(signal.SIGTERM)
        if self.address:
            env = {k: os.environ.get(k, "1") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
            if "SNN_ARM_CHECKPOINT_SECONDS" in os.environ:  # else the nodes' own (or the default)
                env["SNN_ARM_CHECKPOINT_SECONDS"] = os.environ["SNN_ARM_CHECKPOINT_SECONDS"]
            ray.init(address=self.address, runtime_env={"env_vars": env}, **options)
        else:
            ray.init(num_cpus=self.workers or os.cpu_count() or 1, include_dashboard=False, **options)
        signal.signal(signal.SIGTERM, sigterm)
        self.owned = True

    def __exit__(self, *exc):
        if self.owned:
            ray.shutdown()

    def run(self, configurations, out: pathlib.Path, stop, clock, progress_bar, job_done) -> str:
        """Every unfinished job of ``configurations``: "finished" or "interrupted"; RuntimeError
        naming the first job that failed. ``job_done(folder)`` is called in this process after each
        job that finished."""
        from tqdm import tqdm

        jobs = [[c.folder, r] for c in configurations for r in c.unfinished_runs(out)]
        total = sum(c.spec.runs for c in configurations)
        if not jobs:
            return "finished"
        self._start()
        # On the driver's node, so that it dies with the driver and not with another node.
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        flag = ray.remote(num_cpus=0, scheduling_strategy=here)(_StopFlag).remote()
        stage = configurations[0].stage
        bar = tqdm(total=total, initial=total - len(jobs), unit="job", desc=f"{stage} stage", disable=not progress_bar,
                   file=sys.stderr, mininterval=0.5 if sys.stderr.isatty() else 30.0)
        tracker = _Tracker(configurations, out, stop, flag, clock, bar, job_done)
        for key, value in TUNE_ENV.items():
            os.environ.setdefault(key, value)
        # A failed job is told in one line at the end (its traceback is in its Ray Tune record), not
        # by Tune's tracebacks as it fails.
        logging.getLogger("ray.tune").setLevel(logging.CRITICAL)
        trainable = tune.with_parameters(_job, specs={c.folder: c.spec.to_dict() for c in configurations},
                                         out=str(out), flag=flag)
        # Ray Tune's bookkeeping holds pickles (tuner.pkl, its search state, error.pkl), so it stays out
        # of the results folder: a temporary folder on the driver (Tune's trials save no checkpoints
        # there, so other nodes never write to it), removed unless it holds the record of a failed job.
        storage = pathlib.Path(tempfile.mkdtemp(prefix="snn-arm-tune-"))
        keep = False
        tuner = tune.Tuner(
            trainable, param_space={"job": tune.grid_search(jobs)},
            tune_config=tune.TuneConfig(reuse_actors=True, max_concurrent_trials=self.workers),
            run_config=tune.RunConfig(name=f"{stage}-{time.strftime('%Y%m%dT%H%M%S')}", storage_path=str(storage),
                                      verbose=0, stop=tracker, callbacks=[tracker],
                                      failure_config=tune.FailureConfig(max_failures=0)))
        try:
            grid = tuner.fit()
            if tracker.problem:
                raise OSError(tracker.problem)
            failed = [r for r in grid if r.error is not None]
            lost = [r for r in failed if isinstance(r.error, LOST)]
            if failed and len(lost) == len(failed):
                first = lost[0].config["job"]
                raise runner.WorkerDied(f"{len(lost)} of {len(jobs)} jobs lost their Ray worker (its node died, or "
                                        f"it was killed or ran out of memory; the first: {first[0]} run {first[1]})")
            if failed:
                first, keep = failed[0], True
                message = str(first.error).strip().splitlines()[-1]
                raise RuntimeError(f"{len(failed)} of {len(jobs)} jobs failed; the first, {first.config['job'][0]} "
                                   f"run {first.config['job'][1]}: {message} (Ray Tune's record: {first.path})")
        finally:
            bar.close()
            if not keep:
                shutil.rmtree(storage, ignore_errors=True)
        if stop.requested or "interrupted" in tracker.statuses or len(tracker.statuses) < len(jobs):
            return "interrupted"
        return "finished"


def _check_answers(address: str) -> None:
    """One line now for a cluster address nothing listens on (ray.init would retry it for ever)."""
    host, _, port = address.split("://")[-1].rpartition(":")
    if not port.isdigit():
        return  # "auto", or a form ray.init checks itself
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as error:
        raise ValueError(f"Ray address {address} (--address or RAY_ADDRESS): nothing answers there "
                         f"({error.strerror or error}); start the cluster with `ray start --head` on its head "
                         "node, or give the address it printed") from None
