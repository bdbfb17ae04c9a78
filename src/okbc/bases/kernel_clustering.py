r"""The paper's basis: online kernel-based clustering of state-action pairs (Eqs. 8-15).

Tziortziotis & Blekas, SETN 2012, Section 3. Every cluster $j$ has a prototype
$m_j = (\mu_j, \Sigma_j, p_j)$: a centroid in state space, a diagonal covariance, and a
distribution over the $M$ actions kept as counts $n_j$ ($p_{jm} = n_{jm} / \nu_j$,
$\nu_j = \sum_m n_{jm}$). A state-action pair $x = (s, a)$ is compared with a prototype
through the product kernel

$$K(x, m_j) = K_s(s, \mu_j, \Sigma_j)\, K_a(a, p_j) \qquad \text{(Eq. 9)}$$

$$K_s = \exp\left(-\tfrac{1}{2} (s - \mu_j)^\top \Sigma_j^{-1} (s - \mu_j)\right), \qquad
K_a = p_{j,a} \qquad \text{(Eqs. 10, 11)}$$

and each visited pair either creates a cluster (when the winner's kernel is below ``k_min``) or
adapts the winner $j^* = \mathrm{argmax}_j\, K(x, m_j)$ (Eq. 12):

$$\mu_{j^*} \leftarrow \mu_{j^*} + \eta K (s - \mu_{j^*}) \qquad \text{(Eq. 13)}$$

$$\Sigma_{j^*} \leftarrow \Sigma_{j^*} + \eta K \operatorname{diag}\left((s - \mu_{j^*}^{new})
(s - \mu_{j^*}^{new})^\top\right) \qquad \text{(Eq. 14)}$$

$$n_{j^*,a} \leftarrow n_{j^*,a} + 1 \qquad \text{(Eq. 15)}$$

The basis functions are the kernels themselves: $\phi_j(s, a) = K((s, a), m_j)$ (Algorithm 1,
line 12). Clustering minimises $J = \sum_i \min_j -K(x_i, m_j)$ (Eq. 8) one sample at a time.

Where the paper is silent, okbc chooses, and each choice is a parameter (see
:class:`KernelClustering`): the initial covariance, the pseudo-count total behind p = 0.8,
Eq. 14's form, state scaling, the new weight, and the order of clustering and TD update.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from okbc import _vecmath as vecmath
from okbc._jit import njit
from okbc.bases.base import (
    MAX_FEATURES,
    Basis,
    BasisKernels,
    check_widths,
    every_row,
    grow_columns,
    grow_rows,
    list_nonzero,
    list_row,
    widths_param,
    widths_per_dimension,
)
from okbc.validation import check_choice, check_in_range, check_int

# No warning below this many clusters; above it, more than one per two steps is a runaway.
RUNAWAY_CLUSTERS = 10_000
COVARIANCE_RULES = ("paper", "average")
NEW_WEIGHTS = ("random", "zero", "q")
UPDATE_ORDERS = ("cluster_first", "td_first")
# A numerical floor only: the running-average rule shrinks a variance by (1 - eta K) per visit
# and must never reach 0, where Eq. 10 would divide by it.
MIN_VARIANCE = 1e-12


class ClusterState(NamedTuple):
    """The basis's state, by field. The kernels receive it as a plain tuple (a NamedTuple costs
    about 1.5 microseconds per call from Python) and read it through the indices below."""

    constants: np.ndarray  # one element of dtype CONSTANT_FIELDS
    initial_variance: np.ndarray  # diag(Sigma_0), scaled units, (n_dims,)
    # One row per dimension, so that the distance pass runs along the clusters, where it
    # vectorises; saved files keep one row per cluster (TRANSPOSED).
    mu: np.ndarray  # centroids, (n_dims, capacity)
    variance: np.ndarray  # diagonal covariances, (n_dims, capacity)
    # 1 / variance, updated with it and rebuilt on load, never saved: the distance pass
    # multiplies instead of dividing
    precision: np.ndarray  # (n_dims, capacity)
    counts: np.ndarray  # n_{j,m}, (capacity, n_actions)
    totals: np.ndarray  # nu_j = sum_m n_{j,m}, (capacity,)
    # p_{j,m} = n_{j,m} / nu_j, the same division done once where the counts change rather
    # than at every read; rebuilt from the counts, never saved
    probabilities: np.ndarray  # (capacity, n_actions)
    # scratch, per cluster: (s - mu_j)^T Sigma_j^-1 (s - mu_j), then K_s, (capacity,)
    distances: np.ndarray


CONSTANTS, INITIAL_VARIANCE, MU, VARIANCE, PRECISION, COUNTS, TOTALS, PROBABILITIES, DISTANCES = (
    range(len(ClusterState._fields))
)
LEARNED = ("mu", "variance", "counts", "totals")  # what save() stores; the rest is rebuilt
TRANSPOSED = ("mu", "variance")  # stored one row per dimension, saved one row per cluster

# The kernels' constants, a one-element structured array (fast to pass from Python to numba).
CONSTANT_FIELDS = np.dtype(
    [
        ("k_min", np.float64),
        ("eta", np.float64),
        ("created_count", np.float64),  # n_{k,a} for the action that created cluster k
        ("other_count", np.float64),  # n_{k,m} for every other action m
        ("running_average", np.bool_),  # Eq. 14 as printed, or Sigma += eta K (diag(dd^T) - Sigma)
        ("max_clusters", np.int64),
    ]
)


@njit(cache=True)
def kernel_of_distance(q):
    """K_s = exp(-q / 2) (Eq. 10) of the squared Mahalanobis distance q."""
    return vecmath.exp(-0.5 * q)


@njit(cache=True)
def features(state, n, s, phi, active):
    """phi_j(s, a) = K((s, a), m_j) = K_s * p_{j,a} for clusters 0..n-1 (Eqs. 9-11); the
    clusters whose K_s is not 0 are the active rows, or every cluster when most are (the
    learners' loops then need no indirection).

    In passes along the clusters, each a loop that vectorises: the distances, one dimension at
    a time; the kernels; the features. The same sums in the same order as :func:`refresh`'s.
    """
    mu, precision, probabilities = state[MU], state[PRECISION], state[PROBABILITIES]
    q = state[DISTANCES]
    for j in range(n):
        diff = s[0] - mu[0, j]
        q[j] = diff * diff * precision[0, j]
    for d in range(1, s.shape[0]):
        for j in range(n):
            diff = s[d] - mu[d, j]
            q[j] += diff * diff * precision[d, j]
    for j in range(n):
        q[j] = kernel_of_distance(q[j])
    for j in range(n):
        for a in range(phi.shape[1]):
            phi[j, a] = q[j] * probabilities[j, a]
    list_nonzero(active, q, n, 1)


@njit(cache=True)
def refresh(state, j, s, phi, active):
    """Row j of :func:`features`, after cluster j changed."""
    mu, precision, probabilities = state[MU], state[PRECISION], state[PROBABILITIES]
    q = 0.0
    for d in range(s.shape[0]):
        diff = s[d] - mu[d, j]
        q += diff * diff * precision[d, j]
    k_s = kernel_of_distance(q)
    for a in range(phi.shape[1]):
        phi[j, a] = k_s * probabilities[j, a]
    if k_s != 0.0:
        list_row(active, j)


@njit(cache=True)
def create_cluster(state, k, s, a):
    """A new prototype at the visited pair: mu_k = s, Sigma_k = Sigma_0, p_{k,a} = p_0."""
    c = state[CONSTANTS][0]
    mu, counts, totals = state[MU], state[COUNTS], state[TOTALS]
    for d in range(s.shape[0]):
        mu[d, k] = s[d]
        state[VARIANCE][d, k] = state[INITIAL_VARIANCE][d]
        state[PRECISION][d, k] = 1.0 / state[INITIAL_VARIANCE][d]
    counts[k] = c.other_count
    counts[k, a] = c.created_count
    totals[k] = counts[k].sum()
    update_probabilities(state, k)


@njit(cache=True)
def update_probabilities(state, j):
    counts, totals, probabilities = state[COUNTS], state[TOTALS], state[PROBABILITIES]
    for a in range(counts.shape[1]):
        probabilities[j, a] = counts[j, a] / totals[j]


@njit(cache=True)
def adapt_winner(state, j, s, a, kernel_value):
    """Eqs. 13-15 for the winning cluster j and the pair (s, a) with K(x, m_j) = kernel_value."""
    c = state[CONSTANTS][0]
    mu, variance, counts, totals = state[MU], state[VARIANCE], state[COUNTS], state[TOTALS]
    rate = c.eta * kernel_value
    for d in range(s.shape[0]):
        mu[d, j] += rate * (s[d] - mu[d, j])  # Eq. 13
        diff = s[d] - mu[d, j]  # with the new centroid
        if c.running_average:
            variance[d, j] += rate * (diff * diff - variance[d, j])
        else:
            variance[d, j] += rate * (diff * diff)  # Eq. 14
        variance[d, j] = max(variance[d, j], MIN_VARIANCE)
        state[PRECISION][d, j] = 1.0 / variance[d, j]
    counts[j, a] += 1.0  # Eq. 15
    totals[j] += 1.0
    update_probabilities(state, j)


@njit(cache=True)
def adapt(state, n, s, a, phi_s, active_s, td_error):
    """One step of the online clustering for x = (s, a); phi_s[j, a] is K(x, m_j). The paper's
    clustering ignores the TD error."""
    c = state[CONSTANTS][0]
    winner, best = -1, -1.0
    dense = every_row(active_s)
    for k in range(active_s[0]):  # Eq. 12; the clusters not listed have K = 0
        j = k if dense else active_s[k + 1]
        if phi_s[j, a] > best:
            winner, best = j, phi_s[j, a]
    if n > 0 and best <= 0.0:  # every K is 0: the first cluster, as an argmax over all
        winner, best = 0, 0.0
    if (n == 0 or best < c.k_min) and n < c.max_clusters:
        create_cluster(state, n, s, a)
        return n + 1, n, n + 1
    adapt_winner(state, winner, s, a, best)
    return n, winner, winner + 1


@njit(cache=True)
def grow(state, capacity):
    return (
        state[CONSTANTS],
        state[INITIAL_VARIANCE],
        grow_columns(state[MU], capacity, 0.0),
        grow_columns(state[VARIANCE], capacity, 1.0),
        grow_columns(state[PRECISION], capacity, 1.0),
        grow_rows(state[COUNTS], capacity, 1.0),
        grow_rows(state[TOTALS], capacity, 1.0),
        grow_rows(state[PROBABILITIES], capacity, 1.0),
        grow_rows(state[DISTANCES], capacity, 0.0),
    )


class KernelClustering(Basis):
    """Online kernel-clustering basis (Tziortziotis & Blekas 2012).

    Parameters
    ----------
    k_min : float in (0, 1], default 0.5
        A visited pair whose best kernel value is below this creates a cluster (paper: 0.5).
    eta : float in (0, 1), default 0.05
        Clustering learning rate of Eqs. 13-14 (paper: about 0.05).
    sigma0 : float or sequence of floats > 0, default 0.03
        Standard deviation of a new cluster, per state dimension, as a fraction of that
        dimension's range (states are scaled to [0, 1]); Sigma_0 = diag(sigma0^2). The paper
        gives none. 0.03 is the most robust value on Mountain Car and Acrobot (RL-Glue
        variants, 10 tuning seeds, 40 episodes; ``docs/results/sigma0/`` has the sweep and
        the criterion): with Eq. 14 as printed, 0.05 and wider let clusters grow over the
        whole space on some seeds, which then never learn.
    initial_action_prob : float in (0, 1], default 0.8
        p_{k,a} of the action that created cluster k (paper: 0.8); the rest is spread evenly.
    prior_count : float > 0 or None, default None
        The pseudo-count total nu_k of a new cluster, so that Eq. 15's counts start at
        p * nu_k. ``None`` makes the creating visit count as one: nu_k = 1 / initial_action_prob.
    covariance : {"paper", "average"}, default "paper"
        ``"paper"``: Eq. 14 as printed, which only ever widens a cluster. ``"average"``: the
        running-average form Sigma += eta K (diag(d d^T) - Sigma), which can also narrow it.
    new_weight : {"random", "zero", "q"}, default "random"
        The weight of a new cluster's basis function: ``"random"`` draws U(-s, s) with
        s = ``new_weight_scale`` (the paper's "initialized randomly"), ``"zero"`` is 0, ``"q"``
        is the current estimate Q(s, a) at the pair that created it.
    new_weight_scale : float >= 0, default 0.01
        Half-width of the ``"random"`` initial weight.
    update_order : {"cluster_first", "td_first"}, default "cluster_first"
        ``"cluster_first"`` follows Algorithm 1: cluster x_{t+1}, then the TD update with the
        features recomputed after it. ``"td_first"``: the TD update with the features as they
        were, then cluster x_{t+1}.
    max_clusters : int >= 1 or None, default None
        Cap on the number of clusters; at the cap, pairs adapt the winner instead. ``None``
        caps them at okbc's limit on any basis, 4,194,304 (a sigma0 far too small creates about
        one cluster per step: cap them, or watch ``basis_size`` in the records).
    state_bounds : sequence of (low, high) pairs or None
        Bounds that scale states to [0, 1]; ``None`` takes the observation space's, which must
        then be finite.
    initial_capacity : int >= 1, default 64
        Clusters allocated up front; capacity doubles as needed.
    """

    default_alpha = 0.05  # the paper's "about 0.05"
    name = "kernel_clustering"
    title = "kernel clustering"

    def __init__(
        self,
        k_min: float = 0.5,
        eta: float = 0.05,
        sigma0: float | list[float] = 0.03,
        initial_action_prob: float = 0.8,
        prior_count: float | None = None,
        covariance: str = "paper",
        new_weight: str = "random",
        new_weight_scale: float = 0.01,
        update_order: str = "cluster_first",
        max_clusters: int | None = None,
        state_bounds=None,
        initial_capacity: int = 64,
    ) -> None:
        super().__init__(state_bounds)
        self.k_min = check_in_range("k_min", k_min, 0.0, 1.0, low_open=True)
        self.eta = check_in_range("eta", eta, 0.0, 1.0, low_open=True, high_open=True)
        check_widths("sigma0", sigma0)
        self.sigma0 = sigma0
        self.initial_action_prob = check_in_range(
            "initial_action_prob", initial_action_prob, 0.0, 1.0, low_open=True
        )
        if prior_count is not None:
            check_in_range("prior_count", prior_count, 0.0, math.inf, low_open=True)
        self.prior_count = prior_count
        self.covariance = check_choice("covariance", covariance, COVARIANCE_RULES)
        self.new_weight = check_choice("new_weight", new_weight, NEW_WEIGHTS)
        self.new_weight_scale = check_in_range("new_weight_scale", new_weight_scale, 0.0, math.inf)
        self.update_order = check_choice("update_order", update_order, UPDATE_ORDERS)
        self.max_clusters = (
            None
            if max_clusters is None
            else check_int("max_clusters", max_clusters, 1, MAX_FEATURES)
        )
        self.initial_capacity = check_int("initial_capacity", initial_capacity, 1, MAX_FEATURES)

    kernels = BasisKernels(features, refresh, adapt, grow)

    def _allocate(self) -> None:
        sigma = widths_per_dimension("sigma0", self.sigma0, self.n_dims)
        m, p = self.n_actions, self.initial_action_prob
        total = 1.0 / p if self.prior_count is None else float(self.prior_count)
        other = (1.0 - p) * total / (m - 1) if m > 1 else 0.0
        created = p * total if m > 1 else total
        constants = np.zeros(1, dtype=CONSTANT_FIELDS)
        constants["k_min"] = self.k_min
        constants["eta"] = self.eta
        constants["created_count"] = created
        constants["other_count"] = other
        constants["running_average"] = self.covariance == "average"
        constants["max_clusters"] = self.max_features
        cap = min(self.initial_capacity, self.max_features)
        d = self.n_dims
        self.state = tuple(
            ClusterState(
                constants=constants,
                initial_variance=np.ascontiguousarray(sigma**2),
                mu=np.zeros((d, cap)),
                variance=np.ones((d, cap)),
                precision=np.ones((d, cap)),
                counts=np.ones((cap, m)),
                totals=np.ones(cap),
                probabilities=np.ones((cap, m)),
                distances=np.zeros(cap),
            )
        )
        self.n_features = 0

    def growth_warning(self, steps: int) -> str | None:
        if self.max_clusters is not None or self.n_features < RUNAWAY_CLUSTERS:
            return None
        if self.n_features * 2 <= steps:
            return None
        return (
            f"KernelClustering created {self.n_features:,} clusters in {steps:,} steps, one "
            f"every {steps / self.n_features:.1f} steps: sigma0={self.sigma0} is probably too "
            "small for this task (each step costs time linear in the clusters); set "
            "max_clusters to cap them"
        )

    @property
    def named_state(self) -> ClusterState:
        return ClusterState(*self.state)

    @property
    def capacity(self) -> int:
        return self.state[TOTALS].shape[0]

    def limit(self, max_features: int) -> None:
        """Create no cluster past ``max_features`` (sets ``max_clusters``); at the cap, pairs
        adapt the winner instead."""
        if self.n_features > max_features:
            raise ValueError(
                f"this basis already has {self.n_features} clusters, more than "
                f"max_features={max_features}"
            )
        if self.max_features > max_features:
            self.max_clusters = max_features
            self.state[CONSTANTS]["max_clusters"] = max_features
            if self.capacity > max_features:
                learned = {k: v[:max_features].copy() for k, v in self.arrays().items()}
                self.set_state(learned, self.n_features)

    @property
    def max_features(self) -> int:
        return self.max_clusters or MAX_FEATURES

    # -- what the clusters are, in the observation's units -----------------------------------

    @property
    def centroids(self) -> np.ndarray:
        """mu_j of every cluster, in observation units, shape (n_clusters, n_dims)."""
        return self.lo + self.state[MU][:, : self.n_features].T * self.span

    @property
    def variances(self) -> np.ndarray:
        """Diagonal of Sigma_j of every cluster, in observation units squared."""
        return self.state[VARIANCE][:, : self.n_features].T * self.span**2

    @property
    def action_probabilities(self) -> np.ndarray:
        """p_j of every cluster, shape (n_clusters, n_actions)."""
        return self.state[PROBABILITIES][: self.n_features].copy()

    # -- plain data ----------------------------------------------------------------------------

    def get_params(self) -> dict[str, Any]:
        return {
            "k_min": self.k_min,
            "eta": self.eta,
            "sigma0": widths_param(self.sigma0),
            "initial_action_prob": self.initial_action_prob,
            "prior_count": self.prior_count,
            "covariance": self.covariance,
            "new_weight": self.new_weight,
            "new_weight_scale": self.new_weight_scale,
            "update_order": self.update_order,
            "max_clusters": self.max_clusters,
            "state_bounds": None if self.state_bounds is None else self.state_bounds.tolist(),
            "initial_capacity": self.initial_capacity,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        state = self.named_state._asdict()
        return {
            k: np.ascontiguousarray(state[k].T) if k in TRANSPOSED else state[k] for k in LEARNED
        }

    def set_state(self, arrays: dict[str, np.ndarray], n_features: int) -> None:
        """Restore learned arrays (from :meth:`arrays`, a snapshot or a file), after checking
        every one against the bound basis: numba indexes them without bounds checks."""
        missing = sorted(set(LEARNED) - set(arrays))
        if missing:
            raise ValueError(f"KernelClustering state lacks {missing}")
        capacity = np.shape(arrays["mu"])[0] if np.ndim(arrays["mu"]) else -1
        shapes = {
            "mu": (capacity, self.n_dims),
            "variance": (capacity, self.n_dims),
            "counts": (capacity, self.n_actions),
            "totals": (capacity,),
        }
        for name, shape in shapes.items():
            array = arrays[name]
            if array.dtype != np.float64 or array.shape != shape or capacity < 1:
                raise ValueError(
                    f"KernelClustering array {name!r} must be float64 of shape {shape}, got "
                    f"{array.dtype} {array.shape}"
                )
        n, most = n_features, min(capacity, self.max_features)
        if not 0 <= n <= most:
            raise ValueError(f"KernelClustering n_features={n} must be in [0, {most}]")
        used = {name: arrays[name][:n] for name in LEARNED}
        if not all(np.isfinite(a).all() for a in used.values()):
            raise ValueError("KernelClustering arrays hold non-finite values")
        if (used["variance"] <= 0).any() or (used["counts"] < 0).any():
            raise ValueError("KernelClustering variances must be > 0 and counts >= 0")
        if (
            not np.allclose(used["counts"].sum(axis=1), used["totals"])
            or (used["totals"] <= 0).any()
        ):
            raise ValueError("KernelClustering totals must be positive sums of the counts")
        learned = {
            k: np.ascontiguousarray(arrays[k].T if k in TRANSPOSED else arrays[k]) for k in LEARNED
        }
        probabilities = np.ones_like(learned["counts"])
        probabilities[:n] = learned["counts"][:n] / learned["totals"][:n, None]
        precision = np.ones_like(learned["variance"])
        precision[:, :n] = 1.0 / learned["variance"][:, :n]
        self.state = tuple(
            self.named_state._replace(
                **learned,
                precision=precision,
                probabilities=probabilities,
                distances=np.zeros(capacity),
            )
        )
        self.n_features = int(n)
