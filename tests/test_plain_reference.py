"""benchmarks/plain_sarsa.py, the plain-Python baseline of the agent benchmark, computes what okbc
computes: same seeds, same episodes, the same weights up to the order of floating-point sums."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import okbc  # noqa: F401
from okbc.agents import SarsaLambda
from okbc.bases import Fourier, KernelClustering

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import plain_sarsa

SEED = 11


def plain_seeds():
    seeds = np.random.SeedSequence(SEED).spawn(2)
    return int(seeds[0].generate_state(1)[0]), int(seeds[1].generate_state(1, dtype=np.uint64)[0])


@pytest.mark.parametrize("kind", ["clustering", "fourier", "fourier, alpha bound"])
def test_plain_reference_matches_okbc(kind):
    env_id, episodes = "MountainCar-v0", 3
    basis = KernelClustering() if kind == "clustering" else Fourier()
    bound = kind.endswith("alpha bound")
    agent = SarsaLambda(gym.make(env_id), basis, seed=SEED, alpha_bound=bound)
    ours = agent.learn(episodes=episodes)["steps"]

    env = gym.make(env_id)
    lo, high = env.observation_space.low.astype(float), env.observation_space.high.astype(float)
    plain_basis = (
        plain_sarsa.PlainKernelClustering(2, 3)
        if kind == "clustering"
        else plain_sarsa.PlainFourier(2, 3)
    )
    env_seed, rng_state = plain_seeds()
    steps, w = plain_sarsa.learn(
        env, plain_basis, episodes, agent.alpha, lo, high, rng_state, env_seed, alpha_bound=bound
    )
    np.testing.assert_array_equal(steps, ours)
    n = agent.basis.n_features
    assert w.shape == (n,)
    np.testing.assert_allclose(w, agent.w[:n], rtol=1e-7, atol=1e-9)
