"""Tile coding: the active tiles are tiles3's, binary, n_tilings per pair, alpha / n_tilings."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import SarsaLambda, sarsa_lambda
from okbc.bases import TileCoding, tile_coding


def tiles3(iht: dict, numtilings: int, floats, ints=()):
    """Sutton's tiles3 ``tiles``, transcribed: its index arithmetic with an index hash table."""
    qfloats = [math.floor(f * numtilings) for f in floats]
    result = []
    for tiling in range(numtilings):
        tiling_x2 = tiling * 2
        coords = [tiling]
        b = tiling
        for q in qfloats:
            coords.append((q + b) // numtilings)
            b += tiling_x2
        coords.extend(ints)
        result.append(iht.setdefault(tuple(coords), len(iht)))
    return result


def bound(basis, dims, actions):
    basis.bind(spaces.Box(np.zeros(dims), np.ones(dims), dtype=np.float64), actions)
    return basis


def active(basis, s):
    return basis.feature_matrix(s)[0]


@pytest.mark.parametrize(("n_tilings", "n_tiles", "dims"), [(8, 8, 2), (4, 5, 3), (8, 3, 4)])
def test_active_tiles_are_tiles3s_on_random_points(n_tilings, n_tiles, dims):
    """The same partition of (tiling, tile, action) as tiles3: one okbc feature per tiles3
    tile, and back."""
    basis = bound(TileCoding(n_tilings, n_tiles), dims, 3)
    iht: dict = {}
    ours_of: dict[int, int] = {}  # tiles3 index -> okbc feature
    points = np.random.default_rng(0).random((400, dims))
    for s in points:
        phi = active(basis, s)
        for a in range(3):
            ours = sorted(np.flatnonzero(phi[:, a]))
            theirs = tiles3(iht, n_tilings, list(s * n_tiles), [a])
            assert len(ours) == n_tilings == len(set(theirs))
            tiling_of = {f: ((f % basis.state[0]["per_action"][0]) // basis.state[0][
                "per_tiling"][0]) for f in ours}  # fmt: skip
            by_tiling = {tiling_of[f]: f for f in ours}
            for tiling, index in enumerate(theirs):
                assert ours_of.setdefault(index, by_tiling[tiling]) == by_tiling[tiling]
    assert len(set(ours_of.values())) == len(ours_of) == len(iht)  # a bijection
    assert len(iht) > 10 * n_tilings  # the points visited many tiles


def test_features_are_binary_with_one_tile_per_tiling_and_action():
    basis = bound(TileCoding(8, 8), 2, 3)
    phi = active(basis, [0.3, 0.7])
    assert set(np.unique(phi)) == {0.0, 1.0}
    assert (phi.sum(axis=0) == 8).all()
    blocks = [set(np.flatnonzero(phi[:, a]) // (basis.n_features // 3)) for a in range(3)]
    assert blocks == [{0}, {1}, {2}]  # each action its own features
    row, rows = np.zeros_like(phi), np.zeros(len(phi) + 1, dtype=np.int64)
    j = int(np.flatnonzero(phi[:, 1])[3])
    basis.kernels.refresh(basis.state, j, np.array([0.3, 0.7]), row, rows)
    np.testing.assert_array_equal(row[j], phi[j])
    assert list(rows[: rows[0] + 1]) == [1, j]
    # 8 tilings x 3 actions listed, ascending: the learners touch these 24 rows only
    listed = basis.feature_matrix([0.3, 0.7])[1]
    assert list(listed[1 : listed[0] + 1]) == sorted(np.flatnonzero(phi.any(axis=1)))


def test_nearby_states_share_tiles_and_far_ones_none():
    basis = bound(TileCoding(8, 8), 2, 1)
    here, near, far = (active(basis, s)[:, 0] for s in ([0.5, 0.5], [0.53, 0.5], [0.9, 0.1]))
    assert 4 <= here @ near < 8
    assert here @ far == 0


def test_states_beyond_the_bounds_count_as_at_the_bound():
    basis = bound(TileCoding(8, 8), 2, 1)
    np.testing.assert_array_equal(active(basis, [1.7, -0.2]), active(basis, [1.0, 0.0]))


def test_each_weight_moves_by_alpha_over_n_tilings():
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), TileCoding(8, 8), alpha=1.2, lam=0.0)
    np.testing.assert_array_equal(agent.scale, 1 / 8)
    n = agent.basis.n_features
    phi, rows = agent.basis.feature_matrix([0.4, 0.5])
    learner = tuple(agent.arrays[name] for name in SarsaLambda.array_names)
    sarsa_lambda.update(
        learner,
        agent.w,
        agent.scale,
        phi,
        rows,
        0,
        phi,
        rows,
        -1,
        np.zeros(3),
        False,
        n,
        -1.0,
        True,
        agent.settings,
    )  # a terminal step from w = 0: delta = -1
    np.testing.assert_allclose(agent.w[phi[:, 0] == 1], 1.2 / 8 * -1.0)
    assert np.count_nonzero(agent.w) == 8


def test_hashing_into_a_fixed_memory():
    basis = bound(TileCoding(8, 8, memory_size=512), 4, 3)
    assert basis.n_features == 512
    points = np.random.default_rng(1).random((200, 4))
    used = set()
    for s in points:
        phi = active(basis, s)
        assert (phi.sum(axis=0) == 8).all()  # a collision counts twice, as in tiles3
        used |= set(np.flatnonzero(phi.sum(axis=1)))
    assert len(used) > 400  # the hash spreads over the memory
    again = bound(TileCoding(8, 8, memory_size=512), 4, 3)
    np.testing.assert_array_equal(active(again, points[0]), active(basis, points[0]))


@pytest.mark.parametrize("dims", [1, 2, 4])
def test_a_large_memory_gives_distinct_tiles_distinct_features(dims):
    """Hashed into 2^40 features, distinct (tiling, tile, action) must not collide (about
    1e-5 expected collisions): the hash depends on all of them, not on sums of them."""
    exact = bound(TileCoding(8, 8), dims, 3)
    hashed = bound(TileCoding(8, 8, memory_size=64), dims, 3)
    hashed.state[0]["memory_size"] = 1 << 40  # past okbc's limit: the hash itself, unallocated
    pairs = {}
    for s in np.random.default_rng(2).random((2000, dims)):
        for a in range(3):
            for tiling in range(8):
                key = tile_coding.active_tile(exact.state, s, tiling, a)
                pairs.setdefault(key, tile_coding.active_tile(hashed.state, s, tiling, a))
    assert len(set(pairs.values())) == len(pairs)


def test_too_many_exact_features_ask_for_hashing():
    with pytest.raises(
        ValueError,
        match=r"exact indices in 6 dimensions would have .* more than okbc.s limit.*memory_size",
    ):
        bound(TileCoding(8, 8), 6, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_tilings": 0}, "n_tilings must be an int >= 1"),
        ({"n_tiles": 2.5}, "n_tiles must be an int >= 1"),
        ({"memory_size": 0}, "memory_size must be an int >= 1"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        TileCoding(**kwargs)


def test_sarsa_lambda_with_tile_coding_learns_mountain_car():
    curves = [
        SarsaLambda(
            gym.make("okbc/MountainCar-RLGlue-v0", max_steps=5000), TileCoding(), alpha=0.5,
            lam=0.9, traces="replacing", seed=s,
        ).learn(episodes=30)["steps"]
        for s in range(3)
    ]  # fmt: skip
    curve = np.mean(curves, axis=0)
    assert curve[-5:].mean() < 200
    assert curve[-5:].mean() < 0.5 * curve[:5].mean()


def test_exact_indices_give_identical_numbers_on_both_paths():
    runs = []
    for path in ("compiled", "generic"):
        env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=400)
        agent = SarsaLambda(env, TileCoding(), traces="replacing", seed=5, path=path)
        runs.append((agent.learn(episodes=3)["steps"], agent.w))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
