"""The reporting rules: diverged runs count as failures, and verdicts from bootstrap intervals
and permutation tests behave on data with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from okbc.experiments import Experiment
from okbc.experiments.results import Results, failure_steps
from okbc.experiments.statistics import (
    compare,
    curve_band,
    decimals_for,
    impute_failures,
    mean_interval,
)


def results(steps, task="mountain_car", settings=None):
    exp = Experiment(task=task, basis="fourier", settings=settings or {"max_steps": 500})
    return Results(exp, {"steps": np.asarray(steps, float)}, None, {})


def test_a_diverged_run_counts_as_failed_at_the_step_cap():
    steps = np.array([[200.0, 150.0, 120.0], [180.0, np.nan, np.nan]])  # run 1 diverged
    result = results(steps)
    assert result.failure_steps == 500.0
    np.testing.assert_array_equal(result.scored()[1], [180.0, 500.0, 500.0])
    np.testing.assert_array_equal(result.steps, steps)  # the raw records are untouched
    assert result.per_run_mean()[1] == pytest.approx((180 + 1000) / 3)
    # dropping the diverged run instead would have flattered the method
    assert result.per_run_mean().mean() > np.nanmean(steps[0])


def test_where_longer_is_better_a_diverged_run_scores_zero():
    result = results([[50.0, np.nan]], task="cartpole", settings={"max_steps": 500})
    assert result.failure_steps == 0.0
    np.testing.assert_array_equal(result.scored(), [[50.0, 0.0]])


def test_the_rlglue_cap_is_the_failure_value():
    exp = Experiment(task="acrobot", basis="fourier")
    assert failure_steps(exp) == 10_000.0
    assert failure_steps(Experiment(task="acrobot", basis="fourier", variant="gymnasium")) == 500


def test_impute_failures_changes_only_missing_values():
    values = np.array([1.0, np.nan, np.inf, 3.0])
    np.testing.assert_array_equal(impute_failures(values, 9.0), [1.0, 9.0, 9.0, 3.0])


def test_clearly_different_methods_are_supported_and_contradicted():
    rng = np.random.default_rng(0)
    fast, slow = rng.normal(100, 10, 10), rng.normal(200, 10, 10)
    result = compare(fast, slow, higher_is_better=False)
    assert result.verdict == "supported"
    assert result.ci[1] < 0 and result.p_value < 0.01 and result.cliffs_delta == -1.0
    assert compare(slow, fast, higher_is_better=False).verdict == "contradicted"
    assert compare(fast, slow, higher_is_better=True).verdict == "contradicted"
    assert "permutation" in result.test and "bootstrap" in result.test


def test_identical_methods_are_not_shown():
    rng = np.random.default_rng(1)
    a = rng.normal(100, 10, 10)
    result = compare(a, a.copy(), higher_is_better=False)
    assert result.verdict == "not shown"
    assert result.ci[0] < 0 < result.ci[1] and result.p_value > 0.9
    assert result.cliffs_delta == 0.0


def test_one_heavy_tailed_outlier_does_not_make_a_verdict():
    """Two samples of one distribution, one of them with a run that failed: the mean
    difference is large, but it rests on one run, and neither the bootstrap nor the
    permutation test makes it a verdict."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(120, 10, 10), rng.normal(120, 10, 10)
    b[0] = 10_000.0  # one run of the other method failed
    result = compare(a, b, higher_is_better=False)
    assert result.verdict == "not shown"
    assert result.p_value > 0.05
    assert result.ci_width > 1_000  # said in the report as the power caveat


def test_mean_interval_contains_the_mean_and_is_seeded():
    values = np.random.default_rng(2).lognormal(5, 1, 10)
    mean, (low, high) = mean_interval(values)
    assert low < mean < high
    assert mean_interval(values) == (mean, (low, high))  # same data, same report
    assert mean_interval(np.full(5, 7.0)) == (7.0, (7.0, 7.0))
    with pytest.raises(ValueError, match="finite per-run values"):
        mean_interval(np.array([1.0, np.nan]))


def test_curve_band_brackets_the_mean_per_episode():
    values = np.random.default_rng(3).normal(100, 20, (10, 30))
    mean, low, high = curve_band(values)
    assert mean.shape == low.shape == (30,)
    assert (low <= mean).all() and (mean <= high).all() and (high - low).min() > 0


@pytest.mark.parametrize(
    ("values", "decimals"),
    [((-396.0, -410.0, -385.0), 0), ((-0.6, -0.7, -0.5), 3), ((-1.0, -0.99), 2), ((12.3,), 1),
     ((0.0,), 2), ((float("nan"), 5.0), 2), ((-34_093.0,), 0), ((1e-9,), 3)],
)  # fmt: skip
def test_decimals_show_the_largest_value_with_three_significant_digits(values, decimals):
    assert decimals_for(*values) == decimals


@pytest.mark.parametrize("axis", [-1, 0, None])
def test_iqm_is_scipys_trimmed_mean_at_a_quarter(axis):
    from scipy import stats

    from okbc.experiments.statistics import iqm

    values = np.round(np.random.default_rng(1).normal(size=(7, 9)), 1)  # ties included
    np.testing.assert_allclose(
        iqm(values, axis=axis), stats.trim_mean(values, 0.25, axis=axis), rtol=0, atol=1e-12
    )
