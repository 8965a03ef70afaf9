"""The report's statistics: definitions on small examples, and agreement with the rliable package."""

import numpy as np
import pytest

from mtbench.report.stats import (bootstrap_difference_ci, iqm, mean, mean_band, probability_of_improvement,
                                  stratified_bootstrap_ci)


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.array([[0.0, 1.0, 2.0, 100.0]])) == pytest.approx(1.5)
    assert iqm(np.arange(8.0).reshape(2, 4)) == pytest.approx(np.mean([2, 3, 4, 5]))


def test_probability_of_improvement_counts_wins_and_half_ties():
    x = np.array([[1.0], [3.0]])
    y = np.array([[2.0], [3.0]])
    # pairs: (1,2) lose, (1,3) lose, (3,2) win, (3,3) tie
    assert probability_of_improvement(x, y) == pytest.approx((0 + 0 + 1 + 0.5) / 4)
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(x, np.zeros((2, 2)))


def test_bootstrap_interval_holds_the_estimate_and_shrinks_with_more_runs():
    rng = np.random.default_rng(0)
    few, many = rng.normal(size=(3, 5)), rng.normal(size=(30, 5))
    for scores in (few, many):
        lo, hi = stratified_bootstrap_ci(scores, mean)
        assert lo <= mean(scores) <= hi
    assert np.diff(stratified_bootstrap_ci(many, mean)) < np.diff(stratified_bootstrap_ci(few, mean))
    assert stratified_bootstrap_ci(few, iqm) == stratified_bootstrap_ci(few, iqm)  # seeded


@pytest.mark.parametrize("shape", [(3, 30), (1, 1), (2, 7), (6, 5)])
def test_bootstrap_resamples_all_at_once_as_it_would_one_at_a_time(shape):
    # The interval is the same as drawing each resample in turn and applying the statistic to it, for the
    # batched statistics (iqm, mean) and for any other callable.
    scores = np.random.default_rng(2).normal(size=shape)

    def one_at_a_time(statistic, reps=2000, seed=0):
        rng = np.random.default_rng(seed)
        values = [statistic(scores[rng.integers(0, shape[0], shape), np.arange(shape[1])]) for _ in range(reps)]
        return tuple(float(v) for v in np.percentile(values, [2.5, 97.5]))

    median = lambda s: float(np.median(s))  # noqa: E731 - a statistic without a batched form
    for statistic in (iqm, mean, median):
        assert stratified_bootstrap_ci(scores, statistic) == pytest.approx(one_at_a_time(statistic), rel=1e-12)
    d, lo, hi = bootstrap_difference_ci(scores, scores + 1.0)
    assert d == pytest.approx(-1.0) and lo <= -1.0 <= hi


def test_mean_band_of_one_run_is_the_run():
    m, lo, hi = mean_band(np.array([[1.0, 2.0]]))
    np.testing.assert_array_equal(m, lo)
    np.testing.assert_array_equal(m, hi)


def test_agrees_with_rliable():
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(1)
    x, y = rng.normal(0.5, 0.3, size=(5, 8)), rng.normal(0.3, 0.3, size=(5, 8))
    assert iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert mean(x) == pytest.approx(metrics.aggregate_mean(x))
    assert probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    np.random.seed(0)
    _, theirs = rly.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=4000)
    ours = stratified_bootstrap_ci(x, iqm, reps=4000)
    width = theirs["x"][1, 0] - theirs["x"][0, 0]
    assert ours[0] == pytest.approx(theirs["x"][0, 0], abs=0.1 * width)
    assert ours[1] == pytest.approx(theirs["x"][1, 0], abs=0.1 * width)


def test_difference_interval_on_a_hand_computed_case():
    # x: one seed, so every resample is x itself: IQM 1. y: two seeds on one task, values 0 and 1; a
    # resample draws two of them with replacement, and the IQM of two entries is their mean: 0, 0.5 or 1
    # with probabilities 1/4, 1/2, 1/4. The difference is 1, 0.5 or 0: its 2.5th percentile is 0 and its
    # 97.5th is 1 (each extreme has about 500 of the 2000 resamples), and the point estimate 1 - 0.5.
    x, y = np.array([[1.0]]), np.array([[0.0], [1.0]])
    assert bootstrap_difference_ci(x, y) == (0.5, 0.0, 1.0)
    # Constant matrices have nothing to resample: the interval is the difference itself.
    assert bootstrap_difference_ci(np.full((3, 4), 0.9), np.full((2, 5), 0.2)) == pytest.approx((0.7, 0.7, 0.7))


def test_difference_interval_resamples_as_the_ci_and_the_two_agents_independently():
    rng = np.random.default_rng(2)
    x, y = rng.normal(0.8, 0.2, size=(3, 6)), rng.normal(0.3, 0.2, size=(4, 6))
    d, lo, hi = bootstrap_difference_ci(x, y)
    assert d == pytest.approx(iqm(x) - iqm(y)) and lo <= d <= hi
    assert bootstrap_difference_ci(x, y) == (d, lo, hi)  # seeded
    # Against a constant y, the interval is stratified_bootstrap_ci's: the same resamples of x.
    assert bootstrap_difference_ci(x, np.zeros((2, 6)))[1:] == pytest.approx(stratified_bootstrap_ci(x, iqm))
    # Not paired: an agent against a copy of itself gets an interval around 0, not a point at 0.
    same, slo, shi = bootstrap_difference_ci(x, x.copy())
    assert same == 0.0 and slo < 0 < shi


@pytest.mark.parametrize("nx, ny", [(3, 3), (2, 4), (1, 3)])
def test_improvement_interval_resamples_all_at_once_as_it_would_one_at_a_time(nx, ny):
    from mtbench.report.build import improvement_with_ci

    x, y = np.random.default_rng(3).normal(0.5, 0.3, (nx, 6)), np.random.default_rng(4).normal(0.4, 0.3, (ny, 6))
    rng, cols, boot = np.random.default_rng(0), np.arange(6), []
    for _ in range(1000):
        xi = x[rng.integers(0, nx, (nx, 6)), cols]
        boot.append(probability_of_improvement(xi, y[rng.integers(0, ny, (ny, 6)), cols]))
    p, lo, hi = improvement_with_ci(x, y)
    assert p == pytest.approx(probability_of_improvement(x, y))
    assert (lo, hi) == pytest.approx(tuple(np.percentile(boot, [2.5, 97.5])), rel=1e-12)


def test_improvement_of_each_is_the_same_in_chunks():
    # 40 seeds each on 30 tasks: 48,000 comparisons a resample, so chunks of 21 resamples, three of them here.
    from mtbench.report.stats import probability_of_improvement_of_each

    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(50, 40, 30)), rng.normal(size=(50, 40, 30))
    each = probability_of_improvement_of_each(x, y)
    assert each.shape == (50,)
    assert each == pytest.approx([probability_of_improvement(a, b) for a, b in zip(x, y)], rel=1e-12)
