r"""Online clustering of states, with one weight per (centre, action): okbc's own online basis.

The paper clusters state-action pairs, and its action kernel (p = 0.8 for the creating action,
0.1 for the others with M = 3, below k_min = 0.5) means that a cluster is only ever adapted by
the action that created it: each action's Q-function gets clusters of its own and the state
space is covered M times over. Here the clusters live in state space alone and every action
reads them, as Fourier and tile coding features do: a Gaussian per centre $c_j$,

$$K_j(s) = \exp\left(-\sum_d \frac{(s_d - c_{jd})^2}{2\, \mathrm{width}_d^2}\right),$$

$\phi(s, a) = K(s)$ in action $a$'s block and 0 elsewhere (feature $j M + a$), and

$$Q(s, a) = \sum_j w_{j,a} K_j(s)$$

(``normalized``: divided by $\sum_j K_j(s)$).

A visited state whose best kernel is below ``k_min`` becomes a centre (with its M features);
otherwise, with ``eta`` > 0, the winning centre moves towards it, c += eta K (s - c). Each
ingredient is an option so that an ablation is a sweep:

* ``width`` per dimension: one isotropic width is too coarse or too fine on Acrobot, whose
  velocities span less of their bounds than its angles;
* ``k_min``: how densely the visited states are covered (the basis's size is set by the
  region the agent visits and the width, not by the number of steps);
* ``eta``: whether centres follow the visits (the paper's Eq. 13) or stay where created;
* ``normalized``: features summing to 1 (a partition of unity), so that ``new_weight="q"``
  keeps Q(s, .) unchanged at the state that creates a centre; with raw Gaussians a new centre's
  zero weights keep Q unchanged everywhere;
* ``prior_mass`` m0 (normalised kernels): a prior of that kernel mass at Q = 0 beside the
  centres, $Q(s, a) = \sum_j w_{j,a} K_j(s) / (m_0 + \sum_j K_j(s))$. Far from every centre Q falls
  to 0, which with rewards below 0 looks better than any visited state (raw kernels' optimism,
  which Mountain Car needs); where centres cover a state, Q is their weighted mean
  (normalised kernels' continuity, which Acrobot and Cart-Pole need); the optimism fades as
  the covering mass grows past m0. With ``new_weight="q"`` a new centre still leaves Q(s, .)
  unchanged where it is created;
* the learner's ``normalize_alpha`` (alpha / phi^T phi), which keeps the step stable while the
  features' norm changes as centres appear.

With one level, ``eta=0``, raw kernels and ``width = 1 / (resolution * sqrt(2))`` it is rlpy's
``NonparametricLocalBases`` (a Gaussian of width range / resolution, no 1/2 in its exponent,
added where every feature is below ``max_similarity`` = ``k_min``, new weights 0):
``tests/test_state_clustering.py`` runs the two side by side.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from okbc import _vecmath as vecmath
from okbc._jit import njit
from okbc.bases.base import (
    MAX_FEATURES,
    BasisKernels,
    UnitBasis,
    check_widths,
    grow_rows,
    list_nonzero,
    list_row,
    widths_param,
    widths_per_dimension,
)
from okbc.validation import check_bool, check_choice, check_in_range, check_int

NEW_WEIGHTS = ("continuous", "zero", "q")
MAX_LEVELS = 8  # widths up to 128 times the finest
# No warning below this many centres; above it, more than one per two steps is a runaway.
RUNAWAY_CENTRES = 10_000
# The kernels receive the state as a plain tuple, read through these indices.
# KERNELS is the features pass's scratch: K_j(s) per centre, never saved.
CONSTANTS, INVERSE_TWO_VARIANCE, CENTRES, LEVEL, IN_USE, KERNELS = range(6)
LEARNED = ("centres", "level")  # what save() stores; the rest is rebuilt
CONSTANT_FIELDS = np.dtype(
    [
        ("k_min", np.float64),
        ("eta", np.float64),
        ("normalized", np.bool_),
        ("prior_mass", np.float64),
        ("max_centres", np.int64),
        ("n_actions", np.int64),
    ]
)


@njit(cache=True)
def kernel(state, s, j):
    """K_j(s), the unnormalised Gaussian of centre j (with its level's widths)."""
    centres, inverse_two_variance = state[CENTRES], state[INVERSE_TWO_VARIANCE]
    level = state[LEVEL][j]
    q = 0.0
    for d in range(s.shape[0]):
        diff = s[d] - centres[j, d]
        q += diff * diff * inverse_two_variance[level, d]
    return vecmath.exp(-q)


@njit(cache=True)
def normalizer(state, s):
    """prior_mass + sum_j K_j(s) over the centres in use when normalised (1 if that is 0),
    else 1: the divisor of every feature at s."""
    if not state[CONSTANTS][0].normalized:
        return 1.0
    total = state[CONSTANTS][0].prior_mass
    for j in range(state[IN_USE][0]):
        total += kernel(state, s, j)
    return total if total > 0.0 else 1.0


@njit(cache=True)
def features(state, n, s, phi, active):
    """Centre j's kernel in row j * n_actions + a for action a (its only non-zero entry, the
    only one ever written); the rows of the centres whose kernel is not 0 are active, or every
    row when most are. In passes along the centres, each a loop that vectorises: the distances,
    one dimension at a time (the same sums in the same order as :func:`kernel`'s), the kernels,
    the features."""
    n_actions = phi.shape[1]
    m = n // n_actions
    centres, inverse_two_variance = state[CENTRES], state[INVERSE_TWO_VARIANCE]
    level, values = state[LEVEL], state[KERNELS]
    for j in range(m):
        diff = s[0] - centres[j, 0]
        values[j] = diff * diff * inverse_two_variance[level[j], 0]
    for d in range(1, s.shape[0]):
        for j in range(m):
            diff = s[d] - centres[j, d]
            values[j] += diff * diff * inverse_two_variance[level[j], d]
    total = state[CONSTANTS][0].prior_mass
    for j in range(m):
        values[j] = vecmath.exp(-values[j])
    for j in range(m):
        total += values[j]
    divide = state[CONSTANTS][0].normalized and total > 0.0
    for j in range(m):
        value = values[j] / total if divide else values[j]
        for a in range(n_actions):
            phi[j * n_actions + a, a] = value
    list_nonzero(active, values, m, n_actions)


@njit(cache=True)
def refresh(state, f, s, phi, active):
    j, a = divmod(f, phi.shape[1])
    phi[f] = 0.0
    phi[f, a] = kernel(state, s, j) / normalizer(state, s)
    if phi[f, a] != 0.0:
        list_row(active, f)


@njit(cache=True)
def adapt(state, n, s, a, phi_s, active_s, td_error):
    """Create a centre at s in the coarsest level where none of the level's kernels reaches
    k_min (one centre per visit, so that doubling always leaves room for it); with eta > 0,
    move every other level's winner towards s. Returns the range of features that changed:
    normalised features all change when any centre does."""
    c = state[CONSTANTS][0]
    centres, level, in_use = state[CENTRES], state[LEVEL], state[IN_USE]
    n_actions = phi_s.shape[1]
    m = n // n_actions
    created = False
    first, last = n, 0
    for lv in range(state[INVERSE_TWO_VARIANCE].shape[0] - 1, -1, -1):  # coarsest first
        winner, best = -1, -1.0
        for j in range(m):  # the largest feature is the largest kernel, normalised or not
            if level[j] == lv and phi_s[j * n_actions + a, a] > best:
                winner, best = j, phi_s[j * n_actions + a, a]
        k = kernel(state, s, winner) if winner >= 0 else 0.0
        if k < c.k_min and not created and m < c.max_centres:
            centres[m] = s
            level[m] = lv
            in_use[0] = m + 1
            created = True
        elif c.eta > 0.0 and winner >= 0:
            rate = c.eta * k
            for d in range(s.shape[0]):
                centres[winner, d] += rate * (s[d] - centres[winner, d])
            first = min(first, winner * n_actions)
            last = max(last, (winner + 1) * n_actions)
    n_new = n + n_actions if created else n
    if created:
        last = n_new
    if last <= first:
        return n_new, 0, 0
    if c.normalized:  # the normaliser changed: every feature did
        return n_new, 0, n_new
    return n_new, first, last


@njit(cache=True)
def grow(state, capacity):
    centres = capacity // state[CONSTANTS][0].n_actions
    return (
        state[CONSTANTS],
        state[INVERSE_TWO_VARIANCE],
        grow_rows(state[CENTRES], centres, 0.0),
        grow_rows(state[LEVEL], centres, 0),
        state[IN_USE],
        grow_rows(state[KERNELS], centres, 0.0),
    )


class StateClustering(UnitBasis):
    """Online clustering of states with per-action weights (see the module docstring).

    Parameters
    ----------
    width : float or sequence of floats > 0, default 0.05
        Standard deviation of the finest level's Gaussians, per state dimension, as a
        fraction of that dimension's range (states are scaled to [0, 1]).
    levels : int >= 1, default 3
        Resolutions: level l's centres have widths ``width * 2**l``; each level covers the
        visited states on its own, coarsest first, and Q sums them all (coarse levels
        generalise in the first episodes, fine ones resolve the value function later, as
        tilings of several sizes would).
    k_min : float in (0, 1], default 0.5
        A visited state whose best kernel value is below this becomes a centre: with the
        default, no visited state is further than 1.18 widths from a centre.
    eta : float in [0, 1), default 0.0
        Rate at which the winning centre moves towards a visited state (the paper's Eq. 13,
        weighted by the kernel); 0 keeps centres where they were created.
    normalized : bool, default False
        Divide the features by the sum of the kernels (a partition of unity).
    new_weight : {"continuous", "zero", "q"}, default "continuous"
        The weights of a new centre's features: 0, or the current Q(s, a) of each action at the
        creating state s. ``"continuous"`` takes the one that leaves Q(s, .) unchanged: 0 with
        raw kernels (Q then changes nowhere; with rewards below 0, states beyond the centres
        look better than any visited one, which drives exploration), Q(s, a) when normalised
        (new states inherit their neighbours' values: no optimism).
    max_centres : int >= 1 or None, default None
        Cap on the centres; at the cap, states adapt the winner instead. ``None`` allows as
        many as okbc's limit of features allows.
    state_bounds : sequence of (low, high) pairs or None
        Bounds that scale states to [0, 1]; ``None`` takes the observation space's, which must
        then be finite.
    initial_capacity : int >= 1, default 16
        Centres allocated up front; capacity doubles as needed.
    prior_mass : float >= 0, default 0.0
        With ``normalized``: the kernel mass of a prior at Q = 0 added to the divisor, so that
        Q falls to 0 away from the centres (module docstring); 0 is a partition of unity.
    """

    default_alpha = 0.25  # the benchmark's choice on Mountain Car, with the step below
    default_normalize_alpha = True
    bounds_are_units = True  # centres form wherever states go; the bounds scale distances
    name = "state_clustering"
    title = "state clustering"

    label_settings = ("width",)

    @classmethod
    def label(cls, settings: dict[str, Any]) -> str:
        return f"{cls.title}, width {settings.get('width', 0.05)}"

    def __init__(
        self,
        width: float | list[float] = 0.05,
        levels: int = 3,
        k_min: float = 0.5,
        eta: float = 0.0,
        normalized: bool = False,
        new_weight: str = "continuous",
        max_centres: int | None = None,
        state_bounds=None,
        initial_capacity: int = 16,
        prior_mass: float = 0.0,
    ) -> None:
        super().__init__(state_bounds)
        check_widths("width", width)
        self.width = width
        self.levels = check_int("levels", levels, 1, MAX_LEVELS)
        self.k_min = check_in_range("k_min", k_min, 0.0, 1.0, low_open=True)
        self.eta = check_in_range("eta", eta, 0.0, 1.0, high_open=True)
        self.normalized = check_bool("normalized", normalized)
        self.prior_mass = check_in_range("prior_mass", prior_mass, 0.0, math.inf, high_open=True)
        if self.prior_mass and not normalized:
            raise ValueError(
                f"prior_mass={prior_mass!r} needs normalized=True: raw kernels have no divisor"
            )
        self.new_weight_rule = check_choice("new_weight", new_weight, NEW_WEIGHTS)
        # what the agent applies (okbc.agents._kernels.NEW_WEIGHT_CODES)
        continuous = "q" if normalized else "zero"
        self.new_weight = continuous if new_weight == "continuous" else new_weight
        self.max_centres = (
            None if max_centres is None else check_int("max_centres", max_centres, 1, MAX_FEATURES)
        )
        self.initial_capacity = check_int("initial_capacity", initial_capacity, 1, MAX_FEATURES)

    kernels = BasisKernels(features, refresh, adapt, grow)

    def _allocate(self) -> None:
        finest = widths_per_dimension("width", self.width, self.n_dims)
        widths = finest * (2.0 ** np.arange(self.levels))[:, None]  # (levels, n_dims)
        capacity = min(self.initial_capacity, self.unit_limit)
        constants = np.zeros(1, dtype=CONSTANT_FIELDS)
        constants["k_min"] = self.k_min
        constants["eta"] = self.eta
        constants["normalized"] = self.normalized
        constants["prior_mass"] = self.prior_mass
        constants["max_centres"] = self.unit_limit
        constants["n_actions"] = self.n_actions
        self.state = (
            constants,
            np.ascontiguousarray(1.0 / (2.0 * widths**2)),
            np.zeros((capacity, self.n_dims)),
            np.zeros(capacity, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
            np.zeros(capacity),
        )
        self.n_features = 0

    @property
    def unit_limit(self) -> int:
        """The most centres: ``max_centres``, or as many as okbc's feature limit allows."""
        return self.max_centres or MAX_FEATURES // self.n_actions

    @property
    def unit_capacity(self) -> int:
        return self.state[CENTRES].shape[0]

    def _cap_units(self, most: int) -> None:
        self.max_centres = most
        self.state[CONSTANTS]["max_centres"] = most
        if self.state[CENTRES].shape[0] > most:
            learned = {k: v[:most].copy() for k, v in self.arrays().items()}
            self.set_state(learned, self.n_features)

    def growth_warning(self, steps: int) -> str | None:
        if self.max_centres is not None or self.n_centres < RUNAWAY_CENTRES:
            return None
        if self.n_centres * 2 <= steps:
            return None
        return (
            f"StateClustering created {self.n_centres:,} centres in {steps:,} steps: "
            f"width={self.width} is probably too small for this task; set max_centres to cap them"
        )

    @property
    def n_centres(self) -> int:
        return self.units

    @property
    def centres(self) -> np.ndarray:
        """Every centre in observation units, shape (n_centres, n_dims)."""
        return self.lo + self.state[CENTRES][: self.n_centres] * self.span

    @property
    def widths(self) -> np.ndarray:
        """Every centre's standard deviations in observation units, shape (n_centres, n_dims)."""
        levels = self.state[LEVEL][: self.n_centres]
        return self.span / np.sqrt(2.0 * self.state[INVERSE_TWO_VARIANCE][levels])

    # -- plain data ----------------------------------------------------------------------------

    def get_params(self) -> dict[str, Any]:
        return {
            "width": widths_param(self.width),
            "levels": self.levels,
            "k_min": self.k_min,
            "eta": self.eta,
            "normalized": self.normalized,
            "new_weight": self.new_weight_rule,
            "max_centres": self.max_centres,
            "state_bounds": None if self.state_bounds is None else self.state_bounds.tolist(),
            "initial_capacity": self.initial_capacity,
            "prior_mass": self.prior_mass,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        return {"centres": self.state[CENTRES], "level": self.state[LEVEL]}

    def set_state(self, arrays: dict[str, np.ndarray], n_features: int) -> None:
        """Restore the centres and their levels (from :meth:`arrays`, a snapshot or a file),
        after checking them against the bound basis: numba indexes them without bounds
        checks."""
        missing = sorted(set(LEARNED) - set(arrays))
        if missing:
            raise ValueError(f"StateClustering state lacks {missing}")
        centres, level = arrays["centres"], arrays["level"]
        capacity = centres.shape[0] if centres.ndim == 2 else -1
        for name, array, dtype, shape in (
            ("centres", centres, np.float64, (capacity, self.n_dims)),
            ("level", level, np.int64, (capacity,)),
        ):
            if array.dtype != dtype or array.shape != shape or capacity < 1:
                raise ValueError(
                    f"StateClustering array {name!r} must be {np.dtype(dtype)} of shape "
                    f"{shape} with capacity >= 1, got {array.dtype} {array.shape}"
                )
        most = min(capacity, self.unit_limit) * self.n_actions
        if not 0 <= n_features <= most or n_features % self.n_actions:
            raise ValueError(
                f"StateClustering n_features={n_features} must be a multiple of "
                f"{self.n_actions} (one feature per action and centre) in [0, {most}]"
            )
        m = n_features // self.n_actions
        if not np.isfinite(centres[:m]).all():
            raise ValueError("StateClustering centres hold non-finite values")
        if ((level[:m] < 0) | (level[:m] >= self.levels)).any():
            raise ValueError(f"StateClustering levels must be in [0, {self.levels})")
        self.state = (
            *self.state[:CENTRES],
            np.ascontiguousarray(centres),
            np.ascontiguousarray(level),
            np.array([m], dtype=np.int64),
            np.zeros(capacity),
        )
        self.n_features = int(n_features)
