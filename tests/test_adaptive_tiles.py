"""Adaptive tile coding against a direct re-implementation of its rule, and its guarantees."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from okbc.agents import TrueOnlineSarsaLambda
from okbc.agents._kernels import q_value
from okbc.bases import AdaptiveTiles


def mean(values):
    return sum(values) / len(values)  # summed in order, as the kernels do


class Tile:
    def __init__(self, low, high, n_actions):
        self.low, self.high = list(low), list(high)
        self.clear(n_actions)

    def clear(self, n_actions):
        d = len(self.low)
        self.block, self.best = [], math.inf
        self.halves = {(i, side, a): [] for i in range(d) for side in (0, 1)
                       for a in range(n_actions)}  # fmt: skip

    def holds(self, s):
        return all(lo <= x < hi or (hi == 1.0 and x >= 1.0) or (lo == 0.0 and x < 0.0)
                   for x, lo, hi in zip(s, self.low, self.high, strict=True))  # fmt: skip


class PublishedATC:
    """The rule of the module docstring, written plainly: blocks of ``patience`` TD errors per
    tile; a block not below the best splits the tile at its middle along the dimension whose
    halves' mean errors differ most (summed over the actions seen in both halves)."""

    def __init__(self, dims, n_actions, patience, min_width):
        self.n_actions, self.patience, self.min_width = n_actions, patience, min_width
        self.tiles = [Tile([0.0] * dims, [1.0] * dims, n_actions)]

    def tile_of(self, s):
        (t,) = [t for t, tile in enumerate(self.tiles) if tile.holds(s)]
        return t

    def discover(self, s, a, delta, w):
        t = self.tile_of(s)
        tile = self.tiles[t]
        for i, x in enumerate(s):
            tile.halves[i, int(x >= 0.5 * (tile.low[i] + tile.high[i])), a].append(delta)
        tile.block.append(abs(delta))
        if len(tile.block) < self.patience:
            return
        block_mean, tile.block = sum(tile.block) / self.patience, []
        if block_mean < tile.best:
            tile.best = block_mean
            return
        scores = {}
        for i in range(len(s)):
            if tile.high[i] - tile.low[i] < 2 * self.min_width:
                continue
            scores[i] = sum(
                abs(mean(tile.halves[i, 0, b]) - mean(tile.halves[i, 1, b]))
                for b in range(self.n_actions)
                if tile.halves[i, 0, b] and tile.halves[i, 1, b]
            )
        best = max(scores.values(), default=0.0)
        if best <= 0.0:
            return
        i = min(k for k, v in scores.items() if v == best)
        middle = 0.5 * (tile.low[i] + tile.high[i])
        upper = Tile(tile.low, tile.high, self.n_actions)
        tile.high[i] = upper.low[i] = middle
        tile.clear(self.n_actions)
        self.tiles.append(upper)
        w.append(list(w[t]))


def bound(basis, dims, n_actions):
    basis.bind(spaces.Box(0.0, 1.0, (dims,), dtype=np.float64), n_actions)
    return basis


def step(basis, s, a, delta, w):
    phi, active = basis.feature_matrix(s)
    basis.n_features = basis.kernels.discover(
        basis.state, basis.n_features, np.asarray(s, dtype=np.float64), a, phi, active, delta, w
    )
    return phi, active


@pytest.mark.parametrize("dims", [1, 3])
def test_splits_follow_the_published_rule(dims):
    """States drawn from a few regions, TD errors that depend on some coordinates (so halves
    differ) plus noise: every split, its dimension and its weights match the plain version."""
    basis = bound(AdaptiveTiles(patience=6, max_depth=4, initial_capacity=1), dims, 2)
    reference = PublishedATC(dims, 2, 6, 2.0**-4)
    rng = np.random.default_rng(3)
    w = np.zeros(basis.capacity)
    w_ref = [[0.0, 0.0]]
    for _ in range(1500):
        if basis.n_features + basis.room > basis.capacity:  # the agent's make_room
            basis.state = basis.kernels.grow(basis.state, 2 * basis.capacity)
            w = np.concatenate([w, np.zeros(w.shape[0])])
        s = rng.random(dims)
        a = int(rng.integers(2))
        delta = float(np.sin(6 * s[0]) + (s[-1] > 0.7) * a + rng.normal(0, 0.3))
        change = rng.normal(size=(basis.n_tiles, 2))
        w[: basis.n_features] += change.ravel()
        for row, c in zip(w_ref, change, strict=True):
            row[:] = [x + y for x, y in zip(row, c, strict=True)]
        _, active = step(basis, s, a, delta, w)
        assert active[1] // 2 == reference.tile_of(s)
        reference.discover(s, a, delta, w_ref)
        low, high = basis.tiles
        assert low.tolist() == [t.low for t in reference.tiles]
        assert high.tolist() == [t.high for t in reference.tiles]
        np.testing.assert_array_equal(w[: basis.n_features], np.ravel(w_ref))
    assert 10 <= basis.n_tiles <= 2 ** (4 * dims)  # it split; in 1-d down to max_depth


def test_a_stalled_tile_splits_along_the_dimension_its_errors_differ_on():
    basis = bound(AdaptiveTiles(patience=4), 2, 1)
    w = np.array([7.0] + [0.0] * (basis.capacity - 1))
    states = [[0.2, 0.3], [0.8, 0.3], [0.2, 0.7], [0.8, 0.7]]
    for delta in [1.0, -1.0, 1.0, -1.0]:  # a block: its mean |δ| 1 becomes the best
        step(basis, states[0] if delta > 0 else states[1], 0, delta, w)
    assert basis.n_tiles == 1
    for k in range(4):  # no better: split, along dimension 0 (left +1, right -1; dim 1 even)
        step(basis, states[k], 0, 1.0 if k % 2 == 0 else -1.0, w)
    assert basis.n_tiles == 2
    low, high = basis.tiles
    assert low.tolist() == [[0.0, 0.0], [0.5, 0.0]] and high.tolist() == [[0.5, 1.0], [1.0, 1.0]]
    assert w[1] == 7.0  # the new half starts at the tile's weight: Q changes nowhere
    for s in states:
        phi, active = basis.feature_matrix(np.array(s))
        assert q_value(phi, active, w, 0) == 7.0


def test_a_block_that_lowers_the_error_does_not_split():
    basis = bound(AdaptiveTiles(patience=2), 1, 1)
    w = np.zeros(basis.capacity)
    for delta in [4.0, -4.0, 2.0, -2.0, 1.0, -1.0, 0.5, 0.5]:  # every block below the last
        step(basis, [0.2 if delta > 0 else 0.9], 0, delta, w)
    assert basis.n_tiles == 1


def test_initial_tiles_make_a_regular_grid():
    basis = bound(AdaptiveTiles(initial_tiles=4), 2, 3)
    assert basis.n_tiles == 16 and basis.n_features == 48
    low, high = basis.tiles
    assert sorted(map(tuple, low.tolist())) == [(x, y) for x in (0, 0.25, 0.5, 0.75)
                                                for y in (0, 0.25, 0.5, 0.75)]  # fmt: skip
    np.testing.assert_array_equal(high - low, 0.25)


def trained():
    agent = TrueOnlineSarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0", max_steps=500),
                                  AdaptiveTiles(patience=10), seed=2)  # fmt: skip
    agent.learn(episodes=3)
    assert agent.basis.n_tiles > 8
    return agent.basis


def edited(arrays, name, index, value):
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays[name][index] = value
    return arrays


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: edited(a, "split_dim", 0, 5), "split dimensions must be"),
        (lambda a: edited(a, "child", 0, 0), "children must come after it"),
        (lambda a: edited(a, "child", 0, 10**6), "children must come after it"),
        (lambda a: edited(a, "split_at", 0, 0.3), "in the middle"),
        (lambda a: edited(a, "block_count", 0, 10), "below patience"),
        (lambda a: edited(a, "half_count", 0, -1), "counts must be in \\[0, 2\\*\\*53\\]"),
        (lambda a: {**a, "best": a["best"][:-1]}, "of shape"),
    ],
)
def test_a_crafted_tree_is_refused_before_numba_walks_it(edit, message):
    basis = trained()
    arrays = edit(basis.arrays())
    with pytest.raises(ValueError, match=message):
        basis.set_state(arrays, basis.n_features)


def test_a_tile_listed_twice_or_a_shared_child_is_refused():
    basis = trained()
    arrays = basis.arrays()
    leaves = np.flatnonzero(arrays["split_dim"][: 2 * basis.n_tiles - 1] == -1)
    twice = edited(arrays, "leaf_feature", leaves[1], arrays["leaf_feature"][leaves[0]])
    with pytest.raises(ValueError, match="each once"):
        basis.set_state(twice, basis.n_features)
    inner = np.flatnonzero(arrays["split_dim"][: 2 * basis.n_tiles - 1] != -1)
    shared = edited(arrays, "child", inner[-1], arrays["child"][inner[-2]])
    with pytest.raises(ValueError, match=r"child of exactly one node|come after it"):
        basis.set_state(shared, basis.n_features)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"patience": 0}, "patience must be"),
        ({"initial_tiles": 3}, "power of 2"),
        ({"max_depth": 0}, "max_depth must be"),
        ({"max_depth": 2, "initial_tiles": 8}, "finer than max_depth"),
        ({"max_tiles": 0}, "max_tiles must be"),
    ],
)
def test_bad_parameters_are_refused(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        AdaptiveTiles(**kwargs)
