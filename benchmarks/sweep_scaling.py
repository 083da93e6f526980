"""How a sweep scales on Ray, and what Ray costs against `snn-arm run`'s process pool.

    python benchmarks/sweep_scaling.py [--runs 30] [--episodes 25000] [--repeats 1] [--out renders/sweep_scaling.json]

The sweep is the issue's example: VF global on reach/constant (``tasks/fig5_2_constant.toml``)
at alpha in {0.01, 0.02, 0.04} x beta in {1.5, 2.5, 4.0}, 9 configurations x ``--runs`` runs, one
job each. It runs three times, each into a fresh folder, each a separate process tree pinned to
the cores it may use (``sched_setaffinity``, inherited by Ray's and the pool's processes):

    ray, 1 core     snn-arm sweep --workers 1 on core 0
    ray, 2 cores    snn-arm sweep --workers 2 on cores 0 and 1
    pool, 2 cores   the same jobs in the process pool of snn-arm run (runner's workers), 2 workers,
                    then the same summaries (results.json, sweep.json)

Wall time is from starting the command to its end (Ray's start-up included: what a user waits
for). Targets: speed-up ray 1 core / ray 2 cores >= 1.8; Ray's overhead
(ray 2 cores / pool 2 cores - 1) <= 10 %. Beside each wall time, the jobs' own time summed
over the run files: whether Ray's overhead is in the jobs (slower on Ray) or around them.
``--repeats`` runs the two 2-core measurements that many times, alternating their order, and
reports the medians. The folders must hold the same arrays and summaries (checked). The load
average before and after is recorded: on a machine shared with other work the wall times are
not clean.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SWEEP = """spec = "{spec}"
runs = {runs}
episodes = {episodes}
methods = ["VF global"]
[grid]
"VF global.alpha" = [0.01, 0.02, 0.04]
"VF global.beta" = [1.5, 2.5, 4.0]
"""


def pool(sweep_file: str, out: str, workers: int) -> None:
    """Every job of the sweep's grid in runner's process pool (the workers of snn-arm run)."""
    from concurrent.futures import ProcessPoolExecutor

    import snn_arm

    snn_arm.single_thread_blas()
    from snn_arm import runner, sweep

    s = sweep.load_sweep(sweep_file)
    jobs = []
    for c in s.configurations:
        runner.prepare(c.spec, pathlib.Path(out) / c.folder, resume=False)
        # runner._worker's unit of work: (spec, its jobs as (method index, run), folder, batched)
        jobs += [(c.spec.to_dict(), [(0, r)], str(pathlib.Path(out) / c.folder), False) for r in range(c.spec.runs)]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=runner._init_worker,
                             initargs=(ctx.Value("q", 0), ctx.Event(), os.getpid())) as executor:
        outcomes = list(executor.map(runner._worker, jobs))
    assert outcomes == [["done"]] * len(jobs), outcomes
    sweep.summarise(s, pathlib.Path(out))


def timed(cmd: list[str], cores: set[int]) -> float:
    """Wall seconds of a command pinned to ``cores`` (its descendants inherit the pinning)."""
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, preexec_fn=lambda: os.sched_setaffinity(0, cores))
    return time.perf_counter() - start


def run_files(out: pathlib.Path) -> tuple[dict, float]:
    """Every run file's arrays but its measured ``wall_time``, and those wall times summed: the
    jobs' own time (what is left of a mode's cores x wall time is its start-up, the gaps between
    jobs and its own processes' CPU)."""
    import numpy as np

    found, seconds = {}, 0.0
    for path in sorted(out.rglob("run_*.npz")):
        with np.load(path, allow_pickle=False) as z:
            found.update({(str(path.relative_to(out)), k): z[k] for k in z.files if k != "wall_time"})
            seconds += float(z["wall_time"])
    return found, seconds


def per_run(out: pathlib.Path) -> list:
    """Every configuration's per-run results in sweep.json, but the measured wall times."""
    configurations = json.loads((out / "sweep.json").read_text())["configurations"]
    return [(c["folder"], {k: v for k, v in c["per_run"].items() if k != "wall_time"}) for c in configurations]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=25000, help="episodes per run (the spec's: 25000)")
    parser.add_argument("--repeats", type=int, default=1, help="2-core measurements of each kind (medians)")
    parser.add_argument("--out", help="also write the numbers as JSON here")
    parser.add_argument("--pool", nargs=3, metavar=("SWEEP", "OUT", "WORKERS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.pool:
        pool(args.pool[0], args.pool[1], int(args.pool[2]))
        return 0
    if len(os.sched_getaffinity(0)) < 2:
        raise SystemExit("needs 2 cores")
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        sweep_file = tmp / "scaling.toml"
        sweep_file.write_text(SWEEP.format(spec=ROOT / "tasks" / "fig5_2_constant.toml", runs=args.runs,
                                           episodes=args.episodes))
        snn_arm = [sys.executable, "-m", "snn_arm.cli", "sweep", str(sweep_file)]

        def ray(name, cores):
            return timed(snn_arm + ["--out", str(tmp / name), "--workers", str(len(cores))], cores)

        def pooled(name):
            return timed([sys.executable, __file__, "--pool", str(sweep_file), str(tmp / name), "2"], {0, 1})

        load_before = os.getloadavg()
        one = ray("ray1", {0})
        pairs = []
        for k in range(args.repeats):
            if k % 2 == 0:
                pairs.append((ray(f"ray2_{k}", {0, 1}), pooled(f"pool_{k}")))
            else:
                pool_time = pooled(f"pool_{k}")
                pairs.append((ray(f"ray2_{k}", {0, 1}), pool_time))
        load_after = os.getloadavg()
        (reference, one_jobs), summary = run_files(tmp / "ray1"), per_run(tmp / "ray1")
        jobs = {"ray2": [], "pool": []}
        for name in [f"{kind}_{k}" for k in range(args.repeats) for kind in ("ray2", "pool")]:
            other, seconds = run_files(tmp / name)
            jobs[name.split("_")[0]].append(seconds)
            assert other.keys() == reference.keys() and all(np.array_equal(other[k], reference[k]) for k in other), \
                f"{name} holds other arrays than ray1"
            assert per_run(tmp / name) == summary, f"{name} holds another sweep.json than ray1"
    wall = {"ray, 1 core": one, "ray, 2 cores": statistics.median(p[0] for p in pairs),
            "pool, 2 cores": statistics.median(p[1] for p in pairs)}
    jobs = {"ray, 1 core": one_jobs, "ray, 2 cores": statistics.median(jobs["ray2"]),
            "pool, 2 cores": statistics.median(jobs["pool"])}
    speedup = wall["ray, 1 core"] / wall["ray, 2 cores"]
    overhead = wall["ray, 2 cores"] / wall["pool, 2 cores"] - 1
    result = {"jobs": 9 * args.runs, "runs": args.runs, "episodes": args.episodes, "repeats": args.repeats,
              "wall_seconds": wall, "job_seconds": jobs, "ray_and_pool_2_cores": pairs, "speedup_1_to_2_cores": speedup,
              "ray_overhead_vs_pool": overhead,
              "load_average_before": load_before, "load_average_after": load_after, "cpu_count": os.cpu_count()}
    print(f"9 configurations x {args.runs} runs x {args.episodes} episodes (VF global, reach/constant); load average "
          f"{load_before[0]:.1f} before, {load_after[0]:.1f} after")
    print("| | wall time | the jobs' own time, summed |\n|---|---|---|")
    for name, seconds in wall.items():
        print(f"| {name} | {seconds:.1f} s | {jobs[name]:.1f} s |")
    print(f"speed-up 1 -> 2 cores on Ray: {speedup:.2f}x (target >= 1.8); Ray over the pool on 2 cores: "
          f"{overhead:+.1%} (target <= +10 %)")
    if args.out:
        from snn_arm import files

        files.write_json(pathlib.Path(args.out), result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
