"""Small specs and run helpers shared by the runner, spec and reliability tests."""

import numpy as np

from snn_arm import results, runner
from snn_arm import spec as spec_lib

# Why a test of sweeps skips: they run on the optional extra [ray] (.ci/run installs every extra, and
# fails rather than skips without one). pytest.importorskip("ray", reason=NEEDS_RAY) where it is needed.
NEEDS_RAY = "the sweeps on Ray need pip install 'snn-arm[ray]'"


def tiny(**changes):
    """Two methods x two runs of 40 episodes on a 3-link reach/constant: seconds to run."""
    data = dict(domain="reach", task="constant", task_kwargs={"n_links": 3}, runs=2, episodes=40, seed=1,
                methods=[{"name": "VF global", "learner": "vf_global"},
                         {"name": "CMA-ES", "learner": "cma_es", "beta": 1.0}])
    data.update(changes)
    return data


def run(out, data, name="tiny", **kwargs):
    spec = spec_lib.parse_spec(data, name=name)
    return spec, runner.run_spec(spec, out, progress_bar=False, **kwargs)


def arrays(out, spec):
    """Every array of every run file but the measured wall time, keyed (method, run, array)."""
    result = {}
    for m in spec.methods:
        for r, z in enumerate(results.load_runs(out, spec, m)):
            for k, v in z.items():
                if k != "wall_time":
                    result[(m.name, r, k)] = v
    return result


def assert_same_arrays(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key]), key


class InProcess:
    """Ray's stand-in (``ray_tune.Cluster``) where what runs the jobs is not the property tested:
    every unfinished job in this process, one after another, each the job of `snn-arm run` as on
    Ray; no Ray to start, no Ray workers to import snn-arm."""

    def __init__(self, address=None, workers=None):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def run(self, configurations, out, stop, clock, progress_bar, job_done):
        for c in configurations:
            for r in c.unfinished_runs(out):
                runner.run_job(c.spec, 0, r, out / c.folder)
            job_done(c.folder)
        return "finished"


def stop_after(checks):
    """A should_stop() that says stop at its ``checks``-th call."""
    calls = {"n": 0}

    def should_stop():
        calls["n"] += 1
        return calls["n"] >= checks
    return should_stop
