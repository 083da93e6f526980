"""The thesis's experiments give the same run files as the code that made the committed report.

``golden/thesis_short_runs.npz`` holds every array of every run file (all but the measured wall
time) of short runs of each ``tasks/fig*.toml``. Any change to the physics, the tasks, the network,
the learners or the runner that moves a result shows here.

The comparison is by value, not by bytes, so that it passes on any machine: floating point differs
in the last bits between CPUs and package builds (numpy's AVX-512 and AVX2 kernels round ``exp``
differently, for one). Measured between those two kernels on one machine: 6 of the 510 arrays
differ in their bytes, the Hebbian rules' weights by at most 6e-14 relative, CMA-ES's by 8e-10 (it
amplifies them over its generations). Integers, booleans and text must be equal; floats must agree
within ``RTOL`` = 1e-6 relative plus ``ATOL`` = 1e-9 absolute (for values that are zero up to
rounding): three orders above the largest of those differences and far below what a change does —
a planted factor 1.001 in a rule moves weights by 1e-3 relative, a changed constant or seed changes
sampled actions, and either moves whole episodes (all seen red).

A last-bit difference can still flip a sampled action when a uniform draw lands within that
difference of a softmax threshold (or an end effector that close to a wall or the target); the run
then diverges from that episode on and this test fails, naming the first value that differs. The
chance is about the number of draws times the relative difference: ~5e4 draws x 1e-9 for CMA-ES's
short runs, ~1e6 x 1e-13 for the rest, so about once in 10^4 runs of this test on a new kind of
machine — rare enough that a failure means: look at what changed.

Regenerate the file from the current code (only when a change of results is intended, and say so
in the commit): ``python tests/test_golden.py``.
"""

import pathlib
import sys
import tempfile

import numpy as np
import pytest

from snn_arm import files, results, runner
from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "thesis_short_runs.npz"
EPISODES = {"fig5_12_navigate": 30}  # others: 300
RUNS = 2
RTOL, ATOL = 1e-6, 1e-9
NAMES = sorted(p.stem for p in (ROOT / "tasks").glob("fig*.toml"))


def short_runs(name: str, out: pathlib.Path) -> dict[str, np.ndarray]:
    """Every array of a thesis spec's short runs, made in ``out``, keyed ``spec:method:run_r:array``."""
    spec = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", runs=RUNS, episodes=EPISODES.get(name, 300))
    runner.run_spec(spec, out, workers=1, progress_bar=False)
    arrays = {}
    for m in spec.methods:
        for r in range(spec.runs):
            with np.load(results.run_path(out, m, r), allow_pickle=False) as z:
                arrays.update({f"{name}:{m.slug}:run_{r}:{k}": z[k] for k in z.files if k != "wall_time"})
    return arrays


def differences(got: dict, want: dict) -> list[str]:
    """What differs between two sets of arrays, one line each (empty: the same within the tolerance)."""
    lines = [f"{k}: missing" for k in sorted(want.keys() - got.keys())]
    lines += [f"{k}: not recorded" for k in sorted(got.keys() - want.keys())]
    for k in sorted(want.keys() & got.keys()):
        a, b = got[k], want[k]
        if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
            lines.append(f"{k}: {a.dtype}{a.shape}, recorded {b.dtype}{b.shape}")
            continue
        if a.dtype.kind == "f":
            same = np.isclose(a, b, rtol=RTOL, atol=ATOL, equal_nan=True)
        else:
            same = a == b
        if not np.all(same):
            first = np.argwhere(~np.asarray(same))[0]
            where = tuple(int(i) for i in first)
            lines.append(f"{k}: first difference at index {where}: {a[where]!r}, recorded {b[where]!r} "
                         f"({int(np.size(same) - np.count_nonzero(same))} of {np.size(same)} values differ)")
    return lines


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("name", NAMES)
def test_thesis_runs_are_unchanged(tmp_path, golden, name):
    want = {k: v for k, v in golden.items() if k.startswith(f"{name}:")}
    assert want, f"{name}: no recorded arrays in {GOLDEN.name}; regenerate it (see this file's docstring)"
    wrong = differences(short_runs(name, tmp_path), want)
    assert not wrong, (f"{name}: the short runs differ from the recorded ones beyond rtol {RTOL}, atol {ATOL} — "
                       "a change moved the results (see this file's docstring):\n" + "\n".join(wrong[:20]))


def test_the_comparison_catches_small_changes_and_ignores_last_bits(golden):
    """The tolerance itself: last-bit noise passes, a relative change of 1e-4 or one flipped bit does not."""
    key = next(k for k in golden if k.endswith(":return"))
    same = dict(golden)
    assert differences(same, golden) == []
    noisy = dict(golden, **{key: golden[key] * (1 + 4 * np.finfo(float).eps)})
    assert differences(noisy, golden) == []
    scaled = dict(golden, **{key: golden[key] * (1 + 1e-4)})
    assert differences(scaled, golden)[0].startswith(f"{key}: first difference at index (")
    hit_key = next(k for k in golden if k.endswith(":hit"))
    flipped = golden[hit_key].copy()
    flipped[-1] = ~flipped[-1]
    assert differences(dict(golden, **{hit_key: flipped}), golden)[0].startswith(f"{hit_key}: first difference")


if __name__ == "__main__":  # records the current code's short runs as the golden file
    with tempfile.TemporaryDirectory() as tmp:
        arrays = {k: v for n in NAMES for k, v in short_runs(n, pathlib.Path(tmp) / n).items()}
    files.atomic_write(GOLDEN, lambda f: np.savez_compressed(f, **arrays))
    print(f"wrote {len(arrays)} arrays of {len(NAMES)} specs to {GOLDEN.relative_to(ROOT)}", file=sys.stderr)
