"""What the deep-RL baselines' extra costs to install, measured in fresh virtual environments.

    python benchmarks/install_cost.py [--out renders/install_cost.json]

Fresh venvs from this checkout: an empty one (pip and setuptools alone); ``pip install .`` (the
README's main command); ``pip install rliable`` alone (the leaderboard's statistics and what they
bring); ``pip install torch==<cpu build> '.[baselines]'`` (PyTorch's CPU build first, as .ci/run
does); and with ``--cuda``, ``pip install '.[baselines]'`` as PyPI serves it (its default torch
wheel bundles CUDA). Each row: the venv's size on disk (MiB), its size beyond the empty venv, and
the install's wall time (s), which depends on the network and pip's cache: compare rows of one sitting.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
CPU_TORCH = "torch==2.13.0"  # PyTorch's CPU build on this kind of machine's disk (.ci/run installs the same)


def _size_mib(path: pathlib.Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink()) / 2**20


def measure(packages: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        venv = pathlib.Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        start = time.perf_counter()
        if packages:
            subprocess.run([str(venv / "bin" / "pip"), "install", "-q", *packages], check=True, cwd=ROOT,
                           stderr=subprocess.DEVNULL)
        seconds = time.perf_counter() - start
        torch = subprocess.run([str(venv / "bin" / "python"), "-c", "import torch; print(torch.__version__)"],
                               capture_output=True, text=True)
        return {"packages": packages, "venv_mib": round(_size_mib(venv), 1), "seconds": round(seconds, 1),
                "torch": torch.stdout.strip() or None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "renders" / "install_cost.json"))
    parser.add_argument("--cuda", action="store_true", help="also measure PyPI's default (CUDA) torch")
    args = parser.parse_args(argv)
    rows = {"empty": measure([]), "main": measure(["."]), "rliable": measure(["rliable"]),
            "baselines_cpu_torch": measure([CPU_TORCH, ".[baselines]"])}
    if args.cuda:
        rows["baselines_pypi_torch"] = measure([".[baselines]"])
    for row in rows.values():
        row["beyond_empty_mib"] = round(row["venv_mib"] - rows["empty"]["venv_mib"], 1)
    for name in ("baselines_cpu_torch", "baselines_pypi_torch"):
        if name in rows:  # what the extra adds to the main install
            rows[name]["beyond_main_mib"] = round(rows[name]["venv_mib"] - rows["main"]["venv_mib"], 1)
    pathlib.Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
