"""A run or sweep folder received from someone else, its files planted: symlinks leading out, FIFOs and
devices where files belong, arrays declaring more than their spec can hold, and the faults of a full disk.
Each case ends in one line naming the file before any work, writes nothing outside the folder, neither
hangs nor fills the memory, and loses nothing finished."""

import contextlib
import errno
import os
import re
import shutil
import threading
import tracemalloc
import zipfile

import numpy as np
import pytest
from runs import NEEDS_RAY, arrays, assert_same_arrays

from snn_arm import cli, files, results, runner
from snn_arm import spec as spec_lib

TOML = """domain = "reach"
task = "constant"
runs = 2
episodes = 40
seed = 1
[task_kwargs]
n_links = 3
[[methods]]
name = "VF global"
learner = "vf_global"
[[methods]]
name = "CMA-ES"
learner = "cma_es"
beta = 1.0
"""
SWEEP = """spec = "tiny.toml"
runs = 1
[grid]
"VF global.alpha" = [0.02]
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run folder of the tiny spec (and the spec file): every test gets its own copy."""
    root = tmp_path_factory.mktemp("finished")
    (root / "tiny.toml").write_text(TOML)
    assert cli.main(["run", str(root / "tiny.toml"), "--out", str(root / "out"), "--workers", "1"]) == 0
    return root


@pytest.fixture
def received(finished, tmp_path):
    shutil.copytree(finished / "out", tmp_path / "received", symlinks=True)
    (tmp_path / "tiny.toml").write_text(TOML)
    return tmp_path / "received"


def _spec(tmp_path):
    return spec_lib.load_spec(tmp_path / "tiny.toml")


def _cli(*args) -> int:
    return cli.main([str(a) for a in args])


def _lines(capsys) -> list[str]:
    """What the command said on stderr, its progress bars ("tiny:  75%|###   | 120/160 [...]") left out."""
    said = re.sub(r"[^\r\n]*?\d+%\|[^\]]*\]", "", capsys.readouterr().err)
    return [line for line in re.split(r"[\r\n]", said) if line.strip()]


def _resume(tmp_path, out):
    return _cli("run", tmp_path / "tiny.toml", "--out", out, "--workers", "1", "--resume")


@contextlib.contextmanager
def _watched(fifo, seconds=10.0):
    """Fails the test when something waits on ``fifo`` longer than ``seconds``, instead of hanging the tests
    for good: a watchdog then keeps opening it for writing, so that a reader stuck in open() reads an empty file."""
    done, waited = threading.Event(), []

    def watch():
        while not done.wait(0.1 if waited else seconds):
            waited.append(True)
            with contextlib.suppress(OSError):  # no reader at this moment
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    watchdog = threading.Thread(target=watch, daemon=True)
    watchdog.start()
    try:
        yield
    finally:
        done.set()
        watchdog.join()
    assert not waited, f"reading {fifo} waited for a writer"


# --- symlinks out of the folder --------------------------------------------------------

@pytest.mark.parametrize("kind", ["symlink", "hard link", "FIFO"])
def test_a_lock_file_that_is_not_a_plain_file_is_refused_and_left_alone(received, tmp_path, capsys, kind):
    """`run` (here a refused one: the folder holds results and --resume is not given) overwrote what a
    planted .lock led to with its own text."""
    victim, lock = tmp_path / "precious.txt", received / ".lock"
    victim.write_text("precious\n")
    lock.unlink()
    {"symlink": lambda: lock.symlink_to(victim), "hard link": lambda: os.link(victim, lock),
     "FIFO": lambda: os.mkfifo(lock)}[kind]()
    summary = (received / "results.json").read_bytes()
    assert _cli("run", tmp_path / "tiny.toml", "--out", received, "--workers", "1") == 2
    assert victim.read_text() == "precious\n" and (received / "results.json").read_bytes() == summary
    lines = _lines(capsys)
    assert len(lines) == 1 and str(lock) in lines[0] and kind in lines[0], lines


def test_a_symlinked_lock_of_a_sweep_is_refused_on_resume(tmp_path, capsys):
    pytest.importorskip("ray", reason=NEEDS_RAY)
    (tmp_path / "tiny.toml").write_text(TOML)
    (tmp_path / "s.toml").write_text(SWEEP)
    victim, out = tmp_path / "precious.txt", tmp_path / "out"
    victim.write_text("precious\n")
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    assert _cli("sweep", tmp_path / "s.toml", "--out", out, "--resume") == 2
    lines = _lines(capsys)
    assert len(lines) == 1 and str(out / ".lock") in lines[0] and "symlink" in lines[0], lines
    assert victim.read_text() == "precious\n" and not (out / "sweep.json").exists()


def test_figures_leading_out_of_the_folder_are_refused(received, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (received / "figures").symlink_to(elsewhere)
    assert _cli("plot", received) == 2
    lines = _lines(capsys)
    assert len(lines) == 1 and f"{received / 'figures'} leads outside {received}" in lines[0], lines
    assert not list(elsewhere.iterdir())


@pytest.mark.parametrize("stage", ["grid", "confirm"])
def test_a_sweep_stage_s_folder_leading_out_of_the_sweep_is_refused(tmp_path, capsys, stage):
    """grid/ or confirm/ a symlink out of the sweep folder: each configuration's folder passed its own
    check (its runs/ stay inside it) and spec.json and the run files went outside. The grid stage is
    made finished beforehand, so that the confirmation stage is reached without Ray running a job."""
    pytest.importorskip("ray", reason=NEEDS_RAY)
    from snn_arm import sweep

    (tmp_path / "tiny.toml").write_text(TOML)
    (tmp_path / "s.toml").write_text(SWEEP + "[confirm]\nseed = 7\nruns = 1\n")
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    elsewhere.mkdir()
    if stage == "confirm":
        for c in sweep.load_sweep(tmp_path / "s.toml").configurations:
            runner.run_spec(c.spec, out / c.folder, workers=1, progress_bar=False)
    else:
        out.mkdir()
    (out / stage).symlink_to(elsewhere)
    assert _cli("sweep", tmp_path / "s.toml", "--out", out, "--resume") == 2
    lines = _lines(capsys)
    assert len(lines) == 1 and f"leads outside {out}" in lines[0] and f"{out / stage}/" in lines[0], lines
    assert not list(elsewhere.iterdir())


# --- FIFOs and devices where files belong ------------------------------------------------

def _unfinished(out, spec, method=0, run=0):
    """Makes run ``run`` of ``method`` unfinished (its run file gone), so that a checkpoint is looked at."""
    path = results.run_path(out, spec.methods[method], run)
    path.unlink()
    (out / "results.json").unlink()
    return path.with_suffix(".ckpt")


@pytest.mark.parametrize("name", ["wall_time.json", "runs/vf_global/run_0.npz", "runs/cma_es/run_1.ckpt"])
def test_a_fifo_where_a_file_belongs_is_set_aside_on_resume(finished, received, tmp_path, capsys, name):
    """A FIFO as wall_time.json, a run file or a checkpoint hung `run --resume` for good (opening it
    waits for a writer). It is set aside like any damaged file, and what it stood for is recomputed."""
    spec = _spec(tmp_path)
    if name.endswith(".ckpt"):
        _unfinished(received, spec, method=1, run=1)
    fifo = received / name
    fifo.unlink(missing_ok=True)
    os.mkfifo(fifo)
    with _watched(fifo):
        assert _resume(tmp_path, received) == 0
    lines = _lines(capsys)
    assert lines[0].startswith(f"set aside damaged {fifo} (") and "a FIFO, not a regular file" in lines[0], lines
    assert not fifo.is_fifo() and len(list(fifo.parent.glob(f"{fifo.name}.damaged-*"))) == 1
    assert_same_arrays(arrays(finished / "out", spec), arrays(received, spec))


@pytest.mark.parametrize("name, target, command", [
    ("runs/vf_global/run_0.npz", "FIFO", "plot"),
    ("spec.json", "/dev/zero", "resume"),
    ("results.json", "/dev/zero", "plot"),
    ("spec.json", "FIFO", "resume")])
def test_a_fifo_or_device_where_a_file_belongs_is_named_in_one_line(received, tmp_path, capsys, name, target,
                                                                    command):
    """`plot` hung on a FIFO run file; spec.json -> /dev/zero read until MemoryError."""
    path = received / name
    path.unlink()
    os.mkfifo(path) if target == "FIFO" else path.symlink_to(target)
    with _watched(path) if target == "FIFO" else contextlib.nullcontext():
        assert (_resume(tmp_path, received) if command == "resume" else _cli("plot", received)) == 2
    lines = _lines(capsys)
    what = "a FIFO" if target == "FIFO" else "a device"
    assert len(lines) == 1 and f"{path} is not a readable" in lines[0] and what in lines[0], lines


@pytest.mark.parametrize("command, what", [("run", "spec file"), ("sweep", "sweep file")])
def test_a_fifo_or_device_given_as_a_spec_or_sweep_file_is_named_in_one_line(tmp_path, capsys, command, what):
    """`run` and `sweep` read their TOML with read_text: a FIFO hung them, /dev/zero filled the memory."""
    fifo = tmp_path / "mine.toml"
    os.mkfifo(fifo)
    with _watched(fifo):
        assert _cli(command, fifo, "--out", tmp_path / "out") == 2
    device = tmp_path / "zero.toml"
    device.symlink_to("/dev/zero")
    assert _cli(command, device, "--out", tmp_path / "out") == 2
    lines = _lines(capsys)
    assert len(lines) == 2 and f"{fifo} is not a readable {what} (a FIFO" in lines[0], lines
    assert f"{device} is not a readable {what} (a device" in lines[1], lines
    assert not (tmp_path / "out").exists()


def test_bench_names_a_fifo_among_a_reproduction_s_results(tmp_path):
    from snn_arm import bench

    fifo = tmp_path / "tiny" / "results.json"
    fifo.parent.mkdir()
    os.mkfifo(fifo)
    with _watched(fifo), pytest.raises(ValueError, match=f"{fifo} is not a readable results file .a FIFO"):
        bench._reproduction_time(tmp_path)


# --- arrays declaring more than their spec holds -----------------------------------------

def _plant(path, shape, zeros=0, name="return", others=True):
    """Rewrites the npz ``path`` with array ``name`` declaring ``shape`` (float64) in its npy header,
    followed by ``zeros`` bytes of zeros (compressed: a few kB per MB); its other arrays as they were."""
    kept = {}
    if others and path.exists():
        with np.load(path) as z:
            kept = {k: z[k] for k in z.files if k != name}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for key, value in kept.items():
            with archive.open(f"{key}.npy", "w") as member:
                np.lib.format.write_array(member, value, allow_pickle=False)
        with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": shape})
            for _ in range(zeros // 2**20):
                member.write(bytes(2**20))


def test_compressed_zeros_are_refused_from_their_header_before_they_fill_the_memory(finished, received, tmp_path,
                                                                                    capsys):
    """A run file of 200 kB whose `return` declares (and holds) 200 MB of zeros: read as 200 MB before
    its shape was checked. Now its header alone refuses it: named by plot, set aside by --resume."""
    spec = _spec(tmp_path)
    path = results.run_path(received, spec.methods[0], 1)
    _plant(path, (25_000_000,), zeros=200 * 2**20)
    assert path.stat().st_size < 2**20
    assert _cli("plot", received) == 2
    lines = _lines(capsys)
    assert len(lines) == 1 and f"{path} is not a readable" in lines[0], lines
    tracemalloc.start()
    try:
        runner.prepare(spec, received, resume=True)  # where --resume reads every run file
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20, f"{peak / 2**20:.0f} MiB to read the folder"
    assert f"set aside damaged {path}" in _lines(capsys)[0]
    assert _resume(tmp_path, received) == 0
    assert_same_arrays(arrays(finished / "out", spec), arrays(received, spec))


@pytest.mark.parametrize("which", ["run file", "checkpoint"])
def test_a_header_declaring_an_impossible_shape_is_set_aside_not_a_memory_error(finished, received, tmp_path, capsys,
                                                                               which):
    """A header declaring shape (10**13,): a MemoryError traceback, on every --resume again."""
    spec = _spec(tmp_path)
    if which == "run file":
        path = results.run_path(received, spec.methods[1], 0)
        _plant(path, (10**13,))
        assert _cli("plot", received) == 2
        lines = _lines(capsys)
        assert len(lines) == 1 and f"{path} is not a readable" in lines[0], lines
    else:
        path = _unfinished(received, spec, method=1, run=0)
        _plant(path, (10**13,), name="episode", others=False)
    assert _resume(tmp_path, received) == 0
    assert f"set aside damaged {path}" in _lines(capsys)[0]
    assert_same_arrays(arrays(finished / "out", spec), arrays(received, spec))


# --- JSON too big or too deep ------------------------------------------------------------

@pytest.mark.parametrize("text", ["[" * 100_000, "{}" + " " * (40 * 2**20)], ids=["deep", "40 MB"])
def test_a_json_file_too_deep_or_too_big_is_named_in_one_line(received, tmp_path, capsys, text):
    (received / "spec.json").write_text(text)
    assert _resume(tmp_path, received) == 2
    lines = _lines(capsys)
    assert len(lines) == 1 and f"{received / 'spec.json'} is not a readable spec file" in lines[0], lines


# --- a full disk, a killed writer ----------------------------------------------------------

def _disk_full(f):
    f.write(b"half of it")
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_failed_write_names_its_file_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "results.json"
    path.write_text("kept")
    with pytest.raises(OSError, match=rf"cannot write {path}: No space left on device"):
        files.atomic_write(path, _disk_full)
    assert path.read_text() == "kept" and sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_a_planted_temporary_file_is_not_written_through(tmp_path):
    """The temporary file's name is known (the pid): a symlink planted there was followed."""
    victim, path = tmp_path / "precious.txt", tmp_path / "out" / "spec.json"
    victim.write_text("precious\n")
    path.parent.mkdir()
    path.with_name(f".spec.json.{os.getpid()}.tmp").symlink_to(victim)
    files.write_json(path, {"a": 1})
    assert victim.read_text() == "precious\n" and path.read_text() == '{"a": 1}' and not path.is_symlink()
    assert sorted(p.name for p in path.parent.iterdir()) == ["spec.json"]


def test_a_full_disk_ends_in_one_line_naming_the_file_and_resume_finishes(finished, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    (tmp_path / "tiny.toml").write_text(TOML)
    with monkeypatch.context() as patch:
        patch.setattr(np, "savez_compressed", lambda f, **arrays: _disk_full(f))  # the run files' writer
        assert _cli("run", tmp_path / "tiny.toml", "--out", out, "--workers", "1") == 2
    lines = _lines(capsys)
    first = results.run_path(out, _spec(tmp_path).methods[0], 0)
    assert lines == [f"snn-arm run: error: cannot write {first}: No space left on device"], lines
    assert not list(out.rglob("*.tmp"))
    assert _resume(tmp_path, out) == 0
    assert_same_arrays(arrays(finished / "out", _spec(tmp_path)), arrays(out, _spec(tmp_path)))


def test_temporary_files_left_by_a_killed_writer_are_removed_on_resume(finished, received, tmp_path):
    """A process killed while writing leaves its temporary files, taking the disk space; the next
    invocation holding the folder's lock removes them (nothing else writes there)."""
    spec = _spec(tmp_path)
    left = [received / ".results.json.4242.tmp", received / "runs" / "cma_es" / ".run_1.npz.4242.tmp",
            received / "runs" / "vf_global" / ".run_0.ckpt.4242.tmp"]
    for path in left:
        path.write_bytes(b"half")
    _unfinished(received, spec, method=0, run=0)
    assert _resume(tmp_path, received) == 0
    assert not any(path.exists() for path in left)
    assert_same_arrays(arrays(finished / "out", spec), arrays(received, spec))
