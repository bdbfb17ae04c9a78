"""True online SARSA(lambda): three updates by hand, lambda = 0 is SARSA(0), it learns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import okbc  # noqa: F401
from okbc.agents import SarsaLambda, TrueOnlineSarsaLambda, true_online_sarsa
from okbc.agents import _kernels as K
from okbc.bases import Fourier, KernelClustering
from okbc.bases.base import row_list

EVERY_ROW = row_list(range(3), 3)  # hand-made dense features: all three rows active
NO_Q = np.zeros(2)  # no Q(s', .) computed before: the update sums it


def settings(alpha, gamma, lam, normalize_alpha=False):
    fields = K.COMMON_SETTINGS + TrueOnlineSarsaLambda.settings_fields
    return K.make_settings(
        fields,
        alpha=alpha,
        gamma=gamma,
        lam=lam,
        epsilon=0.0,
        normalize_alpha=normalize_alpha,
        new_weight=0,
        new_weight_scale=0.0,
        cluster_first=True,
        room=1,
        prior_value=0.0,
        rmax_prior=False,
    )


def test_three_updates_equal_van_seijens_algorithm_by_hand():
    """The JMLR 2016 algorithm with the step sizes inside the trace, written out in numpy."""
    alpha, gamma, lam = 0.1, 0.9, 0.8
    scale = np.array([1.0, 0.5, 0.25])
    step = alpha * scale  # per-feature step sizes
    # (phi(s, a) as (features, actions), a, reward, terminated) for three transitions
    phis = [
        np.array([[1.0, 0.0], [0.5, 0.2], [0.0, 0.3]]),
        np.array([[0.2, 0.4], [1.0, 0.0], [0.7, 0.1]]),
        np.array([[0.0, 0.9], [0.3, 0.3], [1.0, 0.5]]),
        np.array([[0.6, 0.2], [0.1, 0.8], [0.4, 0.0]]),
    ]
    actions, rewards = [0, 1, 0, 1], [-1.0, 0.5, 2.0]
    terminal = [False, False, True]
    w = np.array([0.3, -0.2, 0.1])
    e, q_old, traced = np.zeros(3), np.zeros(1), row_list([], 3)
    ours = w.copy()
    z, w_hand, q_old_hand = np.zeros(3), w.copy(), 0.0  # z: the trace with step sizes inside
    for t in range(3):
        phi, a = phis[t][:, actions[t]], actions[t]
        phi_next = np.zeros(3) if terminal[t] else phis[t + 1][:, actions[t + 1]]
        q, q_next = w_hand @ phi, w_hand @ phi_next
        delta_hand = rewards[t] + gamma * q_next - q
        z = gamma * lam * z + step * phi - gamma * lam * (z @ phi) * step * phi
        w_hand = w_hand + (delta_hand + q - q_old_hand) * z - (q - q_old_hand) * step * phi
        q_old_hand = q_next
        delta = true_online_sarsa.update(
            (e, q_old, traced), ours, scale, phis[t], EVERY_ROW, a, phis[t + 1], EVERY_ROW,
            actions[t + 1], NO_Q, False, 3, rewards[t], terminal[t], settings(alpha, gamma, lam),
        )  # fmt: skip
        assert delta == pytest.approx(delta_hand, rel=1e-12)
        np.testing.assert_allclose(ours, w_hand, rtol=1e-12)
        np.testing.assert_allclose(e * step, z, rtol=1e-12, atol=1e-15)
        assert q_old[0] == pytest.approx(q_old_hand, rel=1e-12)
    assert q_old[0] == 0.0  # terminal: nothing to carry over


@pytest.mark.parametrize(
    ("env_id", "basis"),
    [("okbc/MountainCar-RLGlue-v0", KernelClustering), ("okbc/Acrobot-RLGlue-v0", Fourier)],
)
def test_with_lambda_zero_it_is_sarsa_zero_exactly(env_id, basis):
    runs = []
    for cls in (SarsaLambda, TrueOnlineSarsaLambda):
        agent = cls(gym.make(env_id, max_steps=2000), basis(), lam=0.0, epsilon=0.05, seed=4)
        runs.append((agent.learn(episodes=4), agent))
    (sarsa, a), (true_online, b) = runs
    np.testing.assert_array_equal(sarsa["steps"], true_online["steps"])
    np.testing.assert_array_equal(sarsa["mean_abs_td_error"], true_online["mean_abs_td_error"])
    np.testing.assert_array_equal(a.w, b.w)


def test_lambda_above_zero_is_not_sarsa():
    runs = [
        cls(gym.make("okbc/MountainCar-RLGlue-v0"), Fourier(), seed=4).learn(episodes=3)
        for cls in (SarsaLambda, TrueOnlineSarsaLambda)
    ]
    assert not np.array_equal(runs[0]["mean_abs_td_error"], runs[1]["mean_abs_td_error"])


def mean_curve(env_id, basis, episodes, **kwargs):
    curves = [
        TrueOnlineSarsaLambda(gym.make(env_id, max_steps=5000), basis(), seed=s, **kwargs).learn(
            episodes=episodes
        )["steps"]
        for s in range(3)
    ]
    return np.mean(curves, axis=0)


def test_it_learns_mountain_car():
    for basis in (KernelClustering, Fourier):
        curve = mean_curve("okbc/MountainCar-RLGlue-v0", basis, 30)
        assert curve[-5:].mean() < 200, basis
        assert curve[-5:].mean() < 0.5 * curve[:5].mean(), basis


def test_it_learns_acrobot():
    curve = mean_curve("okbc/Acrobot-RLGlue-v0", KernelClustering, 20)
    assert curve[-5:].mean() < 400
    assert curve[-5:].mean() < 0.5 * curve[:5].mean()
    curve = mean_curve("okbc/Acrobot-RLGlue-v0", Fourier, 20, alpha=0.002)
    assert curve[-5:].mean() < 0.25 * curve[:5].mean()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": 0.0}, r"alpha must be in \(0, inf\)"),
        ({"lam": -0.1}, r"lam must be in \[0, 1\]"),
        ({"epsilon": 1.5}, r"epsilon must be in \[0, 1\]"),
        ({"gamma": 2}, r"gamma must be in \[0, 1\]"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TrueOnlineSarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(), **kwargs)


def test_a_normalized_step_is_the_plain_one_at_alpha_over_phi_squared():
    phis = np.array([[2.0, 0.0], [1.0, 0.5], [0.0, 1.0]])
    norm = phis[:, 0] @ phis[:, 0]
    weights = {}
    for alpha, normalize_alpha in ((0.2, True), (0.2 / norm, False)):
        w, e, q_old = np.array([0.1, 0.2, -0.3]), np.array([0.5, 0.0, 0.1]), np.array([0.05])
        traced = row_list(np.flatnonzero(e), 3)  # the features with a trace
        true_online_sarsa.update(
            (e, q_old, traced), w, np.ones(3), phis, EVERY_ROW, 0, phis, EVERY_ROW, 1, NO_Q, False,
            3, -1.0, False,
            settings(alpha, 0.9, 0.8, normalize_alpha),
        )  # fmt: skip
        weights[normalize_alpha] = w
    np.testing.assert_allclose(weights[True], weights[False], rtol=1e-12)
