"""The report's statistics: definitions on small examples, and agreement with the rliable package."""

import numpy as np
import pytest

from mtbench.report.stats import iqm, mean, mean_band, probability_of_improvement, stratified_bootstrap_ci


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
