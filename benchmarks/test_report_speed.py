"""The report's bootstrap against drawing and scoring one resample at a time, in one run.

The report computes a stratified-bootstrap interval (2000 resamples) for every IQM it prints and
for every inference gap, and P(X > Y) with 1000 resamples for every pair of agents: some 400
intervals in the committed yardstick report. ``mtbench.report.stats`` draws all resamples in one
call and scores them as one array; the reference here is the loop it replaced (one
``rng.integers`` and one statistic call per resample), on the yardstick's usual matrix: 3 seeds by
30 test tasks. Both give the same numbers (``tests/report/test_stats.py``). Run: ``make bench``.
"""

import numpy as np
import pytest

from benchmarks.speed import interleaved_rates
from mtbench.report import build
from mtbench.report.stats import iqm, probability_of_improvement, stratified_bootstrap_ci

SCORES = np.random.default_rng(0).normal(0.5, 0.2, (3, 30))
OTHER = np.random.default_rng(1).normal(0.3, 0.2, (3, 30))


def _one_at_a_time_ci(scores: np.ndarray, reps: int = 2000) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    runs, tasks = scores.shape
    values = [iqm(scores[rng.integers(0, runs, (runs, tasks)), np.arange(tasks)]) for _ in range(reps)]
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def _one_at_a_time_improvement(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    boot = []
    for _ in range(1000):
        xi = x[rng.integers(0, len(x), (len(x), x.shape[1])), np.arange(x.shape[1])]
        yi = y[rng.integers(0, len(y), (len(y), y.shape[1])), np.arange(y.shape[1])]
        boot.append(probability_of_improvement(xi, yi))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(lo), float(hi)


def _repeat(fn, *args):
    def run(n):
        for _ in range(n):
            fn(*args)
    return run


def test_bootstrap_interval_vs_one_resample_at_a_time(benchmark):
    assert stratified_bootstrap_ci(SCORES, iqm) == pytest.approx(_one_at_a_time_ci(SCORES), rel=1e-12)
    ours, loop = interleaved_rates(_repeat(stratified_bootstrap_ci, SCORES, iqm), _repeat(_one_at_a_time_ci, SCORES), 10)
    benchmark.extra_info.update(intervals_per_s=round(ours, 1), loop_intervals_per_s=round(loop, 1),
                                ratio=round(ours / loop, 2))
    benchmark.pedantic(stratified_bootstrap_ci, args=(SCORES, iqm), rounds=5, iterations=1)
    print(f"\nIQM interval (3 x 30, 2000 resamples): {ours:.1f}/s, one resample at a time {loop:.1f}/s, "
          f"ratio {ours / loop:.1f}")


def test_improvement_interval_vs_one_resample_at_a_time(benchmark):
    assert build.improvement_with_ci(SCORES, OTHER)[1:] == pytest.approx(_one_at_a_time_improvement(SCORES, OTHER),
                                                                        rel=1e-12)
    ours, loop = interleaved_rates(_repeat(build.improvement_with_ci, SCORES, OTHER),
                                   _repeat(_one_at_a_time_improvement, SCORES, OTHER), 10)
    benchmark.extra_info.update(intervals_per_s=round(ours, 1), loop_intervals_per_s=round(loop, 1),
                                ratio=round(ours / loop, 2))
    benchmark.pedantic(build.improvement_with_ci, args=(SCORES, OTHER), rounds=5, iterations=1)
    print(f"\nP(X > Y) interval (3 x 30, 1000 resamples): {ours:.1f}/s, one resample at a time {loop:.1f}/s, "
          f"ratio {ours / loop:.1f}")
