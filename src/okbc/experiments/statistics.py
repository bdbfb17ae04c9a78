"""The statistics behind okbc's reports: one implementation for every table and verdict.

Per-run means of reinforcement-learning curves are heavy-tailed (a run that fails to learn
costs a hundred times one that learns), so intervals and tests make no normality assumption:

* :func:`mean_interval`: the mean over runs with a bootstrap 95% interval (BCa, 10,000
  resamples, seeded; the percentile interval where BCa is undefined, as when every run has the
  same value);
* :func:`iqm_interval`: the interquartile mean with its bootstrap interval, beside the mean;
* :func:`proportion_interval`: a rate (runs that collapsed) with its exact binomial interval;
* :func:`detectable_difference`: the smallest difference a block of runs resolves (its power);
* :func:`compare`: two methods' per-run means: the difference of means with its bootstrap 95%
  interval, a two-sided permutation test of equal means (10,000 resamples, seeded), Cliff's
  delta as the effect size, and the verdict on a claim that one method is better (both the
  interval and the test must agree).

A diverged run is a failure, not a missing value: :func:`impute_failures` is the one reporting
rule that turns its missing episodes into the worst value the metric allows (see
:meth:`okbc.experiments.results.Results.scored`); the raw records keep ``nan``.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

RESAMPLES = 10_000
CONFIDENCE = 0.95
SEED = 12345  # every interval and test is seeded: the same data give the same report
ALPHA = 0.05  # the permutation test's level
TEST_NAME = (
    f"bootstrap {CONFIDENCE:.0%} CI of the difference of means (BCa, {RESAMPLES:,} resamples) "
    f"and two-sided permutation test ({RESAMPLES:,} resamples, level {ALPHA}) on per-run means"
)


def impute_failures(values: np.ndarray, failure: float) -> np.ndarray:
    """``values`` with every non-finite entry (a diverged run's missing episodes) set to
    ``failure``."""
    values = np.asarray(values, dtype=float)
    return np.where(np.isfinite(values), values, failure)


def _difference(x, y, axis=-1):
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def _interval(data: tuple, statistic) -> tuple[float, float]:
    """A bootstrap interval: BCa, else percentile where BCa is undefined, else the point."""
    from scipy import stats  # imported here: 1-2 s that okbc run needs only here

    point = float(statistic(*data))
    if all(np.ptp(d) == 0 for d in data):
        return point, point  # no spread: every resample gives the same value
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a degenerate BCa is handled below
            result = stats.bootstrap(
                data,
                statistic,
                n_resamples=RESAMPLES,
                confidence_level=CONFIDENCE,
                method=method,
                vectorized=True,
                random_state=np.random.default_rng(SEED),
            )
        low, high = result.confidence_interval
        if np.isfinite(low) and np.isfinite(high):
            return float(low), float(high)
    return point, point


def mean_interval(values: np.ndarray) -> tuple[float, tuple[float, float]]:
    """(mean, (low, high)): the mean of per-run values and its bootstrap 95% interval."""
    values = np.asarray(values, dtype=float)
    if values.size == 0 or not np.isfinite(values).all():
        raise ValueError(f"mean_interval needs finite per-run values, got {values!r}")
    if values.size == 1:
        return float(values[0]), (float("nan"), float("nan"))
    return float(values.mean()), _interval((values,), lambda x, axis=-1: np.mean(x, axis=axis))


def iqm(values, axis=-1):
    """The interquartile mean: the mean of the middle half (rliable's, scipy's trim_mean at
    0.25, over every value with ``axis=None``): robust to the rare collapsed run that moves a
    mean. In numpy alone: rliable's bootstraps call it thousands of times per method, and
    scipy's checks on every call cost far more than the number."""
    values = np.asarray(values, dtype=float)
    if axis is None:
        values, axis = values.ravel(), 0
    ranked = np.sort(values, axis=axis)
    n = ranked.shape[axis]
    cut = int(0.25 * n)
    return np.mean(np.take(ranked, np.arange(cut, n - cut), axis=axis), axis=axis)


def iqm_interval(values: np.ndarray) -> tuple[float, tuple[float, float]]:
    """(IQM, (low, high)): the interquartile mean of per-run values and its bootstrap 95%
    interval (one task's runs are its only stratum: rliable's stratified bootstrap there)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0 or not np.isfinite(values).all():
        raise ValueError(f"iqm_interval needs finite per-run values, got {values!r}")
    if values.size == 1:
        return float(values[0]), (float("nan"), float("nan"))
    return float(iqm(values)), _interval((values,), iqm)


POWER = 0.8  # the power at which a block's detectable difference is stated


def detectable_difference(a: np.ndarray, b: np.ndarray) -> float:
    """The smallest difference of means that a two-sided test at level :data:`ALPHA` finds
    with probability :data:`POWER` on samples of these sizes and spreads: (z_(1-alpha/2) +
    z_power) times the standard error of the difference (a normal approximation to the mean's
    distribution, as for any power figure; the tests themselves are the bootstrap's and the
    permutation's)."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if min(a.size, b.size) < 2:
        return float("nan")
    z = stats.norm.ppf(1 - ALPHA / 2) + stats.norm.ppf(POWER)
    return float(z * np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size))


def proportion_interval(count: int, n: int) -> tuple[float, float]:
    """The exact (Clopper-Pearson) 95% interval of a rate seen ``count`` times in ``n``: its
    lower end is above 0 as soon as it is seen once."""
    from scipy import stats

    if n == 0:
        return float("nan"), float("nan")
    ci = stats.binomtest(int(count), int(n)).proportion_ci(CONFIDENCE, method="exact")
    return float(ci.low), float(ci.high)


def conservative_bound(values: np.ndarray, higher_is_better: bool) -> float:
    """The bound of the mean's bootstrap 95% interval on the bad side, signed so that lower is
    better: the tuning criterion. A setting must be good on every tuning seed, not on average;
    the best mean alone favours settings on the edge of stability."""
    return bad_side_bound(*mean_interval(values), higher_is_better)


def bad_side_bound(mean: float, interval: tuple[float, float], higher_is_better: bool) -> float:
    """:func:`conservative_bound` of an interval already computed by :func:`mean_interval`."""
    low, high = interval
    if not np.isfinite(low):  # one run: no interval
        low = high = mean
    return -low if higher_is_better else high


def interval_text(mean: float, interval: tuple[float, float], digits: int = 0) -> str:
    """``mean [low, high]`` as the reports print it, with ``digits`` decimals (the mean alone
    without an interval)."""
    low, high = interval
    if not np.isfinite(low):
        return f"{mean:,.{digits}f}"
    return f"{mean:,.{digits}f} [{low:,.{digits}f}, {high:,.{digits}f}]"


def decimals_for(*values: float, significant: int = 3) -> int:
    """Decimals that show the largest of ``values`` with ``significant`` digits (none past
    the point for 100 and more): returns of -0.6 a run and of -10,000 in one table."""
    largest = max((abs(v) for v in values if np.isfinite(v)), default=0.0)
    if largest == 0.0:
        return significant - 1
    return int(np.clip(significant - 1 - np.floor(np.log10(largest)), 0, significant))


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down adjustment of p-values for a family of tests (Holm 1979): it keeps the
    chance of any false rejection in the family at the level, with no assumption on how the
    tests depend on one another."""
    order = np.argsort(p_values, kind="stable")
    m = len(p_values)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted.tolist()


def curve_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of (runs, episodes) ``values``: the mean over runs and a bootstrap 95%
    percentile band (the figures' shading; BCa per episode would cost far more)."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    mean = values.mean(axis=0)
    if values.shape[0] < 2:
        return mean, mean, mean
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # episodes where every run agrees
        result = stats.bootstrap(
            (values,),
            lambda x, axis=-1: np.mean(x, axis=axis),
            n_resamples=RESAMPLES,
            confidence_level=CONFIDENCE,
            method="percentile",
            vectorized=True,
            axis=0,
            random_state=np.random.default_rng(SEED),
        )
    low, high = result.confidence_interval
    return mean, np.where(np.isfinite(low), low, mean), np.where(np.isfinite(high), high, mean)


@dataclasses.dataclass(frozen=True)
class Comparison:
    """Method a against method b on per-run means (``a`` minus ``b``)."""

    difference: float
    ci: tuple[float, float]
    p_value: float
    cliffs_delta: float  # P(a > b) - P(a < b) over pairs of runs
    verdict: str  # on the claim "a is better than b": supported, contradicted or not shown
    test: str = TEST_NAME

    @property
    def ci_width(self) -> float:
        return self.ci[1] - self.ci[0]


def compare(a: np.ndarray, b: np.ndarray, higher_is_better: bool) -> Comparison:
    """The claim "a is better than b": **supported** when the bootstrap 95% interval of
    mean(a) - mean(b) lies entirely on a's better side and the permutation test rejects equal
    means at the 5% level, **contradicted** when both say the opposite, else **not shown**.

    Both are asked because with ten heavy-tailed runs either alone can be swayed by one run: a
    BCa interval can end just short of 0 while the permutation p is 0.3.
    """
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if min(a.size, b.size) < 2 or not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("compare needs at least two finite per-run values on each side")
    difference = float(_difference(a, b))
    low, high = _interval((a, b), _difference)
    if np.ptp(np.concatenate([a, b])) == 0:
        p_value = 1.0
    else:
        p_value = float(
            stats.permutation_test(
                (a, b),
                _difference,
                permutation_type="independent",
                alternative="two-sided",
                n_resamples=RESAMPLES,
                vectorized=True,
                random_state=np.random.default_rng(SEED),
            ).pvalue
        )
    u = stats.mannwhitneyu(a, b, alternative="two-sided").statistic
    cliffs_delta = float(2.0 * u / (a.size * b.size) - 1.0)
    better, worse = (low > 0, high < 0) if higher_is_better else (high < 0, low > 0)
    significant = p_value < ALPHA
    verdict = (
        "supported"
        if better and significant
        else "contradicted"
        if worse and significant
        else "not shown"
    )
    return Comparison(difference, (low, high), p_value, cliffs_delta, verdict)
