"""okbc's vectorisable exp and cos(pi x) against mpmath (exact to 60 digits) and libm."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from numba import njit

from okbc import _vecmath

mpmath.mp.dps = 60


@njit
def exp_pass(x, out):
    for i in range(x.shape[0]):
        out[i] = _vecmath.exp(x[i])


@njit
def cospi_pass(x, out):
    for i in range(x.shape[0]):
        out[i] = _vecmath.cospi(x[i])


@njit
def exp_one(x):
    return _vecmath.exp(x)


def ulps(values, exact) -> np.ndarray:
    """|value - exact| in units of the last place of the double nearest to exact."""
    errors = []
    for value, truth in zip(values, exact, strict=True):
        nearest = float(truth)
        unit = np.spacing(abs(nearest)) if nearest else 5e-324
        errors.append(float(abs(mpmath.mpf(float(value)) - truth) / mpmath.mpf(unit)))
    return np.array(errors)


def run(kernel, x):
    out = np.empty_like(x)
    kernel(x, out)
    return out


@pytest.mark.parametrize(
    ("low", "high"),
    # the kernels' own ranges: Gaussians take exp(-q) with q in [0, 746], and beyond
    [(-746.0, 0.0), (-30.0, 0.0), (-1.0, 1.0), (-745.5, -700.0), (0.0, 709.7)],
)
def test_exp_is_within_one_ulp_as_libm_is(low, high):
    x = np.random.default_rng(int(high - low)).uniform(low, high, 4000)
    exact = [mpmath.exp(mpmath.mpf(float(v))) for v in x]
    ours, libm = ulps(run(exp_pass, x), exact), ulps(np.exp(x), exact)
    assert ours.max() <= 1.0, (ours.max(), x[ours.argmax()])
    assert libm.max() <= 1.0  # the reference it replaces
    assert (run(exp_pass, x) == np.exp(x)).mean() > 0.8  # mostly the same bits, not all


def test_exp_at_its_edges():
    x = np.array(
        [0.0, -0.0, -745.0, -745.2, -746.0, -1e300, 709.78, 710.0, np.inf, -np.inf, 1e-300]
    )
    expected = [1.0, 1.0, 5e-324, 0.0, 0.0, 0.0, math.exp(709.78), np.inf, np.inf, 0.0, 1.0]
    assert list(run(exp_pass, x)) == expected
    assert math.isnan(run(exp_pass, np.array([np.nan]))[0])
    # subnormal results are rounded once: the same as libm's there
    tiny = np.linspace(-744.0, -709.0, 1001)
    exact = [mpmath.exp(mpmath.mpf(float(v))) for v in tiny]
    assert ulps(run(exp_pass, tiny), exact).max() <= 1.0


def test_a_vectorised_pass_and_a_single_call_give_the_same_bits():
    x = np.random.default_rng(5).uniform(-50, 5, 1000)
    assert np.array_equal(run(exp_pass, x), [exp_one(v) for v in x])


@pytest.mark.parametrize(("low", "high"), [(-12.0, 12.0), (0.0, 0.5), (0.49, 0.51), (-1e6, 1e6)])
def test_cospi_is_within_two_ulp_of_cos_pi_t(low, high):
    t = np.random.default_rng(int(high)).uniform(low, high, 4000)
    exact = [mpmath.cos(mpmath.pi * mpmath.mpf(float(v))) for v in t]
    ours = ulps(run(cospi_pass, t), exact)
    assert ours.max() <= 2.0, (ours.max(), t[ours.argmax()])
    # what it replaces rounds pi * t first: far worse near the zeros of the cosine
    if high - low > 1:
        assert ulps(np.cos(np.pi * t), exact).max() > 100


def test_cospi_is_exact_at_integers_and_half_integers():
    t = np.array([0.0, 1.0, -1.0, 2.0, 3.0, 12.0, -7.0, 0.5, 1.5, -0.5, 2.5, 0.25, -0.75])
    cos = run(cospi_pass, t)
    assert list(cos[:7]) == [1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0]
    assert list(np.abs(cos[7:11])) == [0.0] * 4
    assert cos[11] == -cos[12] == float(mpmath.cos(mpmath.pi / 4))


def test_the_cospi_coefficients_are_the_series_correctly_rounded():
    cos = [_vecmath.C0, _vecmath.C1, _vecmath.C2, _vecmath.C3, _vecmath.C4]
    sin = [_vecmath.S0, _vecmath.S1, _vecmath.S2, _vecmath.S3, _vecmath.S4]
    for k in range(5):
        assert cos[k] == float((-1) ** k * mpmath.pi ** (2 * k) / mpmath.factorial(2 * k))
        assert sin[k] == float((-1) ** k * mpmath.pi ** (2 * k + 1) / mpmath.factorial(2 * k + 1))
