r"""The Fourier basis of Konidaris, Osentoski & Thomas (AAAI 2011): the paper's baseline.

For states scaled to $[0, 1]^d$, the order-$n$ basis has one feature per integer vector
$c \in \{0, \dots, n\}^d$, $(n + 1)^d$ in all (O(3): 16 in 2-D, 256 in 4-D):

$$\phi_c(s) = \cos(\pi\, c \cdot s)$$

with one weight vector per action, $Q(s, a) = w_a^\top \phi(s)$. Feature ``a * B + i`` is
feature i of action a's block (B = (n + 1)^d), so phi(s, a) is phi(s) in block a and zero elsewhere.
The cosine is :func:`okbc._vecmath.cospi`, cos(pi x) with an exact reduction (within 2 ulp;
the C library's ``cos(pi * x)`` rounds pi x first and is off by up to 4e4 ulp), in a pass over
the block that vectorises.

Two step-size forms, ``step_scaling``:

* ``"norm"`` (default): each feature learns with step size alpha / ||c|| (alpha for c = 0), as
  Konidaris et al. recommend (Sutton & Barto 2nd ed., Section 9.5.2), and as RL-Library's
  Fourier agent does from its October 2012 revision on (after the paper).
* ``"none"``: every feature learns with alpha, unscaled: RL-Library's "Sarsa Lambda Fourier
  Basis" agent as it stood in 2009-2010, before the paper (with alpha = 0.01, epsilon = 0.01,
  lambda = 0.9, gamma = 1 and order 3 on the agent, it is the baseline the paper could have run).
"""

from __future__ import annotations

import itertools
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
from okbc.validation import check_choice, check_int

STEP_SCALINGS = ("norm", "none")


@njit(cache=True)
def cosine(by_dimension, i, s):
    """cos(pi c_i . s), the dot product summed over the dimensions in order."""
    dot = 0.0
    for d in range(s.shape[0]):
        dot += by_dimension[d, i] * s[d]
    return vecmath.cospi(dot)


@njit(cache=True)
def features(state, n, s, phi, active):
    """Every feature is active; only action a's block of phi(s, a) is ever written, the rest
    stays 0. In passes along the block, each a loop that vectorises: the dot products, one
    dimension at a time (the same sums in the same order as :func:`cosine`'s), the cosines, the
    features."""
    by_dimension, values = state
    block = values.shape[0]
    list_all(active, n)
    for i in range(block):
        values[i] = by_dimension[0, i] * s[0]
    for d in range(1, s.shape[0]):
        for i in range(block):
            values[i] += by_dimension[d, i] * s[d]
    for i in range(block):
        values[i] = vecmath.cospi(values[i])
    for a in range(phi.shape[1]):
        for i in range(block):
            phi[a * block + i, a] = values[i]


@njit(cache=True)
def refresh(state, j, s, phi, active):
    a, i = divmod(j, state[1].shape[0])
    phi[j] = 0.0
    phi[j, a] = cosine(state[0], i, s)


def coefficient_matrix(order: int, n_dims: int) -> np.ndarray:
    """Every integer vector in {0..order}^n_dims, one per row, in lexicographic order."""
    return np.array(list(itertools.product(range(order + 1), repeat=n_dims)), dtype=np.float64)


class Fourier(FixedBasis):
    """Full Fourier basis of order ``order`` over the scaled state, one block per action.

    Parameters
    ----------
    order : int >= 0, default 3
        (order + 1)^d features per action (the paper's baseline is O(3)).
    step_scaling : {"norm", "none"}, default "norm"
        Per-feature step sizes alpha / ||c|| (Konidaris et al.), or alpha for every feature
        (RL-Library's 2009 agent); see the module docstring.
    state_bounds : sequence of (low, high) pairs or None
        Bounds that scale states to [0, 1]; ``None`` takes the observation space's, which must
        then be finite.
    """

    default_alpha = 0.01  # RL-Library's Fourier SARSA(lambda) agent
    name = "fourier"
    title = "Fourier"
    kernels = BasisKernels(features, refresh, fixed_adapt, fixed_grow)

    label_settings = ("order", "step_scaling")

    @classmethod
    def label(cls, settings: dict[str, Any]) -> str:
        unscaled = ", unscaled α" if settings.get("step_scaling") == "none" else ""
        return f"O({settings.get('order', 3)}) Fourier{unscaled}"

    def __init__(self, order: int = 3, step_scaling: str = "norm", state_bounds=None) -> None:
        super().__init__(state_bounds)
        self.order = check_int("order", order, 0)
        self.step_scaling = check_choice("step_scaling", step_scaling, STEP_SCALINGS)

    def _allocate(self) -> None:
        count = (self.order + 1) ** self.n_dims * self.n_actions
        check_feature_count(
            f"Fourier(order={self.order}) in {self.n_dims} dimensions", count, "lower the order"
        )
        self.coefficients = coefficient_matrix(self.order, self.n_dims)
        # one row per dimension, for the passes along the block; and the passes' scratch
        self.state = (np.ascontiguousarray(self.coefficients.T), np.zeros(len(self.coefficients)))
        self.n_features = self.coefficients.shape[0] * self.n_actions

    def step_scale(self) -> np.ndarray:
        if self.step_scaling == "none":
            return np.ones(self.n_features)
        norms = np.linalg.norm(self.coefficients, axis=1)
        per_block = 1.0 / np.where(norms == 0.0, 1.0, norms)
        return np.tile(per_block, self.n_actions)

    def get_params(self) -> dict[str, Any]:
        bounds = None if self.state_bounds is None else self.state_bounds.tolist()
        return {"order": self.order, "step_scaling": self.step_scaling, "state_bounds": bounds}
