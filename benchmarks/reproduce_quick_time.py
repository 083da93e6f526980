"""`snn-arm reproduce --quick` at this commit against the speed target's baseline commit, in one sitting.

    python benchmarks/reproduce_quick_time.py [--repeats 1] [--out renders/reproduce_quick_time.json]

Both commits' code is checked out into temporary git worktrees and run with this environment's Python and
packages (the worktree first on ``PYTHONPATH``, so its ``snn_arm`` is the one imported), one after the other
in turns (baseline, this, baseline, ... for ``--repeats`` rounds), each into a fresh results folder; a
round's wall time is the whole command's. The best of each is written as the README's speed table reads it:
``{"baseline": {"commit", "seconds"}, "this": {"commit", "seconds"}, ...}``. Needs a clean enough machine:
other work on the cores lengthens both, not necessarily alike (the load average before is recorded).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

from snn_arm import bench, files

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _git(*args) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout.strip()


def _env(tree: pathlib.Path) -> dict:
    """The environment that runs ``tree``'s code, checked to import ``tree``'s snn_arm."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    check = subprocess.run([sys.executable, "-c", "import snn_arm; print(snn_arm.__file__)"], env=env, cwd=tree,
                           capture_output=True, text=True, check=True).stdout.strip()
    if not check.startswith(str(tree)):
        raise RuntimeError(f"{tree}'s snn_arm is not the one imported ({check})")
    return env


def _timed(tree: pathlib.Path, env: dict, out: pathlib.Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "snn_arm.cli", "reproduce", "--quick", "--out", str(out)], env=env,
                   cwd=tree, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="rounds of both, in turns (the best of each is kept)")
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "renders/reproduce_quick_time.json")
    args = parser.parse_args(argv)
    commits = {"baseline": _git("rev-parse", "--short", bench.REPRODUCE_QUICK_BASELINE),
               "this": _git("rev-parse", "--short", "HEAD")}
    load = list(os.getloadavg())
    seconds = {name: [] for name in commits}
    with tempfile.TemporaryDirectory() as tmp:
        trees, envs = {}, {}
        try:
            for name, commit in commits.items():
                _git("worktree", "add", "--detach", str(pathlib.Path(tmp) / name), commit)
                trees[name] = pathlib.Path(tmp) / name
                envs[name] = _env(trees[name])
            for round_ in range(args.repeats):
                for name in commits:
                    s = _timed(trees[name], envs[name], pathlib.Path(tmp) / f"out-{name}-{round_}")
                    seconds[name].append(s)
                    print(f"{name} ({commits[name]}): {s:.1f} s", flush=True)
        finally:
            for tree in trees.values():
                _git("worktree", "remove", "--force", str(tree))
    record = {name: {"commit": commits[name], "seconds": min(seconds[name]), "all_seconds": seconds[name]}
              for name in commits}
    record.update(cores=os.cpu_count(), loadavg_before=load)
    files.write_json(args.out, record, indent=1)
    print(f"speed-up {record['baseline']['seconds'] / record['this']['seconds']:.2f}x; written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
