"""State clustering, ingredient by ingredient: its Gaussians, the per-action blocks, creation
by coverage, levels coarsest first, moving centres, normalised features, the new weights that
keep Q continuous, and its checks of parameters and saved arrays."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import LEARNERS, SarsaLambda
from okbc.bases import StateClustering
from okbc.bases import state_clustering as sc

N_ACTIONS = 3


def bound(n_dims=2, **kwargs) -> StateClustering:
    basis = StateClustering(**kwargs)
    basis.bind(spaces.Box(np.zeros(n_dims), np.ones(n_dims), dtype=np.float64), N_ACTIONS)
    return basis


def phi_of(basis, s):
    return basis.feature_matrix(s)[0]


def visit(basis, s, a=0):
    """One adaptation to s, as the agent does it; returns the changed range."""
    s = np.asarray(s, dtype=float)
    phi, active = basis.feature_matrix(s)
    n, first, last = sc.adapt(basis.state, basis.n_features, s, a, phi, active, 0.0)
    basis.n_features = n
    return first, last


def test_features_are_one_gaussian_per_centre_in_each_actions_block():
    basis = bound(width=[0.1, 0.2], levels=1)
    visit(basis, [0.3, 0.6])
    s = np.array([0.35, 0.5])
    phi = phi_of(basis, s)
    k = np.exp(-(0.05**2) / (2 * 0.1**2) - 0.1**2 / (2 * 0.2**2))
    expected = np.zeros((N_ACTIONS, N_ACTIONS))
    np.fill_diagonal(expected, k)  # feature j * M + a serves action a only
    np.testing.assert_allclose(phi[:N_ACTIONS], expected, rtol=1e-14)


def test_a_state_becomes_a_centre_only_where_no_kernel_reaches_k_min():
    basis = bound(width=0.1, levels=1, k_min=0.5)
    assert visit(basis, [0.5, 0.5]) == (0, N_ACTIONS)  # the first state: its M features
    radius = 0.1 * np.sqrt(2 * np.log(2))  # where the kernel is exactly 0.5
    assert visit(basis, [0.5 + 0.99 * radius, 0.5], a=2) == (0, 0)
    assert basis.n_features == N_ACTIONS
    assert visit(basis, [0.5 + 1.01 * radius, 0.5], a=1) == (N_ACTIONS, 2 * N_ACTIONS)
    np.testing.assert_allclose(basis.centres, [[0.5, 0.5], [0.5 + 1.01 * radius, 0.5]])


def test_levels_are_covered_coarsest_first_one_centre_per_visit():
    basis = bound(width=0.05, levels=3)
    np.testing.assert_allclose(
        1 / np.sqrt(2 * basis.state[sc.INVERSE_TWO_VARIANCE][:, 0]), [0.05, 0.1, 0.2]
    )
    for _ in range(4):
        visit(basis, [0.5, 0.5])
    np.testing.assert_array_equal(basis.state[sc.LEVEL][: basis.n_centres], [2, 1, 0])


def test_with_eta_the_winner_moves_towards_the_state_by_eta_times_its_kernel():
    for eta in (0.0, 0.2):
        basis = bound(width=0.1, levels=1, eta=eta)
        visit(basis, [0.5, 0.5])
        s = np.array([0.55, 0.5])
        k = np.exp(-(0.05**2) / (2 * 0.1**2))
        changed = visit(basis, s)
        assert changed == ((0, N_ACTIONS) if eta else (0, 0))
        np.testing.assert_allclose(basis.centres[0], [0.5 + eta * k * 0.05, 0.5], rtol=1e-14)


def test_normalized_features_all_change_when_a_centre_moves():
    basis = bound(width=0.1, levels=1, normalized=True, eta=0.2)
    for s in ([0.2, 0.2], [0.8, 0.8], [0.5, 0.2]):
        visit(basis, s)
    assert visit(basis, [0.22, 0.2]) == (0, basis.n_features)  # centre 0 moved


def test_normalized_features_sum_to_one_and_all_change_when_a_centre_appears():
    basis = bound(width=0.1, levels=1, normalized=True)
    visit(basis, [0.2, 0.2])
    visit(basis, [0.8, 0.8])
    assert visit(basis, [0.2, 0.8]) == (0, 3 * N_ACTIONS)
    phi = phi_of(basis, [0.4, 0.5])
    np.testing.assert_allclose(phi[: basis.n_features].sum(axis=0), 1.0, rtol=1e-14)
    for f in range(basis.n_features):  # refresh gives the same row as features
        row, active = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
        sc.refresh(basis.state, f, np.array([0.4, 0.5]), row, active)
        np.testing.assert_array_equal(row[f], phi[f])


def test_a_prior_mass_adds_to_the_divisor_so_q_falls_to_zero_away_from_the_centres():
    basis = bound(width=0.1, levels=1, normalized=True, prior_mass=0.5)
    centres = ([0.2, 0.2], [0.4, 0.2])
    for c in centres:
        visit(basis, c)
    s = np.array([0.3, 0.3])
    k = np.exp(-np.sum((s - np.array(centres)) ** 2, axis=1) / (2 * 0.1**2))
    phi = phi_of(basis, s)
    assert basis.n_centres == 2
    np.testing.assert_allclose(np.diag(phi[:N_ACTIONS]), k[0] / (0.5 + k.sum()), rtol=1e-14)
    np.testing.assert_allclose(phi[: basis.n_features].sum(axis=0), k.sum() / (0.5 + k.sum()))
    for f in range(basis.n_features):  # refresh divides by the same prior
        row, active = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
        sc.refresh(basis.state, f, s, row, active)
        np.testing.assert_array_equal(row[f], phi[f])
    far = phi_of(basis, [0.9, 0.9])[: basis.n_features]
    without_prior = bound(width=0.1, levels=1, normalized=True)
    for c in centres:
        visit(without_prior, c)
    assert far.sum(axis=0).max() < 1e-10  # Q = 0 there, whatever the weights
    np.testing.assert_allclose(phi_of(without_prior, [0.9, 0.9])[:6].sum(axis=0), 1.0)


@pytest.mark.parametrize(("normalized", "prior_mass"), [(False, 0.0), (True, 0.0), (True, 1.0)])
def test_continuous_new_weights_leave_q_unchanged_where_a_centre_is_created(normalized, prior_mass):
    """The agent's own visit: Q(s, .) before and after a centre is created at s."""
    basis = StateClustering(
        width=0.05, levels=1, normalized=normalized, initial_capacity=64, prior_mass=prior_mass
    )
    assert basis.new_weight == ("q" if normalized else "zero")
    assert basis.get_params()["new_weight"] == "continuous"
    agent = SarsaLambda(None, basis)
    agent.basis.bind(spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64), N_ACTIONS)
    agent._allocate()
    episode, settings = agent._episode, agent.settings
    (phi, active, *_), q, w = agent._phi, agent._q, agent.w
    n = 0
    rng = np.random.default_rng(0)
    for s in rng.uniform(0.3, 0.7, (40, 2)):
        w[:n] = rng.normal(size=n)
        basis.kernels.features(basis.state, n, s, phi, active)
        q_before = np.array([phi[:n, a] @ w[:n] for a in range(N_ACTIONS)])
        q[:] = q_before
        n_new, changed, _ = episode.visit(
            basis.state, n, s, 0, phi, active, q, w, 0.0, settings, agent._rng, s, None, None
        )
        assert changed or n_new == n
        if n_new > n:
            basis.n_features = n_new
            after = basis.feature_matrix(s)[0]
            q_after = [after[:n_new, a] @ w[:n_new] for a in range(N_ACTIONS)]
            np.testing.assert_allclose(q_after, q_before, rtol=1e-12, atol=1e-12)
        n = basis.n_features = n_new
    assert n > 4 * N_ACTIONS  # centres were created


def test_it_stops_at_max_centres_and_a_learner_limit_counts_features():
    basis = bound(width=0.01, levels=1, max_centres=3)
    for x in np.linspace(0, 1, 10):
        visit(basis, [x, 0.5])
    assert basis.n_centres == 3
    limited = bound(width=0.01, levels=1)
    limited.limit(10)
    assert limited.max_features == 9  # three centres of three features
    with pytest.raises(ValueError, match="no room"):
        bound().limit(2)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"width": 0.0}, "width"),
        ({"width": [0.1, -1]}, "width"),
        ({"width": "wide"}, "width"),
        ({"levels": 0}, "levels"),
        ({"levels": 9}, "levels"),
        ({"levels": 2.5}, "levels"),
        ({"k_min": 0.0}, "k_min"),
        ({"eta": 1.0}, "eta"),
        ({"normalized": "yes"}, "normalized"),
        ({"new_weight": "random"}, "new_weight"),
        ({"max_centres": 0}, "max_centres"),
        ({"initial_capacity": 0}, "initial_capacity"),
        ({"normalized": True, "prior_mass": -0.1}, "prior_mass"),
        ({"normalized": True, "prior_mass": float("inf")}, "prior_mass"),
        ({"normalized": True, "prior_mass": "some"}, "prior_mass"),
        ({"prior_mass": 1.0}, "prior_mass=1.0 needs normalized=True"),
    ],
)
def test_bad_parameters_are_refused_naming_them(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        StateClustering(**kwargs)


def test_a_width_per_dimension_must_match_the_states():
    with pytest.raises(ValueError, match="width has 3 values"):
        bound(width=[0.1, 0.1, 0.1])


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda a: {**a, "centres": a["centres"].astype(np.float32)}, "centres"),
        (lambda a: {**a, "level": a["level"][:-1]}, "level"),
        (lambda a: {**a, "level": np.full_like(a["level"], 3)}, "levels must be in"),
        (lambda a: {**a, "centres": np.full_like(a["centres"], np.nan)}, "non-finite"),
        (lambda a: {"centres": a["centres"]}, "lacks"),
    ],
)
def test_crafted_arrays_are_refused_before_numba_reads_them(damage, message):
    basis = bound(levels=2)
    for _ in range(3):
        visit(basis, [0.5, 0.5])
    arrays = {k: v.copy() for k, v in basis.arrays().items()}
    with pytest.raises(ValueError, match=message):
        basis.set_state(damage(arrays), basis.n_features)
    with pytest.raises(ValueError, match="multiple of 3"):
        basis.set_state(arrays, basis.n_features - 1)


@pytest.mark.parametrize("learner", LEARNERS)
def test_it_learns_mountain_car(learner):
    """Behaviour, not numbers: every learner ends near the best route (about 105-120 steps from
    RL-Glue's start; an agent that learns nothing takes thousands)."""
    import gymnasium as gym

    settings = {"online_lspi": {}}.get(learner, {"alpha": 0.1, "normalize_alpha": True})
    basis = StateClustering(levels=3)
    agent = LEARNERS[learner](gym.make("okbc/MountainCar-RLGlue-v0"), basis, seed=5, **settings)
    steps = agent.learn(episodes=30)["steps"]
    assert steps[0] > steps[-10:].mean()
    assert steps[-10:].mean() < 250


def test_the_defaults_are_the_benchmarks_choice_on_mountain_car():
    """The committed benchmark chose these on Mountain Car's tuning seeds (the other tasks chose
    the normalised regime, documented in docs/results/online_basis/first-attempt.md)."""
    import json
    from pathlib import Path

    from okbc.experiments.benchmark import SC_SETTINGS

    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "BENCHMARK.json"
    rows = json.loads(path.read_text())["rows"]
    row = next(r for r in rows if r["task"] == "mountain_car" and r["method"] == "sc_true_online")
    defaults = StateClustering().get_params()
    chosen = {**SC_SETTINGS, **row["chosen"]}
    assert chosen.pop("alpha") == StateClustering.default_alpha
    assert all(defaults[k] == v for k, v in chosen.items()), (chosen, defaults)
    assert StateClustering.default_normalize_alpha


def test_one_level_of_raw_kernels_is_rlpys_nonparametric_local_bases():
    """rlpy's NonparametricLocalBases (Representations/LocalBases.py): before each transition
    it adds a Gaussian centre at s, and at s' unless terminal, when every feature there is below
    ``max_similarity``; its kernel is exp(-sum_d ((s_d - c_d) / width_d)^2) with width = range /
    ``resolution``, new weights 0 for every action, centres fixed. That is StateClustering with
    one level, k_min = max_similarity, eta = 0, raw kernels and width 1 / (resolution sqrt 2)
    of the scaled range (its exponent has the 1/2), written out here as rlpy does it."""
    lo, high = np.array([-1.2, -0.07]), np.array([0.6, 0.07])
    resolution, max_similarity = 5, 0.9
    basis = StateClustering(
        width=1 / (resolution * np.sqrt(2)),
        levels=1,
        k_min=max_similarity,
        eta=0.0,
        initial_capacity=1024,  # the helper visits without the agent's doubling
    )
    basis.bind(spaces.Box(lo, high, dtype=np.float64), N_ACTIONS)
    width = (high - lo) / resolution
    centres = np.zeros((0, 2))

    def rlpy_phi(s):
        return np.exp(-(((s - centres) / width) ** 2).sum(axis=1))

    rng = np.random.default_rng(4)
    path = lo + (high - lo) * (np.cumsum(rng.normal(0.0, 0.04, (300, 2)), axis=0) % 1.0)
    for s, s_next in itertools.pairwise(path):
        for x in (s, s_next):  # rlpy's pre_discover, both states
            if np.all(rlpy_phi(x) < max_similarity):
                centres = np.vstack([centres, x])
        for x in (s, s_next):  # okbc: the basis visits each state the agent reaches
            visit(basis, (x - lo) / (high - lo))
    assert 10 < len(centres) == basis.n_centres
    np.testing.assert_allclose(basis.centres, centres, rtol=1e-15, atol=1e-15)
    for s in path[::25]:  # and the features: rlpy's kernel in each action's block
        phi = phi_of(basis, (s - lo) / (high - lo))
        for a in range(N_ACTIONS):
            np.testing.assert_allclose(
                phi[a : basis.n_features : N_ACTIONS, a], rlpy_phi(s), rtol=1e-12
            )
    assert basis.new_weight == "zero"
