"""Faults tried on `snn-arm run`, end to end through the command line: what happens, what is lost.

    python benchmarks/reliability.py [--kills 6] [--out renders/reliability.json]

Every scenario runs the same small spec (2 methods x 2 runs of reach/binary, 3 links, long enough for six
kills on a fast machine) into a fresh folder, plants its fault, resumes until the command succeeds, and
compares every array of every run file with an uninterrupted run of the same spec. The table it prints
(and the JSON it writes, from which docs/results.md's table is generated) counts the faults, the runs lost
and the arrays that differ.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import pickle
import random
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

SPEC = """domain = "reach"
task = "binary"
runs = 2
episodes = 30000
seed = 3
[task_kwargs]
n_links = 3
[[methods]]
learner = "vf_global"
[[methods]]
learner = "cma_es"
"""
DIVERGING = SPEC.replace('learner = "vf_global"', 'learner = "vf_global"\nalpha = 0.3').replace("n_links = 3",
                                                                                              "n_links = 10")
ENV = {**os.environ, "SNN_ARM_CHECKPOINT_SECONDS": "0.5"}


def cli(spec: pathlib.Path, out: pathlib.Path, *extra, wait=True):
    cmd = [sys.executable, "-m", "snn_arm.cli", "run", str(spec), "--out", str(out), "--workers", "2", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True)
    if wait:
        stdout, stderr = proc.communicate()
        return proc.returncode, stderr
    return proc


def run_arrays(out: pathlib.Path) -> dict:
    found = {}
    for path in sorted(out.glob("runs/*/run_*.npz")):
        with np.load(path, allow_pickle=False) as z:
            found.update({(path.parent.name, path.name, k): z[k] for k in z.files if k != "wall_time"})
    return found


def compare(reference: dict, out: pathlib.Path) -> tuple[int, int, int]:
    """(run files lost, arrays that differ, arrays compared)."""
    got = run_arrays(out)
    lost = len({k[:2] for k in reference} - {k[:2] for k in got})
    differ = sum(1 for k, v in reference.items() if k not in got or not np.array_equal(v, got[k]))
    return lost, differ, len(reference)


def resume_until_done(spec, out) -> int:
    invocations = 0
    while True:
        invocations += 1
        code, _ = cli(spec, out, "--resume")
        if code == 0:
            return invocations


def kill(proc, how: str) -> None:
    if how == "SIGINT (Ctrl-C, every process)":
        os.killpg(proc.pid, signal.SIGINT)
    elif how == "SIGTERM (kill)":
        proc.send_signal(signal.SIGTERM)
    elif how == "SIGKILL of the main process":
        proc.send_signal(signal.SIGKILL)
    else:  # SIGKILL of one worker: the main process sees its pool break and ends the invocation
        workers = []
        while not workers and proc.poll() is None:  # its pool may still be starting
            workers = subprocess.run(["pgrep", "-f", "-P", str(proc.pid), "spawn_main"], capture_output=True,
                                     text=True).stdout.split()
            time.sleep(0.05)
        if workers:
            os.kill(int(workers[0]), signal.SIGKILL)


def scenario_kills(tmp, spec, reference, how, kills, rng) -> dict:
    out = tmp / f"kill_{HOWS.index(how)}"
    n = 0
    while n < kills:
        proc = cli(spec, out, *(["--resume"] if out.exists() else []), wait=False)
        time.sleep(rng.uniform(1.5, 6.0))
        if proc.poll() is not None:
            break  # finished before this kill
        kill(proc, how)
        proc.communicate()
        n += 1
    resume_until_done(spec, out)
    lost, differ, total = compare(reference, out)
    return {"fault": f"{how} at random moments, then --resume", "tried": n, "lost": lost, "differ": differ,
            "arrays": total, "outcome": f"{n} kills; every run finished on resume"}


def scenario_damage(tmp, spec, reference, kind) -> dict:
    out = tmp / f"damage_{kind}"
    shutil_copy(tmp / "straight", out)
    path = out / "runs" / "cma_es" / "run_1.npz"
    ckpt = path.with_suffix(".ckpt")
    marker = tmp / f"code_ran_{kind}"
    if kind == "truncated run file":
        path.write_bytes(path.read_bytes()[:200])
    elif kind == "garbage run file":
        path.write_bytes(b"garbage")
    elif kind == "pickled checkpoint that runs code":
        path.unlink()
        ckpt.write_bytes(pickle.dumps(_Planted(marker)))
    elif kind == "truncated checkpoint":
        path.unlink()
        ckpt.write_bytes(b"PK\x03\x04 truncated")
    code, stderr = cli(spec, out, "--resume")
    lost, differ, total = compare(reference, out)
    ran = marker.exists()
    said = "set aside damaged" in stderr
    return {"fault": kind, "tried": 1, "lost": lost, "differ": differ, "arrays": total,
            "outcome": ("code ran!" if ran else "no code ran; ") * (kind.startswith("pickled"))
            + ("set aside (renamed), named in one line, recomputed" if said and code == 0 else f"exit {code}")}


class _Planted:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def shutil_copy(src, dst):
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))


def scenario_two_at_once(tmp, spec) -> dict:
    out = tmp / "two"
    first = cli(spec, out, wait=False)
    while not (out / ".lock").exists() or not (out / ".lock").read_text():
        time.sleep(0.01)
    code, stderr = cli(spec, out, "--seed", "4")
    first_code = first.wait()
    stored = json.loads((out / "spec.json").read_text())["seed"]
    summary = json.loads((out / "results.json").read_text())["spec"]["seed"]
    ok = code != 0 and "is in use by pid" in stderr and first_code == 0 and stored == summary == 3
    return {"fault": "a second invocation into the same --out", "tried": 1, "lost": 0, "differ": 0, "arrays": 0,
            "outcome": "refused in one line naming the running process; the folder holds one seed"
            if ok else f"FAILED: {stderr.strip()}"}


def scenario_diverging(tmp) -> dict:
    spec = tmp / "diverging.toml"
    spec.write_text(DIVERGING)
    out = tmp / "diverging"
    code, stderr = cli(spec, out)
    n = stderr.count("diverged at episode")
    ok = code != 0 and n == 2 and not (out / "results.json").exists()
    return {"fault": "a diverging learner (VF global, alpha 0.3)", "tried": 1, "lost": 0, "differ": 0, "arrays": 0,
            "outcome": f"exit {code}; {n} runs stopped by name (method, run, episode, alpha); no summary"
            if ok else f"FAILED: exit {code}: {stderr.strip()[-300:]}"}


HOWS = ("SIGINT (Ctrl-C, every process)", "SIGTERM (kill)", "SIGKILL of the main process",
        "SIGKILL of one worker")
DAMAGES = ("truncated run file", "garbage run file", "truncated checkpoint", "pickled checkpoint that runs code")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=6, help="kills per signal (default 6)")
    parser.add_argument("--out", default="renders/reliability.json", help="where the JSON table goes")
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill times")
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        spec = tmp / "spec.toml"
        spec.write_text(SPEC)
        assert cli(spec, tmp / "straight")[0] == 0
        reference = run_arrays(tmp / "straight")
        rows = [scenario_kills(tmp, spec, reference, how, args.kills, rng) for how in HOWS]
        rows += [scenario_damage(tmp, spec, reference, kind) for kind in DAMAGES]
        rows += [scenario_two_at_once(tmp, spec), scenario_diverging(tmp)]
    print("| fault | tried | what happens | runs lost | arrays differing |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['fault']} | {r['tried']} | {r['outcome']} | {r['lost']} | {r['differ']} of {r['arrays']} |")
    path = pathlib.Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"spec": SPEC, "kills_per_signal": args.kills, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
