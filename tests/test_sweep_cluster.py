"""Sweeps with --address on a Ray cluster started by the tests: two nodes on this machine (a head and
a worker, 1 CPU each, so that jobs run on both), the worker lost mid-sweep; and an address nothing
answers on."""

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from runs import NEEDS_RAY, InProcess, arrays, assert_same_arrays

from snn_arm import runner, sweep

pytest.importorskip("ray", reason=NEEDS_RAY)
from snn_arm.sweep import ray_tune  # noqa: E402 - needs Ray

RAY = os.path.join(os.path.dirname(sys.executable), "ray")  # the ray command of this Python's environment
EPISODES = 6000  # a job of a second or two on a Ray worker
SPEC = f"""domain = "reach"
task = "constant"
runs = 2
episodes = {EPISODES}
seed = 1
[task_kwargs]
n_links = 3
[[methods]]
name = "VF global"
learner = "vf_global"
alpha = 0.02
beta = 2.5
"""
SWEEP = """spec = "tiny.toml"
[grid]
"VF global.alpha" = [0.01, 0.04]
"""


def _files(tmp):
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tiny.toml").write_text(SPEC)
    (tmp / "sweep.toml").write_text(SWEEP)
    return tmp / "sweep.toml"


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _token(tmp):
    """The environment with a token for Ray's token authentication (on by default), kept out of
    ~/.ray: a driver without one stops before it tries the address."""
    path = tmp / "auth_token"
    path.write_text(secrets.token_hex(32))
    return {**os.environ, "RAY_AUTH_TOKEN_PATH": str(path)}


def _session(sid):
    """The live processes of session ``sid``: a node's daemons and Ray workers, all started from its
    `ray start` (its own session)."""
    pids = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rpartition(")")[2].split()  # state, ppid, pgrp, session, ...
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(pid))
    return pids


def _jobs_running(sid):
    """How many of a node's Ray workers run a job: are in a trial's train() (Ray titles a worker
    process after what it runs)."""
    count = 0
    for pid in _session(sid):
        try:
            with open(f"/proc/{pid}/cmdline") as f:
                count += f.read().startswith("ray::ImplicitFunc.train")
        except OSError:
            continue
    return count


def _kill_sessions(*sids):
    for sid in sids:
        for pid in _session(sid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    _wait_for(lambda: not any(_session(sid) for sid in sids), timeout=10)


def _wait_for(condition, timeout, proc=None):
    deadline = time.time() + timeout
    while not condition():
        assert proc is None or proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


class Nodes:
    """A head and a worker node, each `ray start` in a session of its own (so that the worker's
    processes, and only those, can be killed), and the drivers started on them."""

    def __init__(self, env):
        # Ray's workers at normal priority, so that other work on the machine cannot starve the jobs.
        self.env, self.sessions = {**env, "RAY_worker_niceness": "0"}, []
        self.temp = tempfile.mkdtemp(prefix="snn-ray-")  # short: Ray's socket paths must stay under 108 characters

    def start(self):
        port = _free_port()
        self.address = f"127.0.0.1:{port}"
        # Both at once: the worker's `ray start` waits for the head's.
        head = self._start("head", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
                           "--include-dashboard=false", f"--dashboard-port={_free_port()}")
        worker = self._start("worker", f"--address={self.address}")
        for proc in (head, worker):
            output, _ = proc.communicate(timeout=120)
            assert proc.returncode == 0, output
        self.head, self.worker = head.pid, worker.pid

    def _start(self, name, *options):
        ports = [f"--dashboard-agent-listen-port={_free_port()}", f"--metrics-export-port={_free_port()}"]
        proc = subprocess.Popen([RAY, "start", *options, *ports, "--num-cpus=1", f"--temp-dir={self.temp}/{name}",
                                 "--disable-usage-stats"], env=self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.sessions.append(proc.pid)
        return proc

    def sweep(self, sweep_file, out, *extra):
        """`snn-arm sweep` on the cluster, its jobs checkpointing as often as they look for a stop."""
        cmd = [sys.executable, "-m", "snn_arm.cli", "sweep", str(sweep_file), "--out", str(out),
               "--address", self.address, *extra]
        env = {**self.env, "SNN_ARM_CHECKPOINT_SECONDS": str(runner.CHECK_SECONDS)}
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                start_new_session=True)
        self.sessions.append(proc.pid)
        return proc

    def close(self):
        try:
            _kill_sessions(*self.sessions)
        finally:
            shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture
def nodes(tmp_path):
    nodes = Nodes(_token(tmp_path))
    try:
        nodes.start()
        yield nodes
    finally:
        nodes.close()


def _lines(stderr):
    """stderr without the progress bar."""
    return [line for line in stderr.splitlines() if line.strip() and "job/s" not in line and "%|" not in line]


def _finished(out):
    """Every finished run file: its inode and modification time (rewritten, either would change)."""
    return {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.rglob("run_*.npz")}


def _without_wall_times(summary):
    """sweep.json but what a clock measured."""
    drop = ("wall_time", "cpu_time_of_runs")
    summary = {k: v for k, v in summary.items() if k not in drop}
    summary["configurations"] = [{**c, "per_run": {k: v for k, v in c["per_run"].items() if k != "wall_time"}}
                                 for c in summary["configurations"]]
    return summary


def test_a_sweep_that_loses_a_node_says_resume_and_resumes_to_the_files_of_an_uninterrupted_one(
        nodes, tmp_path, monkeypatch):
    """The worker node SIGKILLed (its raylet, its Ray workers, every process of it) while it runs a
    job: the jobs on the head run on, the invocation ends in one line saying to continue with
    --resume, and --resume runs only the lost job from its checkpoint, to the files of a sweep that
    never lost anything."""
    sweep_file = _files(tmp_path / "files")
    out = tmp_path / "out"
    proc = nodes.sweep(sweep_file, out)
    # The worker runs a job that has checkpointed: it runs one, and every running job has a
    # checkpoint (a job's checkpoint is removed as it finishes).
    def worker_job_checkpointed():
        running = [_jobs_running(sid) for sid in (nodes.head, nodes.worker)]
        return running[1] and len(list(out.rglob("*.ckpt"))) >= sum(running)

    _wait_for(worker_job_checkpointed, timeout=120, proc=proc)
    _kill_sessions(nodes.worker)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    lines = _lines(stderr)
    assert len(lines) == 1, stderr
    match = re.fullmatch(r"(\d) of 4 jobs lost their Ray worker \(its node died, or it was killed or ran out of "
                         r"memory; the first: grid/vf_global/alpha_0\.0[14] run [01]\): finished runs and "
                         rf"checkpoints are kept in {re.escape(str(out))}; continue with --resume", lines[0])
    assert match, lines[0]
    kept = _finished(out)
    assert len(kept) == 4 - int(match[1]), lines[0]
    # The job killed while it ran lost only what it did since its last checkpoint (another job Ray
    # placed on the dead node before it knew may have none).
    episodes = [int(np.load(p)["episode"]) for p in out.rglob("*.ckpt")]
    assert episodes and all(0 < e < EPISODES for e in episodes), episodes
    assert json.loads((out / "wall_time.json").read_text())["invocations"][-1]["status"] == "worker died"

    proc = nodes.sweep(sweep_file, out, "--resume")  # on the head alone
    # Meanwhile (the resumed driver mostly waits for Ray) the sweep that never lost anything, here.
    monkeypatch.setattr(ray_tune, "Cluster", InProcess)
    s = sweep.load_sweep(sweep_file)
    straight = tmp_path / "straight"
    sweep.run_sweep(s, straight, progress_bar=False)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    now = _finished(out)
    assert len(now) == 4 and all(now[p] == stamp for p, stamp in kept.items()), "a finished job was run again"
    statuses = [e["status"] for e in json.loads((out / "wall_time.json").read_text())["invocations"]]
    assert statuses == ["worker died", "finished"]
    for c in s.configurations:
        assert_same_arrays(arrays(out / c.folder, c.spec), arrays(straight / c.folder, c.spec))
    assert _without_wall_times(json.loads((out / "sweep.json").read_text())) == \
        _without_wall_times(json.loads((straight / "sweep.json").read_text()))


def test_a_cluster_address_nothing_answers_on_is_one_line_naming_it_before_any_work(tmp_path):
    """Ray itself retries such an address for ever (a warning every 35 s); the subprocess's timeout
    keeps that from holding up the suite."""
    sweep_file = _files(tmp_path / "files")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "snn_arm.cli", "sweep", str(sweep_file), "--out", str(out),
                           "--address", "127.0.0.1:1"], capture_output=True, text=True, timeout=30,
                          env=_token(tmp_path))
    assert proc.returncode == 2
    lines = _lines(proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("snn-arm sweep: error: Ray address 127.0.0.1:1 "), proc.stderr
    assert "nothing answers there (Connection refused)" in lines[0], lines[0]
    assert not out.exists()
