"""Optimistic state clustering: its defaults are the design the second attempt chose, and the
prior at Q = 0 makes a learned agent optimistic where no centre is, continuous where centres
are (the prior's kernel arithmetic is tested in test_state_clustering.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import okbc  # noqa: F401
from okbc.agents import TrueOnlineSarsaLambda
from okbc.bases import BASES, OptimisticClustering, StateClustering

DESIGN = {
    "width": 0.05,
    "levels": 1,
    "k_min": 0.8,
    "eta": 0.0,
    "normalized": True,
    "new_weight": "continuous",
    "max_centres": None,
    "state_bounds": None,
    "initial_capacity": 16,
    "prior_mass": 2.0,
}


def test_its_defaults_are_the_design_and_its_step_a_quarter_of_the_error():
    assert BASES["optimistic_clustering"] is OptimisticClustering
    assert OptimisticClustering().get_params() == DESIGN
    assert OptimisticClustering().new_weight == "q"  # continuous, normalised
    agent = TrueOnlineSarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0"), OptimisticClustering())
    assert agent.alpha == 0.25 and agent.normalize_alpha


def learned(prior_mass: float) -> TrueOnlineSarsaLambda:
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_episode_steps=300)
    agent = TrueOnlineSarsaLambda(env, OptimisticClustering(prior_mass=prior_mass), seed=3)
    agent.learn(episodes=2)
    return agent


@pytest.mark.parametrize("prior_mass", [2.0, 0.0])
def test_unvisited_states_look_as_good_as_zero_only_with_the_prior(prior_mass):
    agent = learned(prior_mass)
    visited = agent.basis.centres[0]  # the first state of the first episode
    unvisited = np.array([0.45, 0.06])  # by the goal at full speed: not reached in 600 steps
    assert np.linalg.norm((agent.basis.centres - unvisited) / agent.basis.span, axis=1).min() > 0.3
    assert agent.q_values(visited).max() < -1.0  # every step there cost -1
    far = agent.q_values(unvisited)
    if prior_mass:
        np.testing.assert_allclose(far, 0.0, atol=1e-9)  # optimism where no centre is
    else:
        assert far.max() < -1.0  # the nearest centres' (pessimistic) values


def test_it_refuses_what_state_clustering_refuses():
    with pytest.raises(ValueError, match="prior_mass"):
        OptimisticClustering(prior_mass=-1.0)
    with pytest.raises(ValueError, match="needs normalized=True"):
        OptimisticClustering(normalized=False)
    assert issubclass(OptimisticClustering, StateClustering)
