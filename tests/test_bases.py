"""The bases' maths, checked by hand: Eqs. 9-15 of the paper and the Fourier basis."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import SarsaLambda
from okbc.bases import BASES, Fourier, KernelClustering
from okbc.bases import kernel_clustering as kc

UNIT_2D = spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64)


def bound_clustering(n_actions=3, **params):
    basis = KernelClustering(**params)
    basis.bind(UNIT_2D, n_actions)
    return basis


def phi_of(basis, s):
    return basis.feature_matrix(s)[0]


def visit(basis, s, a):
    """One clustering step for (s, a), as the agent does it; returns the changed index."""
    s = np.asarray(s, dtype=float)
    phi, active = basis.feature_matrix(s)
    basis.n_features, first, last = kc.adapt(basis.state, basis.n_features, s, a, phi, active, 0.0)
    assert last == first + 1  # one cluster changes per visit
    return first


def test_features_are_eq_10_times_eq_11_and_refresh_gives_the_same_bits():
    basis = bound_clustering(sigma0=0.1)
    rng = np.random.default_rng(3)
    n, d = 7, basis.n_dims
    counts = rng.uniform(0.5, 5.0, (n, basis.n_actions))
    arrays = {
        "mu": rng.uniform(0, 1, (n, d)),
        "variance": rng.uniform(0.001, 0.05, (n, d)),
        "counts": counts,
        "totals": counts.sum(axis=1),
    }
    basis.set_state(arrays, n)
    s = np.array([0.5, 0.25])
    phi = phi_of(basis, s)
    q = (((s - arrays["mu"]) ** 2) / arrays["variance"]).sum(axis=1)
    expected = np.exp(-0.5 * q)[:, None] * counts / arrays["totals"][:, None]
    np.testing.assert_allclose(phi[:n], expected, rtol=1e-14, atol=1e-300)
    # the vectorised pass over all clusters and the one-cluster refresh add the same terms
    # in the same order: a visit refreshes one row, and both paths must agree to the bit
    rows, active = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
    for j in range(n):
        kc.refresh(basis.state, j, s, rows, active)
    assert np.array_equal(rows[:n], phi[:n])
    assert np.array_equal(active, basis.feature_matrix(s)[1])  # every kernel here is > 0
    # stored one row per dimension, saved one row per cluster, as ever
    saved = basis.arrays()
    assert all(np.array_equal(saved[k][:n], arrays[k]) for k in arrays)


def test_first_pair_creates_a_cluster_with_the_papers_prototype():
    basis = bound_clustering(sigma0=0.1)
    assert visit(basis, [0.2, 0.7], 1) == 0
    assert basis.n_features == 1
    np.testing.assert_allclose(basis.centroids, [[0.2, 0.7]])
    np.testing.assert_allclose(basis.variances, [[0.01, 0.01]])
    np.testing.assert_allclose(basis.action_probabilities, [[0.1, 0.8, 0.1]])
    # The default pseudo-count makes the creating visit count as one: nu = 1 / 0.8.
    assert basis.named_state.totals[0] == pytest.approx(1.25)


def test_basis_function_is_the_product_kernel():
    basis = bound_clustering(sigma0=0.1)
    visit(basis, [0.2, 0.7], 1)
    phi = phi_of(basis, [0.3, 0.7])
    k_s = math.exp(-0.5 * 0.1**2 / 0.01)  # Eq. 10
    np.testing.assert_allclose(phi[0], [k_s * 0.1, k_s * 0.8, k_s * 0.1])  # Eqs. 9, 11


def test_creation_threshold_k_min():
    basis = bound_clustering(sigma0=0.1, k_min=0.5)
    visit(basis, [0.5, 0.5], 0)
    # K = exp(-d^2 / (2 * 0.01)) * 0.8 crosses 0.5 at d^2 = 0.02 ln(1.6).
    d_edge = math.sqrt(0.02 * math.log(1.6))
    assert visit(basis, [0.5 + 0.99 * d_edge, 0.5], 0) == 0  # adapts cluster 0
    assert basis.n_features == 1
    assert visit(basis, [0.5, 0.5 - 1.2 * d_edge], 0) == 1  # below k_min: a new cluster
    assert basis.n_features == 2
    # Another action sees K_a = 0.1 < k_min anywhere: always a cluster of its own.
    assert visit(basis, [0.5, 0.5], 2) == 2


def test_winner_is_the_largest_kernel():
    basis = bound_clustering(sigma0=0.05, k_min=0.3)
    visit(basis, [0.2, 0.2], 0)
    visit(basis, [0.8, 0.8], 0)
    assert basis.n_features == 2
    assert visit(basis, [0.78, 0.79], 0) == 1


@pytest.mark.parametrize("covariance", ["paper", "average"])
def test_adaptation_is_eqs_13_to_15(covariance):
    eta, sigma0 = 0.05, 0.1
    basis = bound_clustering(sigma0=sigma0, eta=eta, covariance=covariance)
    visit(basis, [0.5, 0.5], 2)
    s = np.array([0.52, 0.47])
    k = math.exp(-0.5 * ((0.02**2 + 0.03**2) / sigma0**2)) * 0.8  # K(x, m_1)
    assert visit(basis, s, 2) == 0
    mu = np.array([0.5, 0.5]) + eta * k * (s - [0.5, 0.5])  # Eq. 13
    d2 = (s - mu) ** 2
    var = (
        sigma0**2 + eta * k * d2
        if covariance == "paper"
        else sigma0**2 + eta * k * (d2 - sigma0**2)
    )
    np.testing.assert_allclose(basis.centroids[0], mu, rtol=1e-14)
    np.testing.assert_allclose(basis.variances[0], var, rtol=1e-14)  # Eq. 14
    counts = basis.named_state.counts[0]
    np.testing.assert_allclose(counts, [0.125, 0.125, 2.0])  # Eq. 15: one more visit of a = 2
    if covariance == "paper":
        assert (basis.variances[0] > sigma0**2).all()  # as printed, Eq. 14 only widens
    else:
        assert (basis.variances[0] < sigma0**2).all()  # the running average can narrow


def test_papers_statement_on_how_a_visit_moves_the_action_probabilities():
    basis = bound_clustering(sigma0=0.3, prior_count=4.0)
    visit(basis, [0.5, 0.5], 0)
    for _ in range(3):
        visit(basis, [0.5, 0.5], 0)
    n = basis.named_state.counts[0].copy()
    nu = n.sum()
    before = n / nu
    visit(basis, [0.5, 0.5], 0)
    after = basis.action_probabilities[0]
    assert after[0] - before[0] == pytest.approx((nu - n[0]) / (nu * (nu + 1)))
    for m in (1, 2):
        assert before[m] - after[m] == pytest.approx(n[m] / (nu * (nu + 1)))


def test_prior_count_sets_the_pseudo_count_total():
    basis = bound_clustering(n_actions=2, prior_count=10.0, initial_action_prob=0.7)
    visit(basis, [0.1, 0.1], 1)
    np.testing.assert_allclose(basis.named_state.counts[0], [3.0, 7.0])


def test_max_clusters_caps_creation():
    basis = bound_clustering(sigma0=0.01, max_clusters=3)
    for x in np.linspace(0, 1, 10):
        visit(basis, [x, x], 0)
    assert basis.n_features == 3


def test_fourier_features_against_the_formula():
    basis = Fourier(order=3)
    space = spaces.Box(np.array([-1.0, 0.0, 2.0]), np.array([1.0, 5.0, 3.0]), dtype=np.float64)
    basis.bind(space, 2)
    assert basis.n_features == 2 * 4**3
    s = np.array([0.3, 0.9, 0.15])
    phi = phi_of(basis, s)
    block = 4**3
    for i, c in enumerate(itertools.product(range(4), repeat=3)):
        expected = math.cos(math.pi * sum(ci * si for ci, si in zip(c, s, strict=True)))
        assert phi[i, 0] == pytest.approx(expected, abs=1e-14)
        assert phi[block + i, 1] == pytest.approx(expected, abs=1e-14)
        assert phi[i, 1] == 0.0 and phi[block + i, 0] == 0.0
        norm = math.sqrt(sum(ci * ci for ci in c))
        assert basis.step_scale()[i] == pytest.approx(1.0 / norm if norm else 1.0)
    one, active = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
    basis.kernels.refresh(basis.state, block + 5, s, one, active)  # agrees with features
    np.testing.assert_array_equal(one[block + 5], phi[block + 5])


def test_bad_basis_parameters_are_refused():
    with pytest.raises(ValueError, match=r"k_min must be in \(0, 1\], got 0"):
        KernelClustering(k_min=0)
    with pytest.raises(ValueError, match=r"eta must be in \(0, 1\), got 1.5"):
        KernelClustering(eta=1.5)
    with pytest.raises(ValueError, match="sigma0 must be a positive number"):
        KernelClustering(sigma0=-0.1)
    with pytest.raises(ValueError, match=r"covariance must be one of \('paper', 'average'\)"):
        KernelClustering(covariance="shrink")
    with pytest.raises(ValueError, match="new_weight must be one of"):
        KernelClustering(new_weight="big")
    with pytest.raises(TypeError, match="order must be an int >= 0"):
        Fourier(order=2.5)
    with pytest.raises(
        ValueError,
        match=r"state_bounds cannot scale states in dimension\(s\) \[1\] \(low, high = \[\(2.0, 1",
    ):
        Fourier(state_bounds=[(0, 1), (2, 1)])
    with pytest.raises(ValueError, match="sigma0 has 3 values but states have 2"):
        bound_clustering(sigma0=[0.1, 0.1, 0.1])


def test_unbounded_observations_need_state_bounds():
    space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)
    with pytest.raises(
        ValueError, match=r"unbounded in dimension\(s\) \[0, 1, 2, 3\].*state_bounds"
    ):
        Fourier().bind(space, 2)
    basis = Fourier(state_bounds=[(-1, 1)] * 4)
    basis.bind(space, 2)
    with pytest.raises(ValueError, match="state_bounds has 2 pairs but observations have 4"):
        Fourier(state_bounds=[(-1, 1)] * 2).bind(space, 2)


@pytest.mark.parametrize(
    ("name", "params"),
    [(name, {}) for name in BASES]  # every registered basis with its defaults, and:
    + [
        ("kernel_clustering", {"sigma0": 0.01}),  # narrow: many kernels exactly 0
        ("state_clustering", {"width": 0.02}),
        ("state_clustering", {"width": 0.005, "levels": 1}),  # narrow: lists of some centres
        ("state_clustering", {"normalized": True}),
        ("tile_coding", {"memory_size": 64}),  # collisions
        ("ifdd", {"discovery_threshold": 0.5}),
        ("ifdd", {"discovery_threshold": 0.5, "sparsify": False}),
    ],
)
def test_features_list_their_active_rows_and_clear_the_last_ones(name, params):
    """The sparse contract every learner relies on: phi is zero outside the listed rows, which
    are ascending and distinct, whatever the buffers held before."""
    agent = SarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0"), BASES[name](**params), seed=1)
    agent.learn(episodes=2, max_episode_steps=400)
    basis = agent.basis
    rng = np.random.default_rng(7)
    phi, active = basis.feature_matrix(rng.random(2))
    partial = 0  # states whose list is neither empty nor every row
    for s in rng.random((30, 2)):
        basis.kernels.features(basis.state, basis.n_features, s, phi, active)
        fresh, listed = basis.feature_matrix(s)
        assert np.array_equal(phi, fresh)
        rows = active[1 : active[0] + 1]
        partial += 0 < active[0] < basis.n_features
        assert np.array_equal(active[: active[0] + 1], listed[: listed[0] + 1])
        assert (np.diff(rows) > 0).all() and (rows < basis.n_features).all()
        assert set(np.flatnonzero(phi.any(axis=1))) <= set(rows)
    if name == "tile_coding":  # a sparse basis lists what it uses, not everything
        assert active[0] <= basis.n_tilings * basis.n_actions < basis.n_features
    if params.get("sigma0") == 0.01 or params.get("width") == 0.005:  # both ways of listing
        assert 0 < partial < 30
