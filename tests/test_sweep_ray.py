"""Sweeps on a local Ray started by the tests: the files of `snn-arm run`, the confirmation stage,
kills and resumes, and the leaderboard made from the result files."""

import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from runs import NEEDS_RAY, InProcess, arrays, assert_same_arrays

from snn_arm import leaderboard, plots, results, runner, stats, sweep
from snn_arm import spec as spec_lib

ray = pytest.importorskip("ray", reason=NEEDS_RAY)

SPEC = """domain = "reach"
task = "constant"
runs = 3
episodes = 300
seed = 1
[task_kwargs]
n_links = 3
[[methods]]
name = "VF global"
learner = "vf_global"
alpha = 0.02
beta = 2.5
[[methods]]
name = "CMA-ES"
learner = "cma_es"
"""
SWEEP = """spec = "tiny.toml"
[grid]
"VF global.alpha" = [0.005, 0.02, 0.08]
[confirm]
seed = 9
runs = 2
"""
TAIL = 15  # the last 5 % of 300 episodes
KILL_SWEEP = SWEEP.replace("[confirm]\nseed = 9\nruns = 2\n", "")
KILL_SPEC = SPEC.replace("episodes = 300", "episodes = 2000")


def test_a_job_that_fails_is_named_in_one_line_and_the_others_finish(cluster, tmp_path, capsys):
    """A file where a configuration's run files should go: its jobs cannot write, the others do."""
    sweep_file = _files(tmp_path / "files", SPEC.replace("runs = 3", "runs = 2"), KILL_SWEEP)
    out = tmp_path / "out"
    c = sweep.load_sweep(sweep_file).configurations[2]
    runner.prepare(c.spec, out / c.folder, resume=False)
    (out / c.folder / "runs").mkdir()
    (out / c.folder / "runs" / "vf_global").write_text("in the way")
    from snn_arm import cli

    assert cli.main(["sweep", str(sweep_file), "--out", str(out), "--resume"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "%|" not in line and line.strip()]
    assert len(err) == 1 and err[0].startswith("snn-arm sweep: error: 2 of 8 jobs failed; the first, "
                                               "grid/vf_global/alpha_0.08 run "), err
    assert "FileExistsError" in err[0] and "Ray Tune's record: " in err[0], err
    # The failed job's record (Ray Tune's traceback, with its pickles) is kept, outside the results.
    record = pathlib.Path(err[0].split("Ray Tune's record: ")[1].rstrip(")"))
    assert record.is_dir() and out not in record.parents and not (out / ".tune").exists()
    storage = record.parents[1]  # <storage>/<stage's experiment>/<trial>
    assert storage.name.startswith("snn-arm-tune-")
    shutil.rmtree(storage)
    for alpha in ("0.005", "0.02"):
        assert len(list((out / f"grid/vf_global/alpha_{alpha}/runs/vf_global").glob("run_*.npz"))) == 2
    # sweep.json lists the finished configurations (what another machine would continue from).
    listed = {c["folder"] for c in json.loads((out / "sweep.json").read_text())["configurations"]}
    assert listed == {"grid/vf_global/alpha_0.005", "grid/vf_global/alpha_0.02", "grid/cma_es/spec"}


def _start(sweep_file, out, address, *extra):
    cmd = [sys.executable, "-m", "snn_arm.cli", "sweep", str(sweep_file), "--out", str(out), *extra]
    if address:
        cmd += ["--address", address]
    env = {**os.environ, "SNN_ARM_CHECKPOINT_SECONDS": "0.5"}
    return cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                 start_new_session=True)


def _finished(out):
    """Every finished run file: its inode and modification time (rewritten, either would change)."""
    return {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.rglob("run_*.npz")}


def _wait_for(condition, timeout=300):
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


@pytest.mark.parametrize("how", ["SIGINT to the group", "SIGTERM"])
def test_ctrl_c_or_kill_on_a_sweep_with_its_own_ray_checkpoints_the_jobs_and_says_how_to_resume(tmp_path, how):
    """The default: Ray started by the sweep on this machine's cores (first in this module, before the
    module's own Ray starts). Ctrl-C (SIGINT to the group) or `kill` (SIGTERM to the driver): the
    running jobs checkpoint at an episode boundary, one line says how to continue, exit code 130."""
    sweep_file = _files(tmp_path / "files", KILL_SPEC.replace("episodes = 2000", "episodes = 20000"), KILL_SWEEP)
    out = tmp_path / "out"
    cmd, proc = _start(sweep_file, out, None, "--workers", "2")
    _wait_for(lambda: len(list(out.rglob("*.ckpt"))) >= 2)
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    lines = [line for line in stderr.splitlines() if line.strip() and "job/s" not in line and "%|" not in line]
    assert lines == [f"interrupted: finished runs and checkpoints are kept in {out}; continue with --resume"], stderr
    checkpoints = list(out.rglob("*.ckpt"))
    assert len(checkpoints) >= 2
    episodes = [int(np.load(p)["episode"]) for p in checkpoints]
    assert all(0 < e < 20000 for e in episodes)
    status = json.loads((out / "wall_time.json").read_text())["invocations"][-1]["status"]
    assert status == "interrupted"


@pytest.fixture(scope="module")
def cluster():
    """A local Ray of 2 CPUs for the whole module (starting one costs seconds)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _files(tmp, spec=SPEC, sweep_text=SWEEP):
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tiny.toml").write_text(spec)
    (tmp / "sweep.toml").write_text(sweep_text)
    return tmp / "sweep.toml"


@pytest.fixture(scope="module")
def swept(cluster, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("swept")
    s = sweep.load_sweep(_files(tmp))
    summary = sweep.run_sweep(s, tmp / "out", progress_bar=False)
    return tmp, s, summary


def _run(tmp, name, **changes):
    """`snn-arm run` of the tiny spec with some fields changed (written as a spec file by hand)."""
    text = SPEC
    for old, new in changes.items():
        text = text.replace(old, new)
    path = tmp / f"{name}.toml"
    path.write_text(text)
    spec = spec_lib.load_spec(path)
    runner.run_spec(spec, tmp / name, workers=1, progress_bar=False)
    return spec, arrays(tmp / name, spec)


def _method(got, name):
    return {k: v for k, v in got.items() if k[0] == name}


def test_a_configuration_s_folder_holds_the_run_files_of_snn_arm_run(swept):
    """The configuration at the spec's setting gives the very files of `snn-arm run SPEC`; one at
    another alpha the files of the spec with that alpha written in; every folder is read by plot."""
    tmp, s, _ = swept
    out = tmp / "out"
    _, straight = _run(tmp, "straight")
    _, fast = _run(tmp, "fast", **{"alpha = 0.02": "alpha = 0.08"})
    for folder, expected in (("grid/vf_global/alpha_0.02", straight), ("grid/vf_global/alpha_0.08", fast)):
        spec = results.read_spec(out / folder)
        assert_same_arrays(arrays(out / folder, spec), _method(expected, "VF global"))
        loaded, runs = plots.load_results(out / folder)
        assert len(runs["vf_global"]) == 3 and (out / folder / "results.json").exists()
    assert not (out / "grid" / "cma_es").exists()  # not swept: nothing to choose, so only confirmed


def test_a_sweep_folder_holds_data_only(swept):
    """Ray Tune's bookkeeping pickles (tuner.pkl, its search state) stay out of the results, so a
    sweep folder handed on holds data only: no file in it is a pickle (protocols 2 and later begin
    with byte 0x80) and every run file and checkpoint loads without one."""
    out = swept[0] / "out"
    found = [p for p in out.rglob("*") if p.is_file()]
    assert len(found) > 20 and [p for p in found if p.read_bytes()[:1] == b"\x80"] == []
    for path in (p for p in found if p.suffix in (".npz", ".ckpt")):
        with np.load(path, allow_pickle=False) as z:
            [z[k] for k in z.files]


def test_the_best_grid_setting_and_the_spec_s_run_again_on_fresh_seeds(swept):
    tmp, s, summary = swept
    out = tmp / "out"
    means = {}
    for alpha in ("0.005", "0.02", "0.08"):
        folder = out / f"grid/vf_global/alpha_{alpha}"
        means[alpha] = np.mean([np.load(folder / f"runs/vf_global/run_{r}.npz")["final_distance"][-TAIL:].mean()
                                for r in range(3)])
    best = min(means, key=means.get)
    assert summary["methods"]["VF global"]["chosen_from"] == f"grid/vf_global/alpha_{best}"
    confirmed = {c["folder"] for c in summary["configurations"] if c["stage"] == "confirm"}
    assert confirmed == {"confirm/vf_global/alpha_0.02", f"confirm/vf_global/alpha_{best}", "confirm/cma_es/spec"}
    # The confirmation stage is `snn-arm run SPEC --seed 9 --runs 2`, at the spec's setting and the best.
    _, fresh = _run(tmp, "fresh", **{"seed = 1": "seed = 9", "runs = 3": "runs = 2"})
    assert_same_arrays(arrays(out / "confirm/vf_global/alpha_0.02", results.read_spec(out / "confirm/vf_global/"
                                                                                      "alpha_0.02")),
                       _method(fresh, "VF global"))
    assert_same_arrays(arrays(out / "confirm/cma_es/spec", results.read_spec(out / "confirm/cma_es/spec")),
                       _method(fresh, "CMA-ES"))
    m = summary["methods"]["VF global"]
    assert (m["spec"], m["best"]) == ("confirm/vf_global/alpha_0.02", f"confirm/vf_global/alpha_{best}")


def test_the_summary_and_the_leaderboard_say_what_the_run_files_say(swept, tmp_path):
    tmp, s, summary = swept
    out = tmp / "out"
    for c in summary["configurations"]:
        runs = [np.load(out / c["folder"] / f"runs/{c['folder'].split('/')[1]}/run_{r}.npz") for r in range(c["runs"])]
        final = [z["final_distance"][-TAIL:].mean() for z in runs]
        assert c["per_run"]["final_distance"] == pytest.approx(final, abs=1e-5)
        assert c["mean"] == pytest.approx(np.mean(final), abs=1e-5)
        assert c["per_run"]["final_greedy_hit_rate"] == [float(z["eval_hit_rate"][-1]) for z in runs]
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "tiny.toml").write_text(SPEC)
    (tmp_path / "sweeps" / "swept.toml").write_text(SWEEP.replace('"tiny.toml"', '"tiny.toml"'))
    (tmp_path / "sweeps" / "later.toml").write_text(SWEEP)
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "swept").symlink_to(out)
    page = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "lb" / "leaderboard.md")
    text = page.read_text()
    assert (tmp_path / "lb" / "leaderboard.png").stat().st_size > 0
    assert "Not run yet: `later`, `tiny`" in text
    rows = {line.split(" | ")[0].strip("| ") + "/" + line.split(" | ")[1]: line for line in text.splitlines()
            if line.startswith("| VF global") or line.startswith("| CMA-ES")}
    best = summary["methods"]["VF global"]["best"]
    for key, folder in (("VF global/spec", "confirm/vf_global/alpha_0.02"), ("CMA-ES/spec", "confirm/cma_es/spec"),
                        ("VF global/best of 3 (confirmed on fresh seeds)", best)):
        runs = [np.load(out / folder / f"runs/{folder.split('/')[1]}/run_{r}.npz") for r in range(2)]
        final = [z["final_distance"][-TAIL:].mean() for z in runs]
        hits = sum(z["eval_hit_rate"][-1] >= 1.0 and z["hit"][-TAIL:].mean() >= 0.9 for z in runs)
        line = rows[key]
        assert f"| 2 x 300 (9) | {np.mean(final):.3f} [" in line
        assert f"| {hits}/2 = {stats.fmt_ci(*stats.wilson_ci(hits, 2), percent=True)} |" in line
    # Made again from the same files: the same page.
    again = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "lb2" / "leaderboard.md").read_text()
    assert again.replace("lb2", "lb") == text


class _CopyingCluster:
    """Stands in for Ray: a job "runs" by copying its run file from a finished sweep, and the
    invocation ends (as a machine would) after ``jobs`` of them."""

    def __init__(self, source, jobs):
        self.source, self.jobs = source, jobs

    def run(self, configurations, out, stop, clock, progress_bar, job_done):
        for c in configurations:
            for r in range(c.spec.runs):
                if self.jobs == 0:
                    return "interrupted"
                self.jobs -= 1
                target = results.run_path(out / c.folder, c.method, r)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(results.run_path(self.source / c.folder, c.method, r), target)
                job_done(c.folder)
        return "finished"


def test_a_sweep_continues_on_another_machine_from_its_summary_alone(swept, tmp_path, monkeypatch):
    """sweep.json lists each configuration as its last job finishes; carried alone to another
    machine (the run folders stay behind), --resume there runs only the configurations it does not
    list and ends with the summary of a sweep that never moved. What runs the jobs is not the point:
    here they run in this process (the sweep they are compared with ran on Ray)."""
    tmp, s, summary = swept
    from snn_arm.sweep import ray_tune

    monkeypatch.setattr(ray_tune, "Cluster", InProcess)
    first, second = s.configurations[0], s.configurations[1]
    here = tmp_path / "here"
    sweep._check_folder(s, here, resume=False)
    assert not sweep.Ledger(s, here).run(_CopyingCluster(tmp / "out", first.spec.runs + 1), s.configurations,
                                         None, None, False)
    partial = json.loads((here / "sweep.json").read_text())
    assert partial["status"] == "running" and [c["folder"] for c in partial["configurations"]] == [first.folder]
    assert partial["configurations"][0] == next(c for c in summary["configurations"] if c["folder"] == first.folder)
    assert leaderboard.progress(partial) == "1 of 3 grid configurations finished"

    there = tmp_path / "there"
    there.mkdir()
    shutil.copy(here / "sweep.json", there)
    again = sweep.run_sweep(s, there, resume=True, progress_bar=False)
    assert not (there / first.folder / "runs").exists()  # not run again
    assert len(list((there / second.folder).rglob("run_*.npz"))) == second.spec.runs

    def without_wall_time(c):
        return {**c, "per_run": {k: v for k, v in c.get("per_run", {}).items() if k != "wall_time"}}

    assert [without_wall_time(c) for c in again["configurations"]] == \
        [without_wall_time(c) for c in summary["configurations"]]
    assert again["methods"] == summary["methods"]
    assert json.loads((there / "sweep.json").read_text())["status"] == "finished"


def test_a_sweep_killed_twice_at_random_moments_resumes_to_the_files_of_an_uninterrupted_one(cluster, tmp_path,
                                                                                              monkeypatch):
    """SIGKILL (nothing can run at the kill) of the sweep's driver twice, each at a random moment
    after some job finished and a running one checkpointed, then --resume: no finished job lost or
    run again, the same arrays."""
    moments = random.Random(12)
    sweep_file = _files(tmp_path / "files", KILL_SPEC, KILL_SWEEP)
    out = tmp_path / "out"
    kept = {}
    for kill in range(2):
        before = len(_finished(out)) if out.exists() else 0
        cmd, proc = _start(sweep_file, out, cluster, *(["--resume"] if kill else []))
        _wait_for(lambda before=before: out.exists() and len(_finished(out)) > before)
        time.sleep(moments.uniform(0, 1.0))
        _wait_for(lambda proc=proc: any(out.rglob("*.ckpt")) or proc.poll() is not None)  # finished: said below
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        time.sleep(2.0)  # Ray ends the dead driver's jobs
        now = _finished(out)
        assert all(now.get(p) == stamp for p, stamp in kept.items()), "a finished job was lost or run again"
        kept = now
        assert len(kept) < 12, "the sweep finished before the kill; the test needs longer jobs"
    cmd, proc = _start(sweep_file, out, cluster, "--resume")
    # Meanwhile the sweep that was never interrupted, its jobs in this process (the same files as
    # on Ray: test_a_configuration_s_folder_holds_the_run_files_of_snn_arm_run).
    from snn_arm.sweep import ray_tune

    monkeypatch.setattr(ray_tune, "Cluster", InProcess)
    straight = tmp_path / "straight"
    s = sweep.load_sweep(sweep_file)
    sweep.run_sweep(s, straight, progress_bar=False)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert all(_finished(out)[p] == stamp for p, stamp in kept.items())
    statuses = [e["status"] for e in json.loads((out / "wall_time.json").read_text())["invocations"]]
    assert statuses == ["killed", "killed", "finished"]
    for c in s.configurations:
        assert_same_arrays(arrays(out / c.folder, c.spec), arrays(straight / c.folder, c.spec))
    summary = json.loads((out / "sweep.json").read_text())
    expected = json.loads((straight / "sweep.json").read_text())
    assert [c["per_run"]["final_distance"] for c in summary["configurations"]] == \
        [c["per_run"]["final_distance"] for c in expected["configurations"]]
