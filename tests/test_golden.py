"""The thesis's experiments give the same run files as the code that made the committed report.

``golden/thesis_short_runs.json`` holds a SHA-256 of every array (name, dtype, shape and bytes;
all but the measured wall time) of every run file of short runs of each ``tasks/fig*.toml``,
computed by the code that produced the committed report. Any change to the physics, the
tasks, the network, the learners or the runner that moves a result shows here.

The same code gives other bits on another CPU: floating point differs in the last bits between
machines (seen: the report's machines and an AMD EPYC with AVX2 but no AVX-512, same package
versions), and a stochastic run diverges from the first flipped sample. So the file holds one set
per kind of machine the fingerprints were recorded on, and a run must equal one of them; a code
change moves every set. A new kind of machine is recorded by running the old code there
(``git checkout`` the commit that made the report), ``python tests/test_golden.py``, which prints
this machine's set as JSON, and adding that set under a name for the machine.
"""

import hashlib
import json
import pathlib

import numpy as np
import pytest

from snn_arm import results, runner
from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "golden" / "thesis_short_runs.json").read_text())  # {machine: fingerprints}
EPISODES = {"fig5_12_navigate": 30}  # others: 300


def fingerprint(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with np.load(path) as z:
        for k in sorted(z.files):
            if k != "wall_time":
                a = np.ascontiguousarray(z[k])
                h.update(f"{k} {a.dtype.str} {a.shape}".encode())
                h.update(a.tobytes())
    return h.hexdigest()


NAMES = sorted(p.stem for p in (ROOT / "tasks").glob("fig*.toml"))


def short_runs(name: str, out: pathlib.Path) -> dict:
    """The fingerprints of a thesis spec's short runs, made in ``out``."""
    spec = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", runs=2, episodes=EPISODES.get(name, 300))
    runner.run_spec(spec, out, workers=1, progress_bar=False)
    return {f"{name}/{m.slug}/run_{r}": fingerprint(results.run_path(out, m, r))
            for m in spec.methods for r in range(spec.runs)}


@pytest.mark.parametrize("name", NAMES)
def test_thesis_runs_are_unchanged_bit_for_bit(tmp_path, name):
    got = short_runs(name, tmp_path)
    recorded = {machine: {k: v for k, v in runs.items() if k.startswith(f"{name}/")}
                for machine, runs in GOLDEN.items()}
    assert any(got == runs for runs in recorded.values()), (
        f"{name}: the short runs equal the fingerprints of none of the machines recorded ({', '.join(recorded)}): "
        "a change moved the results, or this is a new kind of machine (see this file's docstring)")


if __name__ == "__main__":  # this machine's set, to record a new kind of machine
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        json.dump({k: v for n in NAMES for k, v in short_runs(n, pathlib.Path(tmp) / n).items()}, sys.stdout, indent=1)
