"""Confidence intervals for results over runs: a bootstrap for means, Wilson's for rates; and the
aggregates across tasks the field reports RL benchmarks with (``aggregate_ci``, ``improvement_ci``,
``performance_profile``), computed by ``rliable`` (Agarwal et al., "Deep Reinforcement Learning at the
Edge of the Statistical Precipice", NeurIPS 2021).

All are deterministic (every resampling has a fixed seed), so a report made twice from the same
files says the same thing.

``bootstrap_ci`` stays snn-arm's own: rliable's stratified bootstrap over one task is the same
percentile bootstrap, but it draws from numpy's global generator, in a different order, so it would
move every committed interval (the report's are made from run files that are not committed) for the
same statistic; rliable has no interval for a rate (``wilson_ci``).
"""

from __future__ import annotations

import contextlib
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


# --- across tasks (rliable) ------------------------------------------------------------

AGGREGATES = ("IQM", "optimality gap")
# rliable's bootstrap is a Python loop over resamples (and its probability of improvement a Mann-Whitney U per
# task and resample): 2000 resamples, rliable's own choice for profiles and improvement (its README), give the
# two-decimal intervals of the page to within about 1/50 of their width.
AGGREGATE_RESAMPLES = 2000


@contextlib.contextmanager
def _global_seed(seed: int):
    """rliable's stratified bootstrap draws its indices from numpy's global generator (np.random.choice):
    seeded here, and put back as it was afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _matrix(scores, what: str) -> np.ndarray:
    x = np.asarray(scores, float)
    if x.ndim != 2 or 0 in x.shape:
        raise ValueError(f"{what}: need a (runs x tasks) matrix of scores, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{what}: {int((~np.isfinite(x)).sum())} of {x.size} scores are not finite")
    return x


def aggregate_ci(scores, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0) -> dict:
    """``{"IQM": (point, low, high), "optimality gap": (...)}`` of a (runs x tasks) matrix of normalised
    scores: the interquartile mean of all runs' scores (the mean of the middle 50 %) and the optimality
    gap (the mean shortfall below 1, ``mean(1 - min(score, 1))``), with stratified-bootstrap ``level``
    intervals (runs resampled with replacement within each task; percentile intervals)."""
    from rliable import library, metrics

    x = _matrix(scores, "aggregate")

    def func(s):
        return np.array([metrics.aggregate_iqm(s), metrics.aggregate_optimality_gap(s)])

    with _global_seed(seed):
        points, intervals = library.get_interval_estimates({"x": x}, func, reps=resamples,
                                                           confidence_interval_size=level)
    return {name: (float(points["x"][k]), float(intervals["x"][0, k]), float(intervals["x"][1, k]))
            for k, name in enumerate(AGGREGATES)}


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``metrics.probability_of_improvement`` (a scipy Mann-Whitney U per task: U / (n m) = P(x > y) +
    P(x = y) / 2 over all pairs of runs, averaged over tasks), counted for every task at once: the same numbers,
    about a thousand times faster inside the bootstrap's loop over resamples."""
    greater = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([np.mean(greater + 0.5 * ties)])


def improvement_ci(x, y, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0) -> tuple:
    """(point, low, high) of the probability of improvement P(X > Y): the chance that a run of X on a task
    scores above a run of Y on it (ties count half; the Mann-Whitney U statistic over runs), averaged over
    the tasks. ``x`` and ``y`` are (runs x tasks) matrices of the same tasks; their numbers of runs may
    differ. Each is resampled on its own, within each task (rliable's independent stratified bootstrap)."""
    from rliable import library, metrics

    x, y = _matrix(x, "improvement, X"), _matrix(y, "improvement, Y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"improvement: X has {x.shape[1]} tasks and Y {y.shape[1]}: need the same tasks")
    with _global_seed(seed):
        _, intervals = library.get_interval_estimates({"p": [x, y]}, _improvement, reps=resamples,
                                                      confidence_interval_size=level)
    return float(metrics.probability_of_improvement(x, y)), float(intervals["p"][0, 0]), float(intervals["p"][1, 0])


def _score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """rliable's score distribution (``library.score_distributions``: the fraction of all runs' scores above each
    tau), for every tau at once."""
    return (scores.reshape(-1)[:, None] > taus[None, :]).mean(axis=0)


def performance_profile(scores, taus, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0):
    """(profile, low, high), arrays over ``taus``: the fraction of all runs (on all tasks) whose score is above
    each tau, with stratified-bootstrap ``level`` intervals (rliable's performance profile of score
    distributions)."""
    from rliable import library

    x = _matrix(scores, "performance profile")
    with _global_seed(seed):
        profiles, intervals = library.create_performance_profile(
            {"x": x}, np.asarray(taus, float), custom_profile_func=_score_distribution, reps=resamples,
            confidence_interval_size=level)
    return profiles["x"], intervals["x"][0], intervals["x"][1]
