"""Faults a careful user meets: received folders, two invocations at once, damaged files, diverging
learners, signals. Each test plants the fault and checks that nothing runs that should not, nothing
computed is lost, and the message names what is wrong."""

import json
import os
import pickle
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from runs import arrays, assert_same_arrays, run, tiny

from snn_arm import cli, files, results, runner
from snn_arm import spec as spec_lib


class _Planted:
    """Unpickling this runs code: it writes a file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _checkpoint_path(out, spec, run=0, method=0):
    return results.run_path(out, spec.methods[method], run).with_suffix(".ckpt")


def test_a_planted_pickle_checkpoint_runs_no_code(tmp_path, capsys):
    """A results folder from someone else holds a checkpoint that would run code when unpickled;
    --resume must read it as data only: it is set aside, nothing runs, the run is recomputed."""
    spec, _ = run(tmp_path / "straight", tiny(), workers=1)
    out, marker = tmp_path / "received", tmp_path / "code_ran"
    runner.prepare(spec, out, resume=False)
    for payload in (pickle.dumps({"episode": 5, "learner": _Planted(marker)}),
                    None):  # and an npz whose arrays are pickled objects
        ckpt = _checkpoint_path(out, spec)
        ckpt.parent.mkdir(parents=True, exist_ok=True)
        if payload is None:
            with open(ckpt, "wb") as f:
                np.savez(f, episode=np.array(5), learner=np.array([_Planted(marker)], dtype=object))
        else:
            ckpt.write_bytes(payload)
        run(out, tiny(), workers=1, resume=True)
        assert not marker.exists()
        assert "set aside damaged" in capsys.readouterr().err and list(ckpt.parent.glob("run_0.ckpt.damaged-*"))
        assert_same_arrays(arrays(tmp_path / "straight", spec), arrays(out, spec))
        for path in (out / "runs").rglob("run_*.npz"):
            path.unlink()


def test_a_second_invocation_on_the_same_folder_is_refused(tmp_path):
    spec = spec_lib.parse_spec(tiny(), name="tiny")
    with files.FolderLock(tmp_path):
        with pytest.raises(files.FolderBusy, match=rf"{tmp_path} is in use by pid {os.getpid()} on .*; wait for it"):
            runner.run_spec(spec, tmp_path, workers=1, progress_bar=False)
    assert not (tmp_path / "spec.json").exists()  # refused before any work
    # A lock file left by a process that died is taken over (the kernel released its lock).
    (tmp_path / ".lock").write_text("pid 999999 on elsewhere since yesterday: snn-arm run\n")
    runner.run_spec(spec, tmp_path, workers=1, progress_bar=False)
    assert (tmp_path / "results.json").exists()


def test_two_invocations_started_together_do_not_mix(tmp_path):
    """Two `snn-arm run` with different seeds into one folder: one runs, the other is refused
    with a line naming the running process; the folder holds one seed's results only."""
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('domain = "reach"\ntask = "constant"\nruns = 2\nepisodes = 3000\n[task_kwargs]\nn_links = 3\n'
                         '[[methods]]\nlearner = "vf_global"\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "snn_arm.cli", "run", str(spec_file), "--out", str(out), "--workers", "1"]
    first = subprocess.Popen(cmd + ["--seed", "5"], stderr=subprocess.PIPE, text=True)
    while not (out / ".lock").exists() or not (out / ".lock").read_text():
        time.sleep(0.01)
    first.send_signal(signal.SIGSTOP)  # hold it inside its invocation while the second one starts
    try:
        second = subprocess.run(cmd + ["--seed", "6"], capture_output=True, text=True, timeout=120)
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(timeout=300) == 0
    assert second.returncode == 2 and f"is in use by pid {first.pid}" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    stored = json.loads((out / "spec.json").read_text())
    summary = json.loads((out / "results.json").read_text())
    assert stored["seed"] == summary["spec"]["seed"] == 5


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_shape"])
def test_a_damaged_run_file_is_set_aside_and_recomputed(tmp_path, capsys, damage):
    spec, _ = run(tmp_path, tiny(), workers=1)
    expected = arrays(tmp_path, spec)
    path = results.run_path(tmp_path, spec.methods[1], 1)
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "garbage":
        path.write_bytes(b"not a zip file")
    else:
        with np.load(path) as z:
            saved = {k: z[k] for k in z.files}
        saved["return"] = saved["return"][:7]
        np.savez(path, **saved)
    with pytest.raises(ValueError, match=rf"{path}"):  # plot names the file
        from snn_arm import plots
        plots.load_results(tmp_path)
    run(tmp_path, tiny(), workers=1, resume=True)
    err = capsys.readouterr().err
    assert f"set aside damaged {path}" in err and "it is recomputed" in err
    assert len(list(path.parent.glob("run_1.npz.damaged-*"))) == 1
    assert_same_arrays(expected, arrays(tmp_path, spec))


def test_a_truncated_checkpoint_restarts_its_run(tmp_path, monkeypatch, capsys):
    spec = spec_lib.parse_spec(tiny(runs=1, episodes=60), name="tiny")
    runner.run_spec(spec, tmp_path / "straight", workers=1, progress_bar=False)
    out = tmp_path / "out"
    runner.prepare(spec, out, resume=False)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)
    with pytest.raises(runner.Interrupted):
        runner.run_job(spec, 0, 0, out, should_stop=lambda: True)
    ckpt = _checkpoint_path(out, spec)
    ckpt.write_bytes(ckpt.read_bytes()[:200])
    runner.run_spec(spec, out, workers=1, resume=True, progress_bar=False)
    assert "set aside damaged" in capsys.readouterr().err
    assert_same_arrays(arrays(tmp_path / "straight", spec), arrays(out, spec))


def test_damaged_bookkeeping_files_are_named(tmp_path, capsys):
    spec, _ = run(tmp_path, tiny(), workers=1)
    (tmp_path / "spec.json").write_text('{"name": ')
    with pytest.raises(ValueError, match=rf"{tmp_path / 'spec.json'} is not a readable spec file"):
        run(tmp_path, tiny(), workers=1, resume=True)
    (tmp_path / "spec.json").write_text(json.dumps(spec.to_dict(), indent=1))
    (tmp_path / "wall_time.json").write_text("[1, 2")
    run(tmp_path, tiny(), workers=1, resume=True)
    assert f"set aside damaged {tmp_path / 'wall_time.json'}" in capsys.readouterr().err


def test_a_diverging_learner_stops_with_a_clear_error_and_no_summary(tmp_path, capsys):
    """VF global at alpha 0.3 on reach/constant overshoots every update (the winners' errors add
    up): the weights grow without bound. Each run stops at its first non-finite weight, the other
    method's runs finish, no summary is written, the command exits non-zero, and a resume
    recomputes nothing."""
    toml = tmp_path / "diverge.toml"
    toml.write_text('domain = "reach"\ntask = "constant"\nruns = 2\nepisodes = 2000\n'
                    '[[methods]]\nname = "VF global fast"\nlearner = "vf_global"\nalpha = 0.3\n'
                    '[[methods]]\nname = "VF global"\nlearner = "vf_global"\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--out", str(out), "--workers", "1"]) != 0
    err = capsys.readouterr().err
    pattern = (r"VF global fast \(alpha 0.3, beta 2.5\) run [01] diverged at episode \d+: \d+ NaN and \d+ infinite "
               r"of 40 weights; try a smaller alpha")
    assert len(re.findall(pattern, err)) == 2, err
    assert "Warning" not in err and not (out / "results.json").exists()
    spec = spec_lib.load_spec(toml)
    assert all(results.run_path(out, spec.methods[1], r).exists() for r in range(2))
    marker = out / "runs" / "vf_global_fast" / "run_0.diverged.json"
    stamp = marker.stat().st_mtime_ns
    assert cli.main(["run", str(toml), "--out", str(out), "--workers", "1", "--resume"]) != 0
    assert len(re.findall(pattern, capsys.readouterr().err)) == 2 and marker.stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match=pattern):  # nor does a figure average it
        from snn_arm import plots
        plots.load_results(out)


def test_writes_through_a_symlink_out_of_the_folder_are_refused(tmp_path):
    spec = spec_lib.parse_spec(tiny(), name="tiny")
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "runs").mkdir(parents=True)
    (out / "runs" / "vf_global").symlink_to(elsewhere)
    with pytest.raises(ValueError, match="leads outside .*; refusing to write results there"):
        runner.run_spec(spec, out, workers=1, resume=True, progress_bar=False)
    assert not list(elsewhere.iterdir())


def _spec_file(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text('domain = "reach"\ntask = "binary"\nruns = 2\nepisodes = 3000\n[task_kwargs]\n'
                    'n_links = 3\n[[methods]]\nlearner = "vf_global"\n[[methods]]\nlearner = "cma_es"\n')
    return path


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The run the interrupted ones are compared with: the same spec, never stopped (run once for
    the module's tests, which only read it)."""
    tmp = tmp_path_factory.mktemp("uninterrupted")
    spec = spec_lib.load_spec(_spec_file(tmp))
    runner.run_spec(spec, tmp / "out", workers=2, progress_bar=False)
    return arrays(tmp / "out", spec)


def _start(tmp_path, out, workers):
    cmd = [sys.executable, "-m", "snn_arm.cli", "run", str(_spec_file(tmp_path)), "--out", str(out),
           "--workers", str(workers)]
    env = {**os.environ, "SNN_ARM_CHECKPOINT_SECONDS": "0.3"}  # checkpoints early, so the test can wait for them
    return cmd, subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)


def _resume(cmd) -> int:
    """The interrupted command again with --resume, in this process: what it continues from is on disk only
    (a process of its own would spend seconds starting, importing and forking its workers anew)."""
    return cli.main([*cmd[3:], "--resume"])


def _children(pid, pattern=None) -> list[str]:
    return subprocess.run(["pgrep", *(["-f", pattern] if pattern else []), "-P", str(pid)], capture_output=True,
                          text=True).stdout.split()


def _descendants(pid) -> list[str]:
    """Every process under ``pid``: the fork server, its workers, the resource tracker."""
    found = _children(pid)
    return found + [d for child in found for d in _descendants(child)]


def _workers(pid) -> list[str]:
    """The workers of a run: the children of its fork server."""
    return [w for server in _children(pid, "forkserver") for w in _children(server)]


def _wait_for_checkpoints(out, n=1, timeout=120):
    deadline = time.time() + timeout
    while len(list(out.rglob("*.ckpt"))) < n:
        assert time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.1)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT to the group"])
def test_a_signal_stops_the_workers_in_one_line_and_resume_finishes_the_same(tmp_path, how, uninterrupted):
    """`kill` or Ctrl-C during a 2-worker run: the workers checkpoint and stop, one line says how to
    resume, exit code 130; --resume then gives exactly the files of an uninterrupted run."""
    out = tmp_path / "out"
    cmd, proc = _start(tmp_path, out, workers=2)
    _wait_for_checkpoints(out, n=2)
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: every process of the group
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130
    lines = [line for line in err.splitlines() if line.strip() and "ep/s" not in line and "%|" not in line]
    assert lines == [f"interrupted: finished runs and checkpoints are kept in {out}; continue with --resume"], err
    wall = json.loads((out / "wall_time.json").read_text())
    assert wall["invocations"][-1]["status"] == "interrupted" and wall["seconds"] > 0
    assert _resume(cmd) == 0
    assert_same_arrays(uninterrupted, arrays(out, spec_lib.load_spec(_spec_file(tmp_path))))


def test_a_killed_main_process_stops_its_workers_and_keeps_its_time(tmp_path, uninterrupted):
    out = tmp_path / "out"
    cmd, proc = _start(tmp_path, out, workers=2)
    _wait_for_checkpoints(out, n=2)

    def recorded():
        return json.loads((out / "wall_time.json").read_text())["invocations"][-1]["seconds"]

    # the wall clock is rewritten as often as the jobs checkpoint (every 0.3 s here; the main loop
    # looks every 0.5 s), not every 5 s: two successive rewrites while it runs lie well within 5 s;
    # and 1 s of it is recorded before the kill
    deadline, seen = time.time() + 60, [recorded()]
    while len(seen) < 3 or seen[-1] < 1:
        assert time.time() < deadline and proc.poll() is None, f"the wall clock was not updated while running: {seen}"
        if (now := recorded()) != seen[-1]:
            seen.append(now)
        time.sleep(0.05)
    assert seen[2] - seen[1] < 2.5, f"the wall clock was rewritten {seen[2] - seen[1]:.1f} s after its last write"
    workers = _descendants(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 30
    alive = workers
    while alive and time.time() < deadline:
        alive = [w for w in workers if os.path.exists(f"/proc/{w}") and
                 "Z" not in open(f"/proc/{w}/stat").read().split()[2]]
        time.sleep(0.2)
    assert workers and not alive, "workers outlived the main process"
    wall = json.loads((out / "wall_time.json").read_text())
    assert wall["invocations"][-1]["status"] == "running" and wall["invocations"][-1]["seconds"] >= 1
    assert _resume(cmd) == 0
    wall = json.loads((out / "wall_time.json").read_text())
    assert [e["status"] for e in wall["invocations"]] == ["killed", "finished"]
    assert_same_arrays(uninterrupted, arrays(out, spec_lib.load_spec(_spec_file(tmp_path))))


def test_a_killed_worker_ends_the_invocation_in_one_line_and_resume_finishes(tmp_path, uninterrupted):
    """A worker killed outright (the OOM killer, say) must not hang the run: the invocation ends
    with one line and exit 1, and --resume finishes with the same files."""
    out = tmp_path / "out"
    cmd, proc = _start(tmp_path, out, workers=2)
    _wait_for_checkpoints(out, n=2)
    os.kill(int(_workers(proc.pid)[0]), signal.SIGKILL)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 1
    lines = [line for line in err.splitlines() if line.strip() and "ep/s" not in line and "%|" not in line]
    assert len(lines) == 1 and lines[0].startswith("a worker process died") and "--resume" in lines[0], err
    assert _resume(cmd) == 0
    assert_same_arrays(uninterrupted, arrays(out, spec_lib.load_spec(_spec_file(tmp_path))))


def test_a_worker_whose_main_process_died_during_a_finished_job_exits(monkeypatch):
    """The kernel's signal came while the job ran, and the job still finished: the worker must
    exit now, not wait for work that no main process will send (it would hold the pipes open)."""
    exits = []
    monkeypatch.setattr(runner.os, "_exit", lambda code: exits.append(code))
    monkeypatch.setitem(runner._worker_state, "parent", os.getppid())

    def work(*args):
        runner._worker_state["orphaned"] = True  # SIGUSR1 during the job
        return ["done"]

    monkeypatch.setattr(runner, "_work", work)
    monkeypatch.setitem(runner._worker_state, "orphaned", False)
    spec = spec_lib.parse_spec(tiny(), name="tiny")
    runner._worker((spec.to_dict(), [(0, 0)], "unused", False))
    assert exits == [0]
