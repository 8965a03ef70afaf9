"""Aggregate statistics across runs, as rliable computes them (Agarwal et al. 2021), in numpy.

A score matrix is (runs, tasks): one row per seed, one column per evaluated task. IQM is the
interquartile mean of all entries (``scipy.stats.trim_mean(x, 0.25)``), the mean the mean of the
per-task means; confidence intervals come from the stratified bootstrap (runs resampled with
replacement independently within each task) with percentile intervals; the probability of
improvement P(X > Y) is the Mann-Whitney U statistic over runs, averaged over tasks.
``tests/report/test_stats.py`` checks these against the rliable package when it is installed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries, as ``scipy.stats.trim_mean(scores, 0.25, axis=None)``."""
    x = np.sort(np.asarray(scores, np.float64).ravel())
    cut = int(0.25 * len(x))
    return float(np.mean(x[cut:len(x) - cut]))


def mean(scores: np.ndarray) -> float:
    """Mean over tasks of the per-task mean over runs (rliable's ``aggregate_mean``)."""
    return float(np.mean(np.mean(np.asarray(scores, np.float64), axis=0)))


def stratified_bootstrap_ci(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int = 2000,
                            confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap of a (runs, tasks) matrix."""
    scores = np.asarray(scores, np.float64)
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    values = np.empty(reps)
    cols = np.arange(tasks)
    for r in range(reps):
        rows = rng.integers(0, runs, (runs, tasks))
        values[r] = statistic(scores[rows, cols])
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.percentile(values, [100 * alpha, 100 * (1 - alpha)])
    return float(lo), float(hi)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): per task, the fraction of (run of x, run of y) pairs where x wins, ties half; mean over tasks."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"score matrices need the same tasks, got {x.shape[1]} and {y.shape[1]} columns")
    probs = []
    for task in range(x.shape[1]):
        a, b = x[:, task][:, None], y[:, task][None, :]
        probs.append(float(np.mean((a > b) + 0.5 * (a == b))))
    return float(np.mean(probs))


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
