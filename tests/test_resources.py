"""What cannot fit is refused before anything is allocated, with the value and the limit named;
seeding many runs costs O(1) per run."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import OnlineLSPI, SarsaLambda
from okbc.bases import RBF, Fourier, KernelClustering, TileCoding
from okbc.bases.base import MAX_FEATURES
from okbc.experiments import Experiment
from okbc.experiments.config import MAX_RUNS


def bind(basis, dims: int, actions: int = 3):
    basis.bind(spaces.Box(np.zeros(dims), np.ones(dims), dtype=np.float64), actions)
    return basis


@pytest.mark.parametrize(
    ("basis", "dims", "message"),
    [
        (Fourier(order=60), 4, r"Fourier\(order=60\) in 4 dimensions would have 41,537,523"),
        (RBF(n_centers=100), 4, r"RBF\(n_centers=100\) in 4 dimensions would have 300,000,000"),
        (TileCoding(8, 40), 4, r"TileCoding\(n_tilings=8, n_tiles=40\) with exact indices"),
    ],
)
def test_a_basis_too_large_to_allocate_is_refused_first(basis, dims, message):
    with pytest.raises(ValueError, match=message + ".*more than okbc's limit of 4,194,304"):
        bind(basis, dims)  # before allocating: order 60 used to end in a raw MemoryError


def test_the_largest_allowed_bases_still_bind():
    bind(Fourier(order=3), 6)  # 12,288 features
    assert bind(TileCoding(8, 8, memory_size=MAX_FEATURES), 6).n_features == MAX_FEATURES


@pytest.mark.parametrize("name", ["initial_capacity", "max_clusters"])
def test_the_clusterings_capacities_are_bounded(name):
    with pytest.raises(ValueError, match=rf"{name} must be an int >= 1 and <= 4,194,304"):
        KernelClustering(**{name: 10**12})
    with pytest.raises(ValueError, match=r"memory_size must be an int >= 1 and <= 4,194,304"):
        TileCoding(memory_size=10**12)


def test_an_unbounded_clustering_stops_at_the_limit():
    assert bind(KernelClustering(), 2).max_features == MAX_FEATURES


def test_run_seeds_are_the_spawned_children_and_cheap_for_many_runs():
    exp = Experiment(task="mountain_car", basis="fourier", runs=5, seed=9)
    children = np.random.SeedSequence(9).spawn(5)
    assert [exp.run_seed(r) for r in range(5)] == [int(c.generate_state(1)[0]) for c in children]
    many = Experiment(task="mountain_car", basis="fourier", runs=MAX_RUNS, seed=9)
    assert many.run_seed(3) == exp.run_seed(3)  # spawned directly, not after all the others


def test_a_clustering_that_creates_a_cluster_per_step_is_warned_of_once():
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=6000)
    agent = SarsaLambda(env, KernelClustering(sigma0=0.0005), seed=0)
    with pytest.warns(RuntimeWarning, match=r"created .* clusters in .* steps.*max_clusters") as w:
        agent.learn(episodes=3)
    assert len([x for x in w if issubclass(x.category, RuntimeWarning)]) == 1
    capped = SarsaLambda(env, KernelClustering(sigma0=0.0005, max_clusters=20_000), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a capped basis is the user's choice: no warning
        capped.learn(episodes=1)


def test_a_healthy_clustering_is_not_warned_of():
    agent = SarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0"), KernelClustering(), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        agent.learn(episodes=5)


def test_online_lspi_refuses_an_inverse_that_cannot_fit():
    env = gym.make("okbc/MountainCar-RLGlue-v0")
    with pytest.raises(ValueError, match=r"max_features must be an int >= 1 and <= 16,384"):
        OnlineLSPI(env, KernelClustering(), max_features=10**6)
