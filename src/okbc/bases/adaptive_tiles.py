"""Adaptive tile coding (Whiteson, Taylor & Stone, 2007): one tiling that starts coarse and splits
a tile in two when the agent's updates stop reducing the Bellman error.

Tiles: axis-aligned boxes of the scaled state space, kept as the leaves of a binary tree (each
split cuts a tile at its middle along one dimension), ``initial_tiles`` per dimension at the
start (1: one tile for the whole space, the paper's "few tiles" at their fewest). A state lies
in exactly one tile; each tile has one weight per action (feature t, action a is row
``t * n_actions + a``).

When to split (the paper's rule, as read): every tile keeps the lowest Bellman error |δ| an
update in it has shown; one global count holds the updates since any update lowered its tile's
lowest. When that count reaches ``patience`` (the paper's p) learning has stalled: one tile
splits and the count starts again. A new tile's first update sets its lowest (and so resets the
count).

Which tile, along which dimension (the paper's criteria, over every tile): each tile keeps
potential sub-tiles, the two halves of it along each dimension, each with a value per action.
The paper's sub-tiles learn their own Q-values with the learner's update towards the same
targets; a basis sees the TD error only after the learner has moved the tile's weight (not the
target), so each half here estimates the value it would have as the tile's weight plus the
half's mean TD error less the tile's (the least-squares weight a half would add to its tile).
``criterion="value"`` splits where the two halves' values (the max over actions) differ most;
``"policy"`` where their greedy actions differ from the tile's most often (counted over the
updates in each half). Both new tiles start at the tile's weights, so Q changes nowhere: giving
them the halves' estimates instead learned worse in development runs (Mountain Car, RL-Glue,
100 episodes, seeds 7000-7004: 333-1,600 against 308-727 mean steps per episode), as did the
policy criterion (436-1,436). The left half keeps the tile's feature, the right half is a new
one. A dimension narrower than 2^-``max_depth`` of its range is not split further;
``max_tiles`` caps the tiles.

``rule="blocks"`` is okbc's earlier rule, kept as an option: each tile's own blocks of
``patience`` updates, a block whose mean |δ| is not below the tile's best block splitting that
tile, along the dimension whose halves' mean errors differ most (summed over actions).

Cost: a step updates one tile's halves (O(dimensions × actions)); a split by the paper's rule
rates every tile, at most once per ``patience`` updates. The value criterion's rating of a tile
is kept with the weights it was computed from and computed again only where those or the
tile's halves have changed since (the same choice, bit for bit): rating every tile's halves at
every stall made a run's cost grow with the square of its tiles (1,500 steps per second at
about 100,000 tiles on Mountain Car with patience 10).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from okbc._jit import njit
from okbc.bases.base import MAX_FEATURES, BasisKernels, UnitBasis, fixed_adapt, grow_rows, list_row
from okbc.validation import MAX_COUNT, check_choice, check_int

MAX_DEPTH = 30  # halvings per dimension: 2^-30 of a range is below float32's resolution
# The kernels receive the state as a plain tuple, read through these indices. The tree (SPLIT_DIM
# ... LEAF_FEATURE) and the tiles' statistics are saved; LOW, HIGH and LEAF_NODE are rebuilt
# from the tree, by the check that it is one.
(
    CONSTANTS, SPLIT_DIM, SPLIT_AT, CHILD, LEAF_FEATURE, N_NODES, LOW, HIGH, LEAF_NODE,
    LOWEST, SINCE, HALF_SUM, HALF_COUNT, HALF_CHANGED, BLOCK_SUM, BLOCK_COUNT,
    RATED_WEIGHTS, RATING, RATED_DIM,
) = range(19)  # fmt: skip
LEAF = -1  # SPLIT_DIM of a leaf
NO_ERROR = -1.0  # LOWEST of a tile no update has fallen in (an |δ| is never negative)
# A tile's value-criterion rating (RATING, RATED_DIM) holds while its weights equal RATED_WEIGHTS
# (rebuilt, not saved): NaN there, equal to no weight, marks it to be rated again.
STALE = np.nan
CRITERIA = ("value", "policy")
RULES = ("whiteson", "blocks")
LEARNED = {  # what save() stores, and where it lives in the state
    "split_dim": SPLIT_DIM,
    "split_at": SPLIT_AT,
    "child": CHILD,
    "leaf_feature": LEAF_FEATURE,
    "lowest": LOWEST,
    "since": SINCE,
    "half_sum": HALF_SUM,
    "half_count": HALF_COUNT,
    "half_changed": HALF_CHANGED,
    "block_sum": BLOCK_SUM,
    "block_count": BLOCK_COUNT,
}
NODE_ARRAYS = ("split_dim", "split_at", "child", "leaf_feature")  # two nodes per tile
CONSTANT_FIELDS = np.dtype(
    [
        ("patience", np.int64),
        ("max_tiles", np.int64),
        ("min_width", np.float64),
        ("n_actions", np.int64),
        ("policy", np.bool_),  # the policy criterion, else the value criterion
        ("blocks", np.bool_),  # okbc's earlier rule, else Whiteson et al.'s
    ]
)


@njit(cache=True)
def leaf_of(state, s):
    """The tree node of the tile that holds s (states beyond the bounds: the nearest tile)."""
    split_dim, split_at, child = state[SPLIT_DIM], state[SPLIT_AT], state[CHILD]
    node = 0
    while split_dim[node] != LEAF:
        node = child[node] + (s[split_dim[node]] >= split_at[node])
    return node


@njit(cache=True)
def features(state, n, s, phi, active):
    """The tile of s: row t * n_actions + a is 1 in column a; its rows are the list."""
    n_actions = phi.shape[1]
    for k in range(1, active[0] + 1):
        phi[active[k]] = 0.0
    t = state[LEAF_FEATURE][leaf_of(state, s)]
    for a in range(n_actions):
        phi[t * n_actions + a, a] = 1.0
        active[a + 1] = t * n_actions + a
    active[0] = n_actions


@njit(cache=True)
def refresh(state, j, s, phi, active):
    n_actions = phi.shape[1]
    t, a = divmod(j, n_actions)
    phi[j] = 0.0
    if state[LEAF_FEATURE][leaf_of(state, s)] == t:
        phi[j, a] = 1.0
        list_row(active, j)


@njit(cache=True)
def clear_statistics(state, t):
    state[LOWEST][t] = NO_ERROR
    state[HALF_SUM][t] = 0.0
    state[HALF_COUNT][t] = 0
    state[HALF_CHANGED][t] = 0
    state[BLOCK_SUM][t] = 0.0
    state[BLOCK_COUNT][t] = 0


@njit(cache=True)
def mark_stale(state, t):
    state[RATED_WEIGHTS][t, 0] = STALE


@njit(cache=True)
def split(state, t, d, m):
    """Cut tile t at its middle along dimension d: t keeps the lower half, new tile m the upper;
    both start without statistics."""
    split_dim, split_at, child, leaf_feature = (
        state[SPLIT_DIM], state[SPLIT_AT], state[CHILD], state[LEAF_FEATURE],
    )  # fmt: skip
    low, high, leaf_node, n_nodes = state[LOW], state[HIGH], state[LEAF_NODE], state[N_NODES]
    node, left = leaf_node[t], n_nodes[0]
    middle = 0.5 * (low[t, d] + high[t, d])
    split_dim[node], split_at[node], child[node], leaf_feature[node] = d, middle, left, -1
    for k in (left, left + 1):
        split_dim[k], child[k] = LEAF, 0
    leaf_feature[left], leaf_feature[left + 1] = t, m
    leaf_node[t], leaf_node[m] = left, left + 1
    n_nodes[0] = left + 2
    for i in range(low.shape[1]):
        low[m, i], high[m, i] = low[t, i], high[t, i]
    high[t, d] = low[m, d] = middle
    clear_statistics(state, t)
    clear_statistics(state, m)
    mark_stale(state, t)
    mark_stale(state, m)


@njit(cache=True)
def half_value(state, t, d, side, a, w):
    """The value of action a in one half of tile t along dimension d: the tile's weight plus
    the half's mean TD error less the tile's (both halves' counts weighted), or the tile's
    weight if either half has not seen a."""
    n_actions = state[CONSTANTS][0].n_actions
    half_sum, half_count = state[HALF_SUM][t], state[HALF_COUNT][t]
    lower, upper = (2 * d) * n_actions + a, (2 * d + 1) * n_actions + a
    base = w[t * n_actions + a]
    if half_count[lower] == 0 or half_count[upper] == 0:
        return base
    k = upper if side else lower
    tile_mean = (half_sum[lower] + half_sum[upper]) / (half_count[lower] + half_count[upper])
    return base + half_sum[k] / half_count[k] - tile_mean


@njit(cache=True)
def greedy(state, t, d, side, w):
    """The greedy action and its value in one half (``d < 0``: in the tile itself)."""
    n_actions = state[CONSTANTS][0].n_actions
    best, chosen = -np.inf, 0
    for a in range(n_actions):
        value = w[t * n_actions + a] if d < 0 else half_value(state, t, d, side, a, w)
        if value > best:
            best, chosen = value, a
    return chosen, best


@njit(cache=True)
def rate_tile(state, t, w):
    """Tile t's highest rating above 0 and its first dimension of it, (0, -1) if none: where
    the criterion would split t (a dimension wide enough to halve)."""
    c = state[CONSTANTS][0]
    low, high = state[LOW], state[HIGH]
    best, chosen = 0.0, -1
    for d in range(low.shape[1]):
        if high[t, d] - low[t, d] < 2.0 * c.min_width:
            continue
        if c.policy:
            score = float(state[HALF_CHANGED][t, 2 * d] + state[HALF_CHANGED][t, 2 * d + 1])
        else:
            score = abs(greedy(state, t, d, False, w)[1] - greedy(state, t, d, True, w)[1])
        if score > best:
            best, chosen = score, d
    return best, chosen


@njit(cache=True)
def choose_split(state, m, w):
    """The (tile, dimension) among the first m tiles whose split the criterion rates highest,
    the first in tile and dimension order among equals; (-1, -1) if none rates above 0. A
    value rating is computed again only where the tile's weights or halves changed."""
    c = state[CONSTANTS][0]
    rated, rating, rated_dim = state[RATED_WEIGHTS], state[RATING], state[RATED_DIM]
    n_actions = c.n_actions
    best, chosen_t, chosen_d = 0.0, -1, -1
    for t in range(m):
        if c.policy:
            score, d = rate_tile(state, t, w)
        else:
            fresh = True
            for a in range(n_actions):
                if not rated[t, a] == w[t * n_actions + a]:  # NaN: stale
                    fresh = False
                    break
            if not fresh:
                rating[t], rated_dim[t] = rate_tile(state, t, w)
                for a in range(n_actions):
                    rated[t, a] = w[t * n_actions + a]
            score, d = rating[t], rated_dim[t]
        if score > best:
            best, chosen_t, chosen_d = score, t, d
    return chosen_t, chosen_d


@njit(cache=True)
def stalled_learning(state, t, td_error, m, w):
    """Whiteson et al.'s trigger: (tile, dimension) to split once ``patience`` updates in a
    row lowered no tile's lowest |δ| (:func:`choose_split`), else (-1, -1)."""
    error = abs(td_error)
    if state[LOWEST][t] == NO_ERROR or error < state[LOWEST][t]:
        state[LOWEST][t] = error
        state[SINCE][0] = 0
        return -1, -1
    state[SINCE][0] += 1
    if state[SINCE][0] < state[CONSTANTS][0].patience:
        return -1, -1
    state[SINCE][0] = 0
    return choose_split(state, m, w)


@njit(cache=True)
def stalled_block(state, t, td_error, n_actions):
    """okbc's earlier rule (``rule="blocks"``): tile t sums |δ| over blocks of ``patience``
    updates; a block whose mean is not below its best earlier block's (kept in ``LOWEST``)
    splits t along the dimension whose halves' mean errors differ most, summed over the
    actions seen in both. (t, dimension), else (-1, -1)."""
    c = state[CONSTANTS][0]
    state[BLOCK_SUM][t] += abs(td_error)
    state[BLOCK_COUNT][t] += 1
    if state[BLOCK_COUNT][t] < c.patience:
        return -1, -1
    mean = state[BLOCK_SUM][t] / c.patience
    state[BLOCK_SUM][t] = 0.0
    state[BLOCK_COUNT][t] = 0
    if state[LOWEST][t] == NO_ERROR or mean < state[LOWEST][t]:
        state[LOWEST][t] = mean
        return -1, -1
    half_sum, half_count = state[HALF_SUM][t], state[HALF_COUNT][t]
    low, high = state[LOW], state[HIGH]
    best, chosen = 0.0, -1
    for d in range(low.shape[1]):
        if high[t, d] - low[t, d] < 2.0 * c.min_width:
            continue
        score = 0.0
        for a in range(n_actions):
            lower, upper = (2 * d) * n_actions + a, (2 * d + 1) * n_actions + a
            if half_count[lower] > 0 and half_count[upper] > 0:
                lower_mean = half_sum[lower] / half_count[lower]
                score += abs(lower_mean - half_sum[upper] / half_count[upper])
        if score > best:
            best, chosen = score, d
    return (t, chosen) if chosen >= 0 else (-1, -1)


@njit(cache=True)
def discover(state, n, s, a, phi_s, active_s, td_error, w):
    """Record the update's TD error in s's tile and its halves; once ``patience`` updates in a
    row lowered no tile's lowest error, split the tile the criterion chooses."""
    c = state[CONSTANTS][0]
    n_actions = phi_s.shape[1]
    t = active_s[1] // n_actions
    low, high = state[LOW], state[HIGH]
    tile_greedy = greedy(state, t, -1, False, w)[0] if c.policy else 0
    mark_stale(state, t)
    for d in range(low.shape[1]):
        upper = s[d] >= 0.5 * (low[t, d] + high[t, d])
        k = (2 * d + upper) * n_actions + a
        state[HALF_SUM][t, k] += td_error
        state[HALF_COUNT][t, k] += 1
        if c.policy and greedy(state, t, d, upper, w)[0] != tile_greedy:
            state[HALF_CHANGED][t, 2 * d + upper] += 1
    m = n // n_actions
    if c.blocks:
        t, d = stalled_block(state, t, td_error, n_actions)
    else:
        t, d = stalled_learning(state, t, td_error, m, w)
    if t < 0 or m >= min(c.max_tiles, low.shape[0]):
        return n
    for b in range(n_actions):
        w[m * n_actions + b] = w[t * n_actions + b]
    split(state, t, d, m)
    return n + n_actions


@njit(cache=True)
def grow(state, capacity):
    tiles = capacity // state[CONSTANTS][0].n_actions
    nodes = 2 * tiles
    return (
        state[CONSTANTS],
        grow_rows(state[SPLIT_DIM], nodes, LEAF),
        grow_rows(state[SPLIT_AT], nodes, 0.0),
        grow_rows(state[CHILD], nodes, 0),
        grow_rows(state[LEAF_FEATURE], nodes, -1),
        state[N_NODES],
        grow_rows(state[LOW], tiles, 0.0),
        grow_rows(state[HIGH], tiles, 0.0),
        grow_rows(state[LEAF_NODE], tiles, 0),
        grow_rows(state[LOWEST], tiles, NO_ERROR),
        state[SINCE],
        grow_rows(state[HALF_SUM], tiles, 0.0),
        grow_rows(state[HALF_COUNT], tiles, 0),
        grow_rows(state[HALF_CHANGED], tiles, 0),
        grow_rows(state[BLOCK_SUM], tiles, 0.0),
        grow_rows(state[BLOCK_COUNT], tiles, 0),
        grow_rows(state[RATED_WEIGHTS], tiles, STALE),
        grow_rows(state[RATING], tiles, 0.0),
        grow_rows(state[RATED_DIM], tiles, -1),
    )


def unrated(tiles: int, n_actions: int) -> tuple[np.ndarray, ...]:
    """Ratings for ``tiles`` tiles, every one stale."""
    return (
        np.full((tiles, n_actions), STALE),
        np.zeros(tiles),
        np.full(tiles, -1, dtype=np.int64),
    )


class AdaptiveTiles(UnitBasis):
    """Adaptive tile coding (see the module docstring).

    Parameters
    ----------
    patience : int >= 1, default 50
        The paper's p: a tile splits once this many updates in a row lowered no tile's lowest
        Bellman error.
    criterion : {"value", "policy"}, default "value"
        Which tile and dimension split: where the halves' values differ most, or where their
        greedy actions differ from the tile's most often (the paper's two criteria).
    rule : {"whiteson", "blocks"}, default "whiteson"
        When and which tile: the paper's (above), or okbc's earlier rule: each tile's own blocks
        of ``patience`` updates, a block whose mean |δ| is not below its best splitting that
        tile along the value criterion of its halves' mean errors (``criterion`` unused).
    initial_tiles : int >= 1, default 1
        Tiles per dimension at the start, a power of 2 (1: one tile for the whole space).
    max_depth : int in [1, 30], default 12
        Halvings per dimension at most: no tile gets narrower than 2^-max_depth of a range.
    max_tiles : int >= 1 or None, default None
        Cap on the tiles; ``None``: as many as okbc's limit of features allows.
    state_bounds : sequence of (low, high) pairs or None
        Bounds that scale states to [0, 1]; ``None`` takes the observation space's, which must
        then be finite.
    initial_capacity : int >= 1, default 64
        Tiles allocated up front; capacity doubles as needed.
    """

    default_alpha = 0.5  # one binary feature per pair: alpha is the fraction of the TD error
    default_traces = "replacing"  # binary features
    name = "adaptive_tiles"
    title = "adaptive tile coding"
    label_settings = ("patience", "criterion")
    kernels = BasisKernels(features, refresh, fixed_adapt, grow, discover)

    @classmethod
    def label(cls, settings: dict[str, Any]) -> str:
        return (
            f"{cls.title}, patience {settings.get('patience', 50)}, "
            f"{settings.get('criterion', 'value')} criterion"
        )

    def __init__(
        self,
        patience: int = 50,
        criterion: str = "value",
        rule: str = "whiteson",
        initial_tiles: int = 1,
        max_depth: int = 12,
        max_tiles: int | None = None,
        state_bounds=None,
        initial_capacity: int = 64,
    ) -> None:
        super().__init__(state_bounds)
        self.patience = check_int("patience", patience, 1)
        self.criterion = check_choice("criterion", criterion, CRITERIA)
        self.rule = check_choice("rule", rule, RULES)
        self.initial_tiles = check_int("initial_tiles", initial_tiles, 1, 1 << MAX_DEPTH)
        if self.initial_tiles & (self.initial_tiles - 1):
            raise ValueError(f"initial_tiles must be a power of 2, got {initial_tiles!r}")
        self.max_depth = check_int("max_depth", max_depth, 1, MAX_DEPTH)
        if self.initial_tiles > 1 << self.max_depth:
            raise ValueError(
                f"initial_tiles={initial_tiles} is finer than max_depth={max_depth} allows"
            )
        self.max_tiles = (
            None if max_tiles is None else check_int("max_tiles", max_tiles, 1, MAX_FEATURES)
        )
        self.initial_capacity = check_int("initial_capacity", initial_capacity, 1, MAX_FEATURES)

    @property
    def unit_limit(self) -> int:
        most = MAX_FEATURES // self.n_actions
        return most if self.max_tiles is None else min(most, self.max_tiles)

    def _allocate(self) -> None:
        start = self.initial_tiles**self.n_dims
        if start > self.unit_limit:
            raise ValueError(
                f"AdaptiveTiles(initial_tiles={self.initial_tiles}) starts with {start:,} tiles "
                f"in {self.n_dims} dimensions, more than its limit of {self.unit_limit:,}"
            )
        tiles = min(max(self.initial_capacity, start), self.unit_limit)
        constants = np.zeros(1, dtype=CONSTANT_FIELDS)
        constants["patience"] = self.patience
        constants["max_tiles"] = self.unit_limit
        constants["min_width"] = 2.0**-self.max_depth
        constants["n_actions"] = self.n_actions
        constants["policy"] = self.criterion == "policy"
        constants["blocks"] = self.rule == "blocks"
        d, a = self.n_dims, self.n_actions
        self.state = (
            constants,
            np.full(2 * tiles, LEAF, dtype=np.int64),
            np.zeros(2 * tiles),
            np.zeros(2 * tiles, dtype=np.int64),
            np.full(2 * tiles, -1, dtype=np.int64),
            np.ones(1, dtype=np.int64),
            np.zeros((tiles, d)),
            np.ones((tiles, d)),
            np.zeros(tiles, dtype=np.int64),
            np.full(tiles, NO_ERROR),
            np.zeros(1, dtype=np.int64),
            np.zeros((tiles, 2 * d * a)),
            np.zeros((tiles, 2 * d * a), dtype=np.int64),
            np.zeros((tiles, 2 * d), dtype=np.int64),
            np.zeros(tiles),
            np.zeros(tiles, dtype=np.int64),
            *unrated(tiles, a),
        )
        self.state[LEAF_FEATURE][0] = 0
        m = 1
        for _ in range(self.initial_tiles.bit_length() - 1):  # halve every tile, every dimension
            for dim in range(d):
                for t in range(m):
                    split(self.state, t, dim, m)
                    m += 1
        self.n_features = m * a

    @property
    def n_tiles(self) -> int:
        return self.units

    @property
    def unit_capacity(self) -> int:
        return self.state[LOW].shape[0]

    def _cap_units(self, most: int) -> None:
        self.max_tiles = most
        self.state[CONSTANTS]["max_tiles"] = most
        if self.state[LOW].shape[0] > most:  # no capacity beyond the limit
            self.set_state(
                {k: v[: 2 * most if k in NODE_ARRAYS else most].copy()
                 for k, v in self.arrays().items()},
                self.n_features,
            )  # fmt: skip

    @property
    def tiles(self) -> tuple[np.ndarray, np.ndarray]:
        """Every tile's lower and upper corner in observation units, each (n_tiles, n_dims)."""
        m = self.n_tiles
        return (
            self.lo + self.state[LOW][:m] * self.span,
            self.lo + self.state[HIGH][:m] * self.span,
        )

    # -- plain data ----------------------------------------------------------------------------

    def get_params(self) -> dict[str, Any]:
        return {
            "patience": self.patience,
            "criterion": self.criterion,
            "rule": self.rule,
            "initial_tiles": self.initial_tiles,
            "max_depth": self.max_depth,
            "max_tiles": self.max_tiles,
            "state_bounds": None if self.state_bounds is None else self.state_bounds.tolist(),
            "initial_capacity": self.initial_capacity,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: self.state[index] for name, index in LEARNED.items()}

    def set_state(self, arrays: dict[str, np.ndarray], n_features: int) -> None:
        """Restore the tree and the tiles' statistics (from :meth:`arrays`, a snapshot or a
        file), after checking that the tree is one: numba walks it without bounds checks."""
        missing = sorted(set(LEARNED) - set(arrays))
        if missing:
            raise ValueError(f"AdaptiveTiles state lacks {missing}")
        tiles = arrays["lowest"].shape[0] if arrays["lowest"].ndim == 1 else -1
        width = 2 * self.n_dims * self.n_actions
        for name, dtype, shape in (
            ("split_dim", np.int64, (2 * tiles,)),
            ("split_at", np.float64, (2 * tiles,)),
            ("child", np.int64, (2 * tiles,)),
            ("leaf_feature", np.int64, (2 * tiles,)),
            ("lowest", np.float64, (tiles,)),
            ("since", np.int64, (1,)),
            ("half_sum", np.float64, (tiles, width)),
            ("half_count", np.int64, (tiles, width)),
            ("half_changed", np.int64, (tiles, 2 * self.n_dims)),
            ("block_sum", np.float64, (tiles,)),
            ("block_count", np.int64, (tiles,)),
        ):
            array = arrays[name]
            if array.dtype != dtype or array.shape != shape or tiles < 1:
                raise ValueError(
                    f"AdaptiveTiles array {name!r} must be {np.dtype(dtype)} of shape {shape} "
                    f"with capacity >= 1, got {array.dtype} {array.shape}"
                )
        most = min(tiles, self.unit_limit) * self.n_actions
        if not self.n_actions <= n_features <= most or n_features % self.n_actions:
            raise ValueError(
                f"AdaptiveTiles n_features={n_features} must be a multiple of "
                f"{self.n_actions} (one feature per action and tile) in [{self.n_actions}, {most}]"
            )
        m = n_features // self.n_actions
        node_low, node_high = self._check_tree(arrays, m)
        counts = np.concatenate(
            [arrays["half_count"][:m].ravel(), arrays["half_changed"][:m].ravel()]
        )
        since, lowest, block = arrays["since"][0], arrays["lowest"][:m], arrays["block_count"][:m]
        if (
            (counts < 0).any()
            or (counts > MAX_COUNT).any()
            or not 0 <= since < self.patience
            or (block < 0).any()
            or (block >= self.patience).any()
        ):
            raise ValueError(
                "AdaptiveTiles counts must be in [0, 2**53], the updates since the lowest error "
                f"and a block's below patience={self.patience}"
            )
        sums = np.concatenate([arrays["half_sum"][:m].ravel(), arrays["block_sum"][:m]])
        if not ((lowest == NO_ERROR) | ((lowest >= 0) & np.isfinite(lowest))).all() or not (
            np.isfinite(sums).all()
        ):
            raise ValueError(
                "AdaptiveTiles lowest errors must be finite and >= 0 (or -1: none yet), and the "
                "halves' sums finite"
            )
        state = list(self.state)
        for name, index in LEARNED.items():
            state[index] = np.ascontiguousarray(arrays[name])
        state[N_NODES] = np.array([2 * m - 1], dtype=np.int64)
        leaves = np.flatnonzero(arrays["split_dim"][: 2 * m - 1] == LEAF)
        tile = arrays["leaf_feature"][leaves]
        state[LOW], state[HIGH] = np.zeros((tiles, self.n_dims)), np.ones((tiles, self.n_dims))
        state[LEAF_NODE] = np.zeros(tiles, dtype=np.int64)
        state[LOW][tile], state[HIGH][tile] = node_low[leaves], node_high[leaves]
        state[LEAF_NODE][tile] = leaves
        state[RATED_WEIGHTS], state[RATING], state[RATED_DIM] = unrated(tiles, self.n_actions)
        self.state = tuple(state)
        self.n_features = int(n_features)

    def _check_tree(self, arrays: dict[str, np.ndarray], m: int) -> tuple[np.ndarray, ...]:
        """The first 2m - 1 nodes must be a binary tree whose m leaves are the tiles 0..m-1,
        each node's children after it (so a walk from the root ends), its cuts inside its box
        and no dimension halved more than max_depth times; returns every node's box (low,
        high)."""
        nodes = 2 * m - 1
        split_dim, split_at = arrays["split_dim"][:nodes], arrays["split_at"][:nodes]
        child, leaf_feature = arrays["child"][:nodes], arrays["leaf_feature"][:nodes]
        inner = split_dim != LEAF
        children = np.concatenate([child[inner], child[inner] + 1])
        problem = None
        if ((split_dim < LEAF) | (split_dim >= self.n_dims)).any():
            problem = f"split dimensions must be -1 (a leaf) or in [0, {self.n_dims})"
        elif (child[inner] <= np.flatnonzero(inner)).any() or (child[inner] + 1 >= nodes).any():
            problem = "a node's children must come after it, among the nodes in use"
        elif np.sort(children).tolist() != list(range(1, nodes)):
            problem = "every node but the root must be the child of exactly one node"
        elif np.sort(leaf_feature[~inner]).tolist() != list(range(m)):
            problem = f"the leaves must be the tiles 0..{m - 1}, each once"
        if problem is None:
            low, high = np.zeros((nodes, self.n_dims)), np.ones((nodes, self.n_dims))
            for node in np.flatnonzero(inner):
                d, cut, k = split_dim[node], split_at[node], child[node]
                if not (low[node, d] < cut < high[node, d]) or cut != 0.5 * (
                    low[node, d] + high[node, d]
                ):
                    problem = f"node {node} must cut its box in the middle"
                    break
                low[k], high[k] = low[node], high[node]
                low[k + 1], high[k + 1] = low[node], high[node]
                high[k, d] = low[k + 1, d] = cut
            if problem is None and (high - low < 2.0**-self.max_depth).any():
                problem = f"no tile may be narrower than 2^-{self.max_depth} (max_depth)"
        if problem is not None:
            raise ValueError(f"AdaptiveTiles tree: {problem}")
        return low, high
