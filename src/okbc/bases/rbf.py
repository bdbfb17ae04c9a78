"""Gaussian radial basis functions on a regular grid (Sutton & Barto 2018, Section 9.5.5).

For states scaled to [0, 1]^d, ``n_centers`` centres per dimension at 0, 1/(n - 1), ..., 1
(the grid's product: n^d centres), each with the isotropic Gaussian

    phi_i(s) = exp(-||s - c_i||^2 / (2 width^2)),

with one weight vector per action, as for the Fourier basis (feature ``a * B + i`` is centre i
of action a's block). ``normalized=True`` divides each feature by the sum over the centres
(normalised RBFs: the features sum to 1, a smooth partition of unity).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from okbc import _vecmath as vecmath
from okbc._jit import njit
from okbc.bases.base import (
    BasisKernels,
    FixedBasis,
    check_feature_count,
    fixed_adapt,
    fixed_grow,
    list_all,
)
from okbc.validation import check_bool, check_in_range, check_int


@njit(cache=True)
def gaussian(by_dimension, i, s, inverse_two_variance):
    """Centre i's Gaussian at s, the squared distance summed over the dimensions in order."""
    distance = 0.0
    for d in range(s.shape[0]):
        diff = s[d] - by_dimension[d, i]
        distance += diff * diff
    return vecmath.exp(-distance * inverse_two_variance)


@njit(cache=True)
def gaussians(by_dimension, s, inverse_two_variance, values):
    """Every centre's Gaussian at s into ``values``, in passes along the block that vectorise,
    with the same sums in the same order as :func:`gaussian`'s (so the same bits): the squared
    distances one dimension at a time, then the exponentials."""
    for i in range(values.shape[0]):
        diff = s[0] - by_dimension[0, i]
        values[i] = diff * diff
    for d in range(1, s.shape[0]):
        for i in range(values.shape[0]):
            diff = s[d] - by_dimension[d, i]
            values[i] += diff * diff
    for i in range(values.shape[0]):
        values[i] = vecmath.exp(-values[i] * inverse_two_variance)


@njit(cache=True)
def normalizer(values, normalized):
    """The sum over the centres, in order, when normalised (1 if it is 0), else 1."""
    if not normalized:
        return 1.0
    total = 0.0
    for i in range(values.shape[0]):
        total += values[i]
    return total if total > 0.0 else 1.0


@njit(cache=True)
def features(state, n, s, phi, active):
    """Every feature is active; only action a's block of phi(s, a) is ever written, the rest
    stays 0."""
    by_dimension, values, constants = state
    c = constants[0]
    block = values.shape[0]
    gaussians(by_dimension, s, c.inverse_two_variance, values)
    total = normalizer(values, c.normalized)
    list_all(active, n)
    for a in range(phi.shape[1]):
        for i in range(block):
            phi[a * block + i, a] = values[i] / total


@njit(cache=True)
def refresh(state, j, s, phi, active):
    by_dimension, values, constants = state
    c = constants[0]
    a, i = divmod(j, values.shape[0])
    total = 1.0
    if c.normalized:
        gaussians(by_dimension, s, c.inverse_two_variance, values)
        total = normalizer(values, True)
    phi[j] = 0.0
    phi[j, a] = gaussian(by_dimension, i, s, c.inverse_two_variance) / total


CONSTANT_FIELDS = np.dtype([("inverse_two_variance", np.float64), ("normalized", np.bool_)])


class RBF(FixedBasis):
    """Gaussian radial basis functions on a regular grid over the scaled state, per action.

    Parameters
    ----------
    n_centers : int >= 2, default 5
        Centres per dimension, evenly spaced over [0, 1] (n_centers^d per action).
    width : float > 0 or None, default None
        Standard deviation of each Gaussian in scaled units; ``None`` takes the grid spacing,
        1 / (n_centers - 1).
    normalized : bool, default False
        Divide the features by their sum over the centres (normalised RBFs).
    state_bounds : sequence of (low, high) pairs or None
        Bounds that scale states to [0, 1]; ``None`` takes the observation space's, which must
        then be finite.
    """

    default_alpha = 0.05
    name = "rbf"
    title = "RBF"
    kernels = BasisKernels(features, refresh, fixed_adapt, fixed_grow)

    label_settings = ("n_centers", "normalized")

    @classmethod
    def label(cls, settings: dict[str, Any]) -> str:
        normalized = "normalised " if settings.get("normalized") else ""
        return f"{normalized}RBF {settings.get('n_centers', 5)} per dimension"

    def __init__(
        self,
        n_centers: int = 5,
        width: float | None = None,
        normalized: bool = False,
        state_bounds=None,
    ) -> None:
        super().__init__(state_bounds)
        self.n_centers = check_int("n_centers", n_centers, 2)
        self.width = (
            None if width is None else check_in_range("width", width, 0.0, math.inf, low_open=True)
        )
        self.normalized = check_bool("normalized", normalized)

    def _allocate(self) -> None:
        count = self.n_centers**self.n_dims * self.n_actions
        check_feature_count(
            f"RBF(n_centers={self.n_centers}) in {self.n_dims} dimensions",
            count,
            "use fewer centres",
        )
        axis = np.linspace(0.0, 1.0, self.n_centers)
        self.centres = np.array(list(itertools.product(axis, repeat=self.n_dims)))
        width = self.width if self.width is not None else 1.0 / (self.n_centers - 1)
        constants = np.zeros(1, dtype=CONSTANT_FIELDS)
        constants["inverse_two_variance"] = 1.0 / (2.0 * width * width)
        constants["normalized"] = self.normalized
        # one row per dimension, for the passes along the block; and the passes' scratch
        self.state = (np.ascontiguousarray(self.centres.T), np.zeros(len(self.centres)), constants)
        self.n_features = self.centres.shape[0] * self.n_actions

    def get_params(self) -> dict[str, Any]:
        bounds = None if self.state_bounds is None else self.state_bounds.tolist()
        return {
            "n_centers": self.n_centers,
            "width": self.width,
            "normalized": self.normalized,
            "state_bounds": bounds,
        }
