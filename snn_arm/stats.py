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


def _tasks(scores, what: str) -> tuple[np.ndarray | None, list[np.ndarray]]:
    """(the (runs x tasks) matrix, or None when the tasks have other numbers of runs; the runs of each task).
    ``scores``: a (runs x tasks) array, or a list with each task's runs (a 1-D array each, of any lengths)."""
    if isinstance(scores, np.ndarray):
        x = _matrix(scores, what)
        return x, list(x.T)
    tasks = [np.asarray(t, float) for t in scores]
    if not tasks or any(t.ndim != 1 or t.size == 0 for t in tasks):
        raise ValueError(f"{what}: need the runs (a non-empty list of scores) of each of one or more tasks")
    if len({t.size for t in tasks}) == 1:
        return _matrix(np.stack(tasks, axis=1), what), tasks
    bad = sum(int((~np.isfinite(t)).sum()) for t in tasks)
    if bad:
        raise ValueError(f"{what}: {bad} of {sum(t.size for t in tasks)} scores are not finite")
    return None, tasks


# --- other numbers of runs per task ------------------------------------------------------
# rliable's stratified bootstrap (library.StratifiedBootstrap) resamples a (runs x tasks) matrix: as many runs on
# every task. Where the tasks have other numbers of runs, each task is passed as an array of its own to rliable's
# independent stratified bootstrap (StratifiedIndependentBootstrap: each task's runs resampled among themselves,
# as many as it has), and the statistics weigh every task alike, each run of task k by 1 / (tasks x runs of k):
# with as many runs on every task they are rliable's (the IQM up to where its trimming cuts between two values).

def weighted_iqm(tasks: list[np.ndarray]) -> float:
    """The interquartile mean of the runs' scores on all the tasks, every task weighing the same: the mean of the
    middle half of the score distribution in which each run of task k has weight 1 / (tasks x runs of k) (a run
    straddling a quartile counts with the part of its weight inside)."""
    values = np.concatenate(tasks)
    weights = np.concatenate([np.full(t.size, 1.0 / (len(tasks) * t.size)) for t in tasks])
    order = np.argsort(values, kind="stable")
    v, w = values[order], weights[order]
    high = np.cumsum(w)
    inside = np.clip(np.minimum(high, 0.75) - np.maximum(high - w, 0.25), 0.0, None)
    return float(v @ inside / inside.sum())


def weighted_optimality_gap(tasks: list[np.ndarray]) -> float:
    """The mean shortfall below 1, per task, averaged over the tasks."""
    return float(np.mean([np.mean(1.0 - np.minimum(t, 1.0)) for t in tasks]))


def _iqm(scores: np.ndarray) -> float:
    """rliable's ``metrics.aggregate_iqm`` (scipy's ``trim_mean(scores, 0.25, axis=None)``) in scipy's own numpy
    operations, so the same bits: scipy's array-API dispatch around them costs 30x the arithmetic, and the
    bootstrap calls this once per resample."""
    a = np.ravel(scores)
    low = int(0.25 * a.size)
    return np.mean(np.partition(a, (low, a.size - low - 1))[low:a.size - low])


def _columns(arrays) -> list[np.ndarray]:
    return [a[:, 0] for a in arrays]


def _interval(arrays: list[np.ndarray], func, level: float, resamples: int, seed: int):
    """rliable's independent stratified bootstrap of per-task arrays (runs x 1 each): percentile intervals."""
    from rliable import library

    with _global_seed(seed):
        _, intervals = library.get_interval_estimates({"x": [a[:, None] for a in arrays]}, func, reps=resamples,
                                                      confidence_interval_size=level)
    return intervals["x"]


def aggregate_ci(scores, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0) -> dict:
    """``{"IQM": (point, low, high), "optimality gap": (...)}`` of normalised scores (a (runs x tasks) matrix, or
    each task's runs): the interquartile mean of all runs' scores (the mean of the middle 50 %) and the optimality
    gap (the mean shortfall below 1, ``mean(1 - min(score, 1))``), with stratified-bootstrap ``level``
    intervals (runs resampled with replacement within each task; percentile intervals). Tasks with other
    numbers of runs: every task weighing the same (``weighted_iqm``, ``weighted_optimality_gap``)."""
    from rliable import library, metrics

    x, tasks = _tasks(scores, "aggregate")
    if x is None:
        def weighted(*arrays):
            columns = _columns(arrays)
            return np.array([weighted_iqm(columns), weighted_optimality_gap(columns)])

        points = [weighted_iqm(tasks), weighted_optimality_gap(tasks)]
        intervals = _interval(tasks, weighted, level, resamples, seed)
        return {name: (float(points[k]), float(intervals[0, k]), float(intervals[1, k]))
                for k, name in enumerate(AGGREGATES)}

    def func(s):
        return np.array([_iqm(s), metrics.aggregate_optimality_gap(s)])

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


def _improvement_by_task(xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
    """``_improvement`` of tasks with other numbers of runs: per task, then averaged over the tasks."""
    return np.array([np.mean([_improvement(x[:, None], y[:, None])[0] for x, y in zip(xs, ys)])])


def improvement_ci(x, y, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0) -> tuple:
    """(point, low, high) of the probability of improvement P(X > Y): the chance that a run of X on a task
    scores above a run of Y on it (ties count half; the Mann-Whitney U statistic over runs), averaged over
    the tasks. ``x`` and ``y`` hold the same tasks, as (runs x tasks) matrices or each task's runs; their numbers
    of runs may differ. Each is resampled on its own, within each task (rliable's independent stratified
    bootstrap)."""
    from rliable import library, metrics

    (mx, xs), (my, ys) = _tasks(x, "improvement, X"), _tasks(y, "improvement, Y")
    if len(xs) != len(ys):
        raise ValueError(f"improvement: X has {len(xs)} tasks and Y {len(ys)}: need the same tasks")
    if mx is None or my is None:
        k = len(xs)
        intervals = _interval(xs + ys, lambda *a: _improvement_by_task(_columns(a[:k]), _columns(a[k:])),
                              level, resamples, seed)
        point = np.mean([metrics.probability_of_improvement(a[:, None], b[:, None]) for a, b in zip(xs, ys)])
        return float(point), float(intervals[0, 0]), float(intervals[1, 0])
    with _global_seed(seed):
        _, intervals = library.get_interval_estimates({"p": [mx, my]}, _improvement, reps=resamples,
                                                      confidence_interval_size=level)
    return float(metrics.probability_of_improvement(mx, my)), float(intervals["p"][0, 0]), float(intervals["p"][1, 0])


def _score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """rliable's score distribution (``library.score_distributions``: the fraction of all runs' scores above each
    tau), for every tau at once."""
    return (scores.reshape(-1)[:, None] > taus[None, :]).mean(axis=0)


def _score_distribution_by_task(tasks: list[np.ndarray], taus: np.ndarray) -> np.ndarray:
    """``_score_distribution`` of tasks with other numbers of runs: per task, then averaged over the tasks."""
    return np.mean([_score_distribution(t, taus) for t in tasks], axis=0)


def performance_profile(scores, taus, level: float = LEVEL, resamples: int = AGGREGATE_RESAMPLES, seed: int = 0):
    """(profile, low, high), arrays over ``taus``: the fraction of all runs (on all tasks; a (runs x tasks) matrix
    or each task's runs) whose score is above each tau, with stratified-bootstrap ``level`` intervals (rliable's
    performance profile of score distributions). Tasks with other numbers of runs: the fraction per task,
    averaged over the tasks."""
    from rliable import library

    x, tasks = _tasks(scores, "performance profile")
    taus = np.asarray(taus, float)
    if x is None:
        intervals = _interval(tasks, lambda *a: _score_distribution_by_task(_columns(a), taus), level, resamples,
                              seed)
        return _score_distribution_by_task(tasks, taus), intervals[0], intervals[1]
    with _global_seed(seed):
        profiles, intervals = library.create_performance_profile(
            {"x": x}, taus, custom_profile_func=_score_distribution, reps=resamples,
            confidence_interval_size=level)
    return profiles["x"], intervals["x"][0], intervals["x"][1]
