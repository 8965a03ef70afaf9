"""Aggregate statistics across runs, as rliable computes them (Agarwal et al. 2021), in numpy.

A score matrix is (runs, tasks): one row per seed, one column per evaluated task. IQM is the
interquartile mean of all entries (``scipy.stats.trim_mean(x, 0.25)``), the mean the mean of the
per-task means; confidence intervals come from the stratified bootstrap (runs resampled with
replacement independently within each task) with percentile intervals; the probability of
improvement P(X > Y) is the Mann-Whitney U statistic over runs, averaged over tasks. The difference of two agents' IQMs
(the report's inference gap) gets its interval from independent stratified bootstraps of the two
matrices (``bootstrap_difference_ci``).
``tests/report/test_stats.py`` checks these against the rliable package when it is installed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _iqm_of_each(resamples: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each (runs, tasks) matrix of a (reps, runs, tasks) stack."""
    x = np.sort(resamples.reshape(len(resamples), -1), axis=1)
    cut = int(0.25 * x.shape[1])
    return np.mean(x[:, cut:x.shape[1] - cut], axis=1)


def _mean_of_each(resamples: np.ndarray) -> np.ndarray:
    """:func:`mean` of each (runs, tasks) matrix of a (reps, runs, tasks) stack."""
    return np.mean(np.mean(resamples, axis=1), axis=1)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries, as ``scipy.stats.trim_mean(scores, 0.25, axis=None)``."""
    return float(_iqm_of_each(np.asarray(scores, np.float64).reshape(1, -1))[0])


def mean(scores: np.ndarray) -> float:
    """Mean over tasks of the per-task mean over runs (rliable's ``aggregate_mean``)."""
    return float(_mean_of_each(np.asarray(scores, np.float64)[None])[0])


# The statistics computed on all resamples at once; any other callable is applied to one resample at a time.
_OF_EACH: dict[Callable[[np.ndarray], float], Callable[[np.ndarray], np.ndarray]] = {iqm: _iqm_of_each,
                                                                                     mean: _mean_of_each}


def _stratified_resamples(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int,
                          rng: np.random.Generator) -> np.ndarray:
    """``statistic`` of ``reps`` stratified-bootstrap resamples of a (runs, tasks) matrix: in each
    resample, every task's column draws its runs with replacement, independently of the others.
    The draws are those of one ``rng.integers(0, runs, (runs, tasks))`` per resample in turn, made
    in one call (numpy's generator gives the same numbers either way)."""
    scores = np.asarray(scores, np.float64)
    runs, tasks = scores.shape
    rows = rng.integers(0, runs, (reps, runs, tasks))
    resamples = scores[rows, np.arange(tasks)]  # (reps, runs, tasks)
    of_each = _OF_EACH.get(statistic)
    if of_each is not None:
        return of_each(resamples)
    return np.array([statistic(r) for r in resamples], np.float64)


def _percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.percentile(values, [100 * alpha, 100 * (1 - alpha)])
    return float(lo), float(hi)


def stratified_bootstrap_ci(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int = 2000,
                            confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap of a (runs, tasks) matrix."""
    values = _stratified_resamples(scores, statistic, reps, np.random.default_rng(seed))
    return _percentile_interval(values, confidence)


def bootstrap_difference_ci(x: np.ndarray, y: np.ndarray, statistic: Callable[[np.ndarray], float] = iqm,
                            reps: int = 2000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """``statistic(x) - statistic(y)`` of two agents' (runs, tasks) score matrices, with a percentile interval.

    Each resample draws a stratified-bootstrap resample of ``x`` and, independently, one of ``y``
    (the resampling of :func:`stratified_bootstrap_ci`; the two agents' runs are not paired, and
    the matrices need not have the same tasks), and takes the difference of their statistics. The
    resamples of ``x`` are those :func:`stratified_bootstrap_ci` draws with ``seed``, the ones of
    ``y`` come from ``seed + 1``. Returns (difference, low, high).
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    vx = _stratified_resamples(x, statistic, reps, np.random.default_rng(seed))
    vy = _stratified_resamples(y, statistic, reps, np.random.default_rng(seed + 1))
    lo, hi = _percentile_interval(vx - vy, confidence)
    return float(statistic(x) - statistic(y)), lo, hi


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): per task, the fraction of (run of x, run of y) pairs where x wins, ties half; mean over tasks."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"score matrices need the same tasks, got {x.shape[1]} and {y.shape[1]} columns")
    return float(probability_of_improvement_of_each(x[None], y[None])[0])


def probability_of_improvement_of_each(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`probability_of_improvement` of each pair of matrices of two (reps, runs, tasks) stacks, in chunks
    of resamples that keep the (resamples, runs of x, runs of y, tasks) comparison array near a million entries."""
    chunk = max(1, 2**20 // (x.shape[1] * y.shape[1] * x.shape[2]))
    out = []
    for start in range(0, len(x), chunk):
        a, b = x[start:start + chunk, :, None, :], y[start:start + chunk, None, :, :]
        wins = (a > b) + 0.5 * (a == b)
        out.append(np.mean(np.mean(wins, axis=(1, 2)), axis=1))
    return np.concatenate(out)


def mean_band(curves: np.ndarray, reps: int = 1000, confidence: float = 0.95, seed: int = 0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean across runs of (runs, points) curves, with a percentile bootstrap band over runs."""
    curves = np.asarray(curves, np.float64)
    m = np.nanmean(curves, axis=0)
    if len(curves) < 2:
        return m, m.copy(), m.copy()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(curves), (reps, len(curves)))
    boot = np.nanmean(curves[idx], axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.nanpercentile(boot, [100 * alpha, 100 * (1 - alpha)], axis=0)
    return m, lo, hi
