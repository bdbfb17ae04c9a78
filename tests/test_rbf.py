"""RBF: Gaussians on a grid, per action; normalised ones sum to 1; they learn."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import SarsaLambda
from okbc.bases import RBF


def bound(basis, dims=2, actions=3):
    basis.bind(spaces.Box(np.zeros(dims), np.ones(dims), dtype=np.float64), actions)
    return basis


def features(basis, s):
    return basis.feature_matrix(s)[0]


def by_hand(s, n_centers, width, normalized):
    axis = np.linspace(0, 1, n_centers)
    centres = np.array([(x, y) for x in axis for y in axis])
    values = np.exp(-((centres - s) ** 2).sum(axis=1) / (2 * width**2))
    return values / values.sum() if normalized else values


@pytest.mark.parametrize("normalized", [False, True])
@pytest.mark.parametrize("width", [None, 0.1])
def test_features_are_gaussians_on_a_grid_per_action(normalized, width):
    basis = bound(RBF(n_centers=4, width=width, normalized=normalized))
    assert basis.n_features == 16 * 3
    s = np.array([0.3, 0.8])
    phi = features(basis, s)
    expected = by_hand(s, 4, width or 1 / 3, normalized)
    for a in range(3):
        np.testing.assert_allclose(phi[16 * a : 16 * (a + 1), a], expected, rtol=1e-12)
        assert not np.delete(phi[:, a], np.s_[16 * a : 16 * (a + 1)]).any()
    if normalized:
        np.testing.assert_allclose(phi.sum(axis=0), 1.0)
    row, active = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
    basis.kernels.refresh(basis.state, 20, s, row, active)
    np.testing.assert_array_equal(row[20], phi[20])


def test_the_nearest_centre_is_the_largest_feature():
    basis = bound(RBF(n_centers=5), actions=1)
    phi = features(basis, [0.25, 0.75])[:, 0]
    assert phi.argmax() == 1 * 5 + 3 and phi.max() == 1.0  # centre (0.25, 0.75)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"n_centers": 1}, ValueError, "n_centers must be an int >= 2"),
        ({"width": 0.0}, ValueError, r"width must be in \(0, inf\]"),
        ({"normalized": "yes"}, TypeError, "normalized must be true or false"),
    ],
)
def test_bad_settings_are_refused(kwargs, error, message):
    with pytest.raises(error, match=message):
        RBF(**kwargs)


@pytest.mark.parametrize("normalized", [False, True])
def test_sarsa_lambda_with_rbfs_learns_mountain_car(normalized):
    alpha = 0.5 if normalized else 0.05
    curves = [
        SarsaLambda(
            gym.make("okbc/MountainCar-RLGlue-v0", max_steps=5000),
            RBF(n_centers=8, normalized=normalized),
            alpha=alpha,
            seed=s,
        ).learn(episodes=30)["steps"]
        for s in range(3)
    ]
    curve = np.mean(curves, axis=0)
    assert curve[-5:].mean() < 250
    assert curve[-5:].mean() < 0.6 * curve[0]  # RBFs generalise: episode 1 is already short
