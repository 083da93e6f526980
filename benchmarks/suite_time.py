"""The README's test command in a fresh clone of this commit, timed: what a newcomer waits for.

    python benchmarks/suite_time.py [--out renders/suite_time.json] [--sittings 3]

Clones HEAD into a temporary folder and runs there the README's test command as the README gives it
(a fresh virtual environment, ``pip install ".[test]"``, ``python -m pytest``; pytest with
``--durations=0`` added, which only reports), timing each step's wall clock and CPU time (of its
processes, once they ended: Ray's daemons, which outlive the tests' own processes, are not counted).
Written as the speed table reads it: the steps' seconds, pytest's last line, the load average before and
after, and the test modules that took longest (pytest's durations summed per module: seconds of a worker,
so they add up to about the cores times the wall time). Needs an idle machine: other work on the cores
lengthens it. The same commit's time varies between sittings on a shared machine (its cores' speed does), so
it is taken ``--sittings`` times in a row, each in a clone and virtual environment of its own: the record is
the median sitting's, with every sitting's steps under ``sittings``.
"""

from __future__ import annotations

import argparse
import collections
import os
import pathlib
import re
import resource
import subprocess
import tempfile
import time

from snn_arm import files

ROOT = pathlib.Path(__file__).resolve().parent.parent
TOP_MODULES = 10


def readme_test_command(root: pathlib.Path = ROOT) -> list[str]:
    """The README's test command (its second ``sh`` block, the one CI runs), split at ``&&`` into its steps."""
    blocks = re.findall(r"```sh\n(.*?)\n```", (root / "README.md").read_text(), re.S)
    if len(blocks) < 2 or "pytest" not in blocks[1]:
        raise ValueError("README.md's second sh block is not its test command (a line ending in pytest)")
    return [step.strip() for step in blocks[1].split("&&")]


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(command: str, cwd: pathlib.Path) -> tuple[dict, str]:
    start, cpu = time.perf_counter(), _cpu()
    done = subprocess.run(command, shell=True, cwd=cwd, capture_output=True, text=True)
    if done.returncode not in (0, 1):  # 1: tests failed, recorded below; anything else: it did not run
        raise RuntimeError(f"{command!r} exited {done.returncode}: {done.stderr[-2000:]}")
    return {"command": command, "seconds": time.perf_counter() - start, "cpu_seconds": _cpu() - cpu,
            "exit_code": done.returncode}, done.stdout


def slowest_modules(pytest_output: str, n: int = TOP_MODULES) -> dict[str, float]:
    """pytest's ``--durations`` lines summed per test module, the ``n`` longest, longest first."""
    per_module = collections.Counter()
    for seconds, path in re.findall(r"^([0-9.]+)s (?:call|setup|teardown)\s+(tests/[^:]+)::", pytest_output, re.M):
        per_module[path] += float(seconds)
    return {path: round(seconds, 1) for path, seconds in per_module.most_common(n)}


def sitting(steps: list[str]) -> dict:
    """The test command's steps run once in a fresh clone of HEAD: each step timed, pytest's last line and its
    slowest modules."""
    load = list(os.getloadavg())
    with tempfile.TemporaryDirectory() as tmp:
        clone = pathlib.Path(tmp) / "snn-arm"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        timed, output = [], ""
        for k, step in enumerate(steps):
            row, output = _timed(step + (" --durations=0" if k == len(steps) - 1 else ""), clone)
            timed.append(row)
    return {"loadavg_before": load, "steps": timed, "seconds": sum(row["seconds"] for row in timed),
            "tests_seconds": timed[-1]["seconds"],
            "pytest_summary": output.strip().splitlines()[-1] if output.strip() else "",
            "slowest_modules": slowest_modules(output), "loadavg_after": list(os.getloadavg())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "renders/suite_time.json")
    parser.add_argument("--sittings", type=int, default=3, help="times in a row; the median is recorded (default 3)")
    args = parser.parse_args(argv)
    if args.sittings < 1:
        parser.error(f"--sittings must be at least 1, got {args.sittings}")
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], check=True,
                            capture_output=True, text=True).stdout.strip()
    steps = readme_test_command()
    sittings = []
    for k in range(args.sittings):
        sittings.append(sitting(steps))
        print(f"sitting {k + 1}: {sittings[-1]['seconds']:.0f} s ({sittings[-1]['pytest_summary']})")
    median = sorted(sittings, key=lambda s: s["seconds"])[(len(sittings) - 1) // 2]
    result = {"commit": commit, "cores": os.cpu_count(), **median,
              "sittings": [{k: s[k] for k in ("seconds", "tests_seconds", "steps", "loadavg_before")}
                           for s in sittings]}
    files.write_json(args.out, result, indent=1)
    print(f"{args.out}: the README's test command took {result['seconds']:.0f} s (the median of {len(sittings)} "
          f"sittings), its tests {result['tests_seconds']:.0f} s ({result['pytest_summary']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
