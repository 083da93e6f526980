"""Plants small plausible bugs in snn_arm/, one at a time, and counts those the test suite catches.

    python benchmarks/mutants.py [--only NAME ...] [--out renders/mutants.json]

A mutant is one textual change (each must match exactly once: the list is checked against the
code before anything runs). For each, the suite runs with ``-x`` on a copy of the repository;
a mutant is caught when pytest fails. The output lists the survivors: each is a property no test
pins down yet.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The test that keeps the list below matching the code: any planted bug makes it fail, so it is left out
# of the suite runs here (it is about this file, not about the property a mutant breaks).
LIST_TEST = "tests/test_bench.py::test_every_planted_bug_of_the_mutation_benchmark_still_matches_the_code"

# (name, file, original text, planted bug)
MUTANTS = [
    ("softmax without the max shift", "snn_arm/network.py",
     "z = u - u.max(axis=-1, keepdims=True)", "z = u.copy()"),
    ("ties always to the first neuron", "snn_arm/network.py",
     "return np.where(top, rng.random(u.shape), -1.0).argmax(axis=1)", "return u.argmax(axis=1)"),
    ("epsilon-greedy never explores", "snn_arm/network.py",
     "explore = rng.random(u.shape[0]) < epsilon", "explore = rng.random(u.shape[0]) < 0.0"),
    ("REINFORCE rho - a", "snn_arm/learners/hebbian.py",
     "theta[s] += alpha * a_minus_rho * R", "theta[s] -= alpha * a_minus_rho * R"),
    ("VF local R + u", "snn_arm/learners/hebbian.py",
     "theta[s[:, None], a] += alpha * (R - u.reshape(-1)[a])\n",
     "theta[s[:, None], a] += alpha * (R + u.reshape(-1)[a])\n"),
    ("VF global mean of winners", "snn_arm/learners/hebbian.py",
     "theta[s[:, None], a] += alpha * (R - u.reshape(-1)[a].sum())",
     "theta[s[:, None], a] += alpha * (R - u.reshape(-1)[a].mean())"),
    ("CMA-ES maximises -return", "snn_arm/learners/cma_es.py",
     "self._fitness.append(-self._return)", "self._fitness.append(self._return)"),
    ("CMA-ES reports its candidate", "snn_arm/learners/cma_es.py",
     "        weights[self._free] = self.es.mean\n        return weights", "        return self.network.theta"),
    ("reach angle sign", "snn_arm/suite/reach.py",
     "TARGET_ANGLES = np.array([np.pi / 2, np.pi, -np.pi / 2, 0.0])",
     "TARGET_ANGLES = np.array([-np.pi / 2, np.pi, np.pi / 2, 0.0])"),
    ("reach hit radius", "snn_arm/suite/reach.py", "HIT_RADIUS = 0.5", "HIT_RADIUS = 1.5"),
    ("XOR target by OR", "snn_arm/suite/reach.py",
     '"complex_xor": lambda bits: int(bits[0] ^ bits[1]),', '"complex_xor": lambda bits: int(bits[0] | bits[1]),'),
    ("reach target sides swapped", "snn_arm/suite/reach.py",
     "return np.array([[self._reach, 0.0], [-self._reach, 0.0]])",
     "return np.array([[-self._reach, 0.0], [self._reach, 0.0]])"),
    ("navigate step twice as big", "snn_arm/suite/navigate.py", "DELTA_Q = np.pi / 50", "DELTA_Q = np.pi / 25"),
    ("navigate wall reward -1", "snn_arm/suite/navigate.py", "WALL_REWARD = -10.0", "WALL_REWARD = -1.0"),
    ("navigate reward sign", "snn_arm/suite/navigate.py",
     "reward = float(previous - distance)", "reward = float(distance - previous)"),
    ("navigate cut-off one late", "snn_arm/suite/navigate.py",
     "return 1.0 if self._steps >= self.max_steps else None", "return 1.0 if self._steps > self.max_steps else None"),
    ("navigate keeps the wall flag", "snn_arm/suite/navigate.py",
     "self._reward, self._done, self.hit_wall = 0.0, False, False", "self._reward, self._done = 0.0, False"),
    ("navigate target wind-up", "snn_arm/suite/navigate.py",
     "        np.minimum(self._targets, self._high, out=self._targets)\n"
     "        np.maximum(self._targets, self._low, out=self._targets)\n"
     "        physics.set_control(self._targets)",
     "        physics.set_control(np.clip(self._targets, self._low, self._high))"),
    ("BFS 8-connected", "snn_arm/grid.py",
     "for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):",
     "for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1), (r - 1, c - 1), (r + 1, c + 1)):"),
    ("grid rows upside down", "snn_arm/grid.py",
     "return np.array([(col - self.base[1]) * self.cell_size, (self.base[0] - row) * self.cell_size])",
     "return np.array([(col - self.base[1]) * self.cell_size, (row - self.base[0]) * self.cell_size])"),
    ("servo gain halved", "snn_arm/model.py", "KP = ARMATURE * OMEGA ** 2", "KP = ARMATURE * OMEGA ** 2 / 2"),
    ("every run the same seeds", "snn_arm/spec.py",
     "np.random.SeedSequence([spec.seed, run, *keys])", "np.random.SeedSequence([spec.seed, 0, *keys])"),
    ("learner seed without the method", "snn_arm/spec.py",
     '"learner": _seed(spec, run, 2, zlib.crc32(method.name.encode()))', '"learner": _seed(spec, run, 2)'),
    ("greedy evaluation samples", "snn_arm/learners/__init__.py",
     "return learner.network.policy(learner.weights, rng)",
     "return learner.network.policy(learner.weights, rng, beta=1.0)"),
    ("snapshot one episode late", "snn_arm/runner.py",
     "if n in results.SNAPSHOT_EPISODES or n == spec.episodes:",
     "if n - 1 in results.SNAPSHOT_EPISODES or n == spec.episodes:"),
    ("resume forgets the task's states", "snn_arm/runner.py",
     '            checkpoint.set_random_state(self.task_random, data["env_random"])\n', ""),
    ("last 5 % over every episode", "snn_arm/results.py",
     'per_run = {k: np.array([r[k][-tail:].mean() for r in runs])',
     'per_run = {k: np.array([r[k].mean() for r in runs])'),
    ("first greedy hit at half the hits", "snn_arm/results.py",
     'hits = np.nonzero(r["eval_hit_rate"] >= 1.0)[0]', 'hits = np.nonzero(r["eval_hit_rate"] >= 0.5)[0]'),
    ("claim 1 ignores the hit rate", "snn_arm/report/thesis.py",
     "parts = [order[0] == \"vf_global\", hit >= HIT_CONSTANTLY,", "parts = [order[0] == \"vf_global\", True,"),
    ("Wilson z of 90 %", "snn_arm/stats.py",
     "z = statistics.NormalDist().inv_cdf(1 - (1 - level) / 2)",
     "z = statistics.NormalDist().inv_cdf(1 - (1 - level))"),
]


def check(mutants) -> None:
    for name, path, old, _ in mutants:
        count = (ROOT / path).read_text().count(old)
        if count != 1:
            raise SystemExit(f"mutant {name!r}: its text occurs {count} times in {path}; update the list")


def run_one(name, path, old, new, timeout) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        copy = pathlib.Path(tmp) / "repo"
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".git", ".venv", "results", "renders",
                                                                  "__pycache__", ".pytest_cache"))
        shutil.copytree(ROOT / "renders", copy / "renders", ignore=shutil.ignore_patterns("runs"))
        target = copy / path
        target.write_text(target.read_text().replace(old, new))
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                               "--deselect", LIST_TEST], cwd=copy,
                              capture_output=True, text=True, timeout=timeout,
                              env={"PYTHONPATH": str(copy), "PATH": "/usr/bin:/bin",
                                   "MUJOCO_GL": "egl", "HOME": tmp})
        failed = [line.split(" ")[1] for line in done.stdout.splitlines() if line.startswith("FAILED ")]
        return {"mutant": name, "file": path, "caught": done.returncode != 0,
                "by": failed[0] if failed else None, "seconds": round(time.perf_counter() - started, 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", help="names of mutants to run (default: all)")
    parser.add_argument("--out", default="renders/mutants.json")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per suite run")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m[0] in args.only]
    check(chosen)
    rows = []
    for mutant in chosen:
        rows.append(run_one(*mutant, timeout=args.timeout))
        r = rows[-1]
        print(f"{'caught ' if r['caught'] else 'SURVIVED'} {r['mutant']:40s} {r['by'] or ''} ({r['seconds']} s)",
              flush=True)
    caught = sum(r["caught"] for r in rows)
    print(f"{caught} of {len(rows)} planted bugs caught by the suite")
    out = ROOT / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"caught": caught, "planted": len(rows), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
