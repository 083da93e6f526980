"""Confidence intervals for results over runs: a bootstrap for means, Wilson's for rates.

Both are deterministic (the bootstrap's resampling has a fixed seed), so a report made twice
from the same files says the same thing.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

LEVEL = 0.95
RESAMPLES = 10_000


def bootstrap_ci(values, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``values`` and its percentile-bootstrap ``level`` interval.

    Resamples the values (one per run) with replacement; NaN values are an error, since a mean
    over runs must not silently drop a run.
    """
    x = np.asarray(values, float).reshape(-1)
    if x.size == 0:
        raise ValueError("no values to average")
    if not np.isfinite(x).all():
        raise ValueError(f"{int((~np.isfinite(x)).sum())} of {x.size} values are not finite")
    if x.size == 1:
        return float(x[0]), float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    # Resampled in chunks of about a million values, so that memory stays small however many runs;
    # the generator draws the same numbers as in one call.
    rows = max(1, 2**20 // x.size)
    means = np.concatenate([x[rng.integers(0, x.size, (min(rows, resamples - i), x.size))].mean(axis=1)
                            for i in range(0, resamples, rows)])
    tail = (1 - level) / 2
    low, high = np.quantile(means, [tail, 1 - tail])
    return float(x.mean()), float(low), float(high)


def wilson_ci(successes: int, n: int, level: float = LEVEL) -> tuple[float, float, float]:
    """(rate, low, high): ``successes / n`` and Wilson's score interval at ``level``."""
    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    z = statistics.NormalDist().inv_cdf(1 - (1 - level) / 2)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return p, max(0.0, centre - half), min(1.0, centre + half)


def fmt_ci(mean: float, low: float, high: float, digits: int = 3, percent: bool = False) -> str:
    """'m [low, high]' (or percentages)."""
    if percent:
        return f"{mean:.0%} [{low:.0%}, {high:.0%}]"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"
