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
        self.lowest = None
        self.block, self.best = [], math.inf  # okbc's earlier rule
        self.halves = {(i, side, a): [] for i in range(d) for side in (0, 1)
                       for a in range(n_actions)}  # fmt: skip
        self.changed = {(i, side): 0 for i in range(d) for side in (0, 1)}

    def holds(self, s):
        return all(lo <= x < hi or (hi == 1.0 and x >= 1.0) or (lo == 0.0 and x < 0.0)
                   for x, lo, hi in zip(s, self.low, self.high, strict=True))  # fmt: skip


def argmax(values):
    best, chosen = -math.inf, 0
    for a, v in enumerate(values):
        if v > best:
            best, chosen = v, a
    return chosen, best


class PublishedATC:
    """Whiteson, Taylor & Stone's rule as the module docstring reads it, written plainly: each
    tile's lowest |δ|; one count of the updates since any update lowered its tile's; at
    ``patience`` the (tile, dimension) the criterion rates highest over all tiles splits (a
    half's value: the tile's weight plus the half's mean error less the tile's)."""

    def __init__(self, dims, n_actions, patience, min_width, criterion="value"):
        self.n_actions, self.patience, self.min_width = n_actions, patience, min_width
        self.criterion = criterion
        self.tiles = [Tile([0.0] * dims, [1.0] * dims, n_actions)]
        self.since = 0

    def tile_of(self, s):
        (t,) = [t for t, tile in enumerate(self.tiles) if tile.holds(s)]
        return t

    def value(self, tile, weights, i, side, a):
        lower, upper = tile.halves[i, 0, a], tile.halves[i, 1, a]
        if not (lower and upper):
            return weights[a]
        tile_mean = (sum(lower) + sum(upper)) / (len(lower) + len(upper))
        return weights[a] + mean(upper if side else lower) - tile_mean

    def half_greedy(self, tile, weights, i, side):
        return argmax([self.value(tile, weights, i, side, a) for a in range(self.n_actions)])

    def discover(self, s, a, delta, w):
        t = self.tile_of(s)
        tile = self.tiles[t]
        tile_greedy = argmax(w[t])[0]
        for i, x in enumerate(s):
            side = int(x >= 0.5 * (tile.low[i] + tile.high[i]))
            tile.halves[i, side, a].append(delta)
            if (
                self.criterion == "policy"
                and self.half_greedy(tile, w[t], i, side)[0] != tile_greedy
            ):
                tile.changed[i, side] += 1
        if tile.lowest is None or abs(delta) < tile.lowest:
            tile.lowest, self.since = abs(delta), 0
            return
        self.since += 1
        if self.since < self.patience:
            return
        self.since = 0
        best, chosen = 0.0, None
        for t, tile in enumerate(self.tiles):
            for i in range(len(s)):
                if tile.high[i] - tile.low[i] < 2 * self.min_width:
                    continue
                if self.criterion == "policy":
                    score = float(tile.changed[i, 0] + tile.changed[i, 1])
                else:
                    score = abs(self.half_greedy(tile, w[t], i, 0)[1]
                                - self.half_greedy(tile, w[t], i, 1)[1])  # fmt: skip
                if score > best:
                    best, chosen = score, (t, i)
        if chosen is None:
            return
        self.split(*chosen, w)

    def split(self, t, i, w):
        tile = self.tiles[t]
        middle = 0.5 * (tile.low[i] + tile.high[i])
        upper = Tile(tile.low, tile.high, self.n_actions)
        tile.high[i] = upper.low[i] = middle
        tile.clear(self.n_actions)
        self.tiles.append(upper)
        w.append(list(w[t]))  # both halves start at the tile's weights


class PublishedBlocks(PublishedATC):
    """okbc's earlier rule (``rule="blocks"``), written plainly: blocks of ``patience`` TD
    errors per tile; a block not below the best splits the tile at its middle along the
    dimension whose halves' mean errors differ most (summed over the actions seen in both)."""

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
        self.split(t, i, w)


def bound(basis, dims, n_actions):
    basis.bind(spaces.Box(0.0, 1.0, (dims,), dtype=np.float64), n_actions)
    return basis


def step(basis, s, a, delta, w):
    phi, active = basis.feature_matrix(s)
    basis.n_features = basis.kernels.discover(
        basis.state, basis.n_features, np.asarray(s, dtype=np.float64), a, phi, active, delta, w
    )
    return phi, active


@pytest.mark.parametrize(("rule", "criterion"), [("whiteson", "value"), ("whiteson", "policy"),
                                               ("blocks", "value")])  # fmt: skip
@pytest.mark.parametrize("dims", [1, 3])
@pytest.mark.parametrize("moved", ["every tile", "one tile"])
def test_splits_follow_the_published_rule(dims, rule, criterion, moved):
    """States drawn at random, TD errors that depend on some coordinates (so halves differ)
    plus noise, and weights that learning moves elsewhere (every tile's, or one tile's a step,
    so that most tiles' value ratings are kept from earlier stalls): every split, its tile,
    dimension and the weights it gives the halves match the plain version, which rates every
    tile afresh."""
    settings = {"patience": 6, "criterion": criterion, "rule": rule}
    basis = bound(AdaptiveTiles(**settings, max_depth=4, initial_capacity=1), dims, 2)
    published = PublishedBlocks if rule == "blocks" else PublishedATC
    reference = published(dims, 2, 6, 2.0**-4, criterion)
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
        change = rng.normal(0.0, 0.05, size=(basis.n_tiles, 2))  # small: greedy actions flip
        if moved == "one tile":
            change[np.arange(basis.n_tiles) != rng.integers(basis.n_tiles)] = 0.0  # x + 0 is x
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


def test_the_stalled_count_is_global_and_the_criterion_chooses_the_tile():
    """Two tiles; errors that lower nothing accumulate in the left one, but the right one's
    halves differ: the right one splits, along the dimension where they differ."""
    basis = bound(AdaptiveTiles(patience=3, initial_tiles=2), 2, 1)
    assert basis.n_tiles == 4
    w = np.zeros(basis.capacity)
    left = basis.feature_matrix(np.array([0.1, 0.1]))[1][1]
    right = basis.feature_matrix(np.array([0.9, 0.9]))[1][1]
    w[right] = 7.0
    for s, delta in (([0.6, 0.9], 4.0), ([0.9, 0.9], -4.0)):  # the right tile: dimension 0
        step(basis, s, 0, delta, w)  # its first update sets its lowest: the count restarts
    step(basis, [0.1, 0.1], 0, 1.0, w)  # the left tile's lowest: 1
    for _ in range(2):
        step(basis, [0.1, 0.1], 0, 2.0, w)  # not lower: 1, 2 of 3
    step(basis, [0.9, 0.9], 0, -5.0, w)  # the right tile's |δ| 5 > 4: the third, a split
    assert basis.n_tiles == 5
    low, high = basis.tiles
    assert low[right].tolist() == [0.5, 0.5] and high[right].tolist() == [0.75, 1.0]
    assert low[4].tolist() == [0.75, 0.5] and high[4].tolist() == [1.0, 1.0]
    assert w[4] == w[right] == 7.0  # both halves start at the tile's weight: Q changes nowhere
    assert left != right


def test_an_update_that_lowers_its_tiles_error_restarts_the_count():
    basis = bound(AdaptiveTiles(patience=2), 1, 1)
    w = np.zeros(basis.capacity)
    for delta in [4.0, -3.0, 2.0, -1.0, 0.5, 0.25, -0.1]:  # every |δ| below the last
        step(basis, [0.2 if delta > 0 else 0.9], 0, delta, w)
    assert basis.n_tiles == 1
    for delta in [1.0, -1.0]:  # two updates that lower nothing: a split
        step(basis, [0.2 if delta > 0 else 0.9], 0, delta, w)
    assert basis.n_tiles == 2


def test_the_policy_criterion_counts_where_a_halfs_greedy_action_differs_from_the_tiles():
    """One tile over two dimensions, two actions, weights 0 (the tile's greedy action is 0):
    errors of +1 and -1 that make, along dimension 1, the upper half prefer action 1 (its
    errors for 1 are above the tile's mean, for 0 below) at the 6th and 8th updates; along
    dimension 0 no half prefers 1 until the 9th, which splits (patience 8) along dimension 1."""
    basis = bound(AdaptiveTiles(patience=8, criterion="policy"), 2, 2)
    w = np.zeros(basis.capacity)
    updates = [([0.2, 0.2], 0, 1.0), ([0.2, 0.8], 1, 1.0), ([0.8, 0.2], 0, 1.0),
               ([0.8, 0.8], 1, 1.0), ([0.2, 0.2], 1, -1.0), ([0.2, 0.8], 0, -1.0),
               ([0.8, 0.2], 1, -1.0), ([0.8, 0.8], 0, -1.0)]  # fmt: skip
    for s, a, delta in updates:  # the first sets the lowest |δ|, 1; the others do not lower it
        step(basis, s, a, delta, w)
    assert basis.n_tiles == 1
    # per half: dimension 0 lower, upper; dimension 1 lower, upper
    assert basis.arrays()["half_changed"][0].tolist() == [0, 0, 0, 2]
    step(basis, [0.8, 0.8], 1, 1.0, w)  # the 8th update since: a split
    assert basis.n_tiles == 2
    _, high = basis.tiles
    assert high[0].tolist() == [1.0, 0.5]  # cut along dimension 1


def test_blocks_stalled_tile_splits_along_the_dimension_its_errors_differ_on():
    basis = bound(AdaptiveTiles(patience=4, rule="blocks"), 2, 1)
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


def test_blocks_block_that_lowers_the_error_does_not_split():
    basis = bound(AdaptiveTiles(patience=2, rule="blocks"), 1, 1)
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
                                  AdaptiveTiles(patience=2), seed=2)  # fmt: skip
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
        (lambda a: edited(a, "since", 0, 10), "below patience"),
        (lambda a: edited(a, "block_count", 0, 10), "below patience"),
        (lambda a: edited(a, "block_sum", 0, np.inf), "sums finite"),
        (lambda a: edited(a, "half_count", 0, -1), "counts must be in \\[0, 2\\*\\*53\\]"),
        (lambda a: edited(a, "half_changed", 0, -1), "counts must be in"),
        (lambda a: edited(a, "lowest", 0, np.inf), "lowest errors must be finite"),
        (lambda a: edited(a, "lowest", 0, -0.5), "lowest errors must be finite"),
        (lambda a: edited(a, "half_sum", 0, np.nan), "sums finite"),
        (lambda a: {**a, "lowest": a["lowest"][:-1]}, "of shape"),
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
        ({"criterion": "values"}, "criterion must be one of"),
        ({"rule": "paper"}, "rule must be one of"),
        ({"initial_tiles": 3}, "power of 2"),
        ({"max_depth": 0}, "max_depth must be"),
        ({"max_depth": 2, "initial_tiles": 8}, "finer than max_depth"),
        ({"max_tiles": 0}, "max_tiles must be"),
    ],
)
def test_bad_parameters_are_refused(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        AdaptiveTiles(**kwargs)
