"""The basis contract: what an agent needs from a family of features phi(s, a).

A basis turns a (scaled) state into a feature matrix ``phi`` of shape ``(capacity, n_actions)``
whose column ``a`` holds phi(s, a); the agent's linear Q-function is
``Q(s, a) = w[:n] @ phi[:n, a]`` with ``n`` the number of features in use. With ``phi`` it
writes the list of its active rows, ``active`` (int64, ``capacity + 1``): ``active[0]`` is the
count k and ``active[1:k + 1]`` the rows, ascending, outside which every entry of ``phi`` is
zero (a listed row may be zero too). The learners read, sum and update only those rows, in
ascending order: the same terms in the same order as a sum over all ``n`` rows, so a sparse
basis (tile coding: ``n_tilings`` rows per action) costs what it uses and gives the same bits.
Its whole state is a tuple of numpy arrays (``basis.state``; each basis names its fields),
which the four numba kernels of its :class:`BasisKernels` read and write.

A fixed basis's ``adapt`` returns ``(n, 0, 0)`` and its ``discover`` returns ``n``. A growing
one never writes past ``capacity``: before every transition the agent calls ``make_room``
(:mod:`okbc.agents._kernels`), which doubles the basis (through ``grow``) and the agent's
weights, step sizes and learner's arrays together when fewer than the basis's ``room`` rows are
free: the one place where capacity changes.

A basis learns at two moments of a transition (s, a, r, s', a'): ``adapt`` when it visits
(s', a'), before or after the learner's update (its ``update_order``), and ``discover`` after
the update, from the pair (s, a) and the TD error that update just used (rlpy's
``post_discover``): a basis that grows where the error is (iFDD) adds features there.

Adding a basis: one module with its kernels and a :class:`Basis` subclass, and one entry in
``okbc.bases.BASES``; the contract tests then run it with every learner on both paths.

States reach the kernels scaled to [0, 1] per dimension by the basis's state bounds (the
observation space's, or ``state_bounds``), with :func:`scale_state`.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc._warn import warn
from okbc.validation import MAX_SQUARABLE, MIN_SQUARABLE, check_numbers

# The most features a basis may have: a learner keeps several float64 arrays of this length
# (weights, traces, step sizes, features per action), so 4M features already take ~300 MB.
MAX_FEATURES = 1 << 22
# The most actions and state dimensions a basis takes: every learner keeps (capacity, actions)
# feature buffers, and a basis's arrays grow with the dimensions.
MAX_ACTIONS = 4096
MAX_DIMS = 1024
# An observation space wider than this in a dimension (Gymnasium marks unbounded dimensions with
# float32's largest value, 3.4e38) is no range to scale states by.
HUGE_SPAN = 1e6


def check_feature_count(basis: str, count: int, hint: str) -> None:
    """Refuse, before allocating, a basis with more than :data:`MAX_FEATURES` features."""
    if count > MAX_FEATURES:
        raise ValueError(
            f"{basis} would have {count:,} features, more than okbc's limit of "
            f"{MAX_FEATURES:,}: {hint}"
        )


@njit(cache=True)
def fixed_discover(state, n, s, a, phi_s, active_s, td_error, w):
    """``discover`` of a basis that does not grow from TD errors."""
    return n


class BasisKernels(NamedTuple):
    """A basis's numba kernels; ``state`` is the basis's tuple of arrays, ``s`` a scaled state,
    ``phi`` and ``active`` a feature matrix and its list of active rows (module docstring).

    ``features(state, n, s, phi, active)``
        Fill ``phi[:n]`` with phi(s, .) and ``active`` with its rows that may be non-zero;
        ``phi`` and ``active`` hold the basis's previous output, so a sparse basis clears only
        the rows it listed then.
    ``refresh(state, j, s, phi, active)``
        Recompute row ``j`` of ``phi`` at ``s`` (after feature ``j`` changed) and list it
        (:func:`list_row`) if it is not listed.
    ``adapt(state, n, s, a, phi_s, active_s, td_error) -> (n_new, first, last)``
        Learn from the visited pair (s, a), given its features and the latest TD error;
        returns the new feature count and the features that changed or were created,
        ``first..last-1`` (an empty range: none). A basis that creates several features at
        once (one per action) keeps its capacity and ``max_features`` multiples of that number,
        so that doubling always leaves room for them.
    ``grow(state, capacity) -> state``
        The same state in arrays of a larger capacity.
    ``discover(state, n, s, a, phi_s, active_s, td_error, w) -> n_new``
        Learn from the TD error of the update of (s, a) just made, given phi(s, .) as that
        update saw it; returns the new feature count. It may only add features (rows
        ``n..n_new-1``, at most the basis's ``room``), and it sets their weights in ``w``
        (the agent's other arrays start them as ``grow`` does).
    """

    features: Any
    refresh: Any
    adapt: Any
    grow: Any
    discover: Any = fixed_discover


class Basis:
    """Base class of okbc's bases. Subclasses set the kernels and implement ``_allocate``."""

    #: step size used when the agent is given ``alpha=None``, and whether it is divided by
    #: phi^T phi when the agent is given ``normalize_alpha=None``
    default_alpha: ClassVar[float]
    default_normalize_alpha: ClassVar[bool] = False
    #: SARSA(lambda)'s traces when it is given ``traces=None``: "replacing" for a basis of
    #: binary features (Singh & Sutton 1996), where a feature active on consecutive steps would
    #: otherwise accumulate a trace up to 1 / (1 - gamma lambda) and its step overshoot
    default_traces: ClassVar[str] = "accumulating"
    #: whether the state bounds are only a unit of length: a state beyond them gets features
    #: like any other (a clustering creates centres where states go), so leaving them is no
    #: reason to warn; otherwise features there are extrapolated or clipped
    bounds_are_units: ClassVar[bool] = False
    #: its key in ``okbc.bases.BASES``, and its name in figures and reports
    name: ClassVar[str]
    title: ClassVar[str]
    #: how the agent initialises the weight of a feature the basis creates ("zero", "random"
    #: with half-width ``new_weight_scale``, or "q"), and whether the basis learns from a visit
    #: before the TD update ("cluster_first") or after it ("td_first"); a fixed basis keeps these
    new_weight = "zero"
    new_weight_scale = 0.0
    update_order = "cluster_first"
    kernels: ClassVar[BasisKernels]
    #: the most rows one transition may create (``adapt`` and ``discover`` together): the agent
    #: doubles the capacity when fewer are free. One suffices for a basis whose every creation
    #: fills a multiple of its capacity (``BasisKernels.adapt``).
    room = 1

    #: the settings that :meth:`label` shows (figures list the others that differ from defaults)
    label_settings: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def label(cls, settings: dict[str, Any]) -> str:
        """The basis's name in figures, given the settings it was built with."""
        return cls.title

    def __init__(self, state_bounds=None) -> None:
        self.state_bounds = None if state_bounds is None else check_state_bounds(state_bounds)
        self.state: tuple | None = None
        self.n_features = 0

    # -- set-up --------------------------------------------------------------------------------

    def bind(self, observation_space: spaces.Space, n_actions: int) -> None:
        """Fix the state bounds and action count, and allocate the basis's arrays."""
        if self.state is not None:
            raise RuntimeError(
                f"this {type(self).__name__} is already bound to an agent; make a new one"
            )
        if not 1 <= n_actions <= MAX_ACTIONS:
            raise ValueError(f"okbc's bases take 1 to {MAX_ACTIONS:,} actions, got {n_actions:,}")
        self.lo, high = resolve_bounds(observation_space, self.state_bounds)
        self.span = high - self.lo  # states are scaled by (obs - lo) / span
        huge = [i for i in range(self.lo.shape[0]) if self.span[i] > HUGE_SPAN]
        if huge and self.state_bounds is None:
            warn(
                f"the observation space spans {[float(self.span[i]) for i in huge[:4]]} in "
                f"dimension(s) {huge}: scaled by that, every state the env produces looks the "
                f"same to {type(self).__name__}; pass state_bounds=[(low, high), ...] with the "
                "range the states really take"
            )
        self.n_dims = self.lo.shape[0]
        self.n_actions = int(n_actions)
        self._allocate()

    def _allocate(self) -> None:
        raise NotImplementedError

    @property
    def capacity(self) -> int:
        """Features the arrays hold now, used or not."""
        raise NotImplementedError

    @property
    def max_features(self) -> int:
        """The most features this basis will ever have (where doubling stops)."""
        raise NotImplementedError

    def growth_warning(self, steps: int) -> str | None:
        """Why this basis has grown suspiciously after ``steps`` learning steps, or None."""
        return None

    def limit(self, max_features: int) -> None:
        """Never grow past ``max_features`` (a learner whose cost grows with the basis asks);
        a basis that already has more, or cannot be limited, refuses."""
        if self.max_features > max_features:
            raise ValueError(
                f"{self!r} has {self.max_features} features, more than this learner's "
                f"max_features={max_features}: choose a smaller basis or raise max_features"
            )

    def feature_matrix(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(phi, active)`` at the scaled state ``s``, as the kernels compute them: phi(s, .)
        of shape ``(capacity, n_actions)`` and its active rows (module docstring)."""
        phi = np.zeros((self.capacity, self.n_actions))
        active = np.zeros(self.capacity + 1, dtype=np.int64)
        s = np.asarray(s, dtype=np.float64)
        self.kernels.features(self.state, self.n_features, s, phi, active)
        return phi, active

    def step_scale(self) -> np.ndarray:
        """Per-feature multipliers of the agent's step size, one per feature of the capacity."""
        return np.ones(self.capacity)

    # -- plain-data round trip (save/load) ---------------------------------------------------

    def get_params(self) -> dict[str, Any]:
        """The constructor's arguments, as JSON-ready values."""
        raise NotImplementedError

    def arrays(self) -> dict[str, np.ndarray]:
        """The learned arrays of ``state`` by name (what ``save`` stores)."""
        raise NotImplementedError

    def set_state(self, arrays: dict[str, np.ndarray], n_features: int) -> None:
        """Restore what :meth:`arrays` returned, after :meth:`bind`."""
        raise NotImplementedError

    def array_shapes(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """The shape and dtype of each of :meth:`arrays`, by name (what a file of this state
        holds); a basis whose ``arrays()`` builds large arrays says them without building."""
        return {k: (v.shape, v.dtype) for k, v in self.arrays().items()}

    def trim_file_array(self, name: str, array: np.ndarray) -> np.ndarray:
        """``basis.<name>`` as read from a file, before the next array is read: a basis whose
        file arrays are padded returns the part :meth:`set_state` needs (after checking the
        padding), so that a load never holds every padded array at once."""
        return array

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of the learned arrays, for :meth:`restore` (the agent takes one every
        episode, to undo a divergence)."""
        return {k: v.copy() for k, v in self.arrays().items()}

    def restore(self, snapshot: dict[str, np.ndarray], n_features: int) -> None:
        """Go back to a :meth:`snapshot`."""
        self.set_state(snapshot, n_features)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"


class UnitBasis(Basis):
    """A growing basis whose features come in units of one per action (row
    ``unit * n_actions + a``): state clustering's centres, iFDD+'s state features, adaptive tile
    coding's tiles. A subclass says how many units its arrays hold, how many it may have at
    most and needs at least, and how to cap itself; capacity and ``limit`` follow."""

    @property
    def units(self) -> int:
        """Units in use."""
        return self.n_features // self.n_actions

    @property
    def unit_capacity(self) -> int:
        """Units the arrays hold now."""
        raise NotImplementedError

    @property
    def unit_limit(self) -> int:
        """The most units this basis will ever have."""
        raise NotImplementedError

    @property
    def min_units(self) -> int:
        """The fewest units a limit may leave (the ones it starts with)."""
        return 1

    def _cap_units(self, most: int) -> None:
        """Never have more than ``most`` units (fewer than the current limit), and no arrays
        beyond them."""
        raise NotImplementedError

    @property
    def capacity(self) -> int:
        return self.unit_capacity * self.n_actions

    @property
    def max_features(self) -> int:
        return self.unit_limit * self.n_actions

    def limit(self, max_features: int) -> None:
        """Create no unit whose features would pass ``max_features``."""
        most = max_features // self.n_actions
        needed = max(self.min_units, self.units)
        if most < needed:
            raise ValueError(
                f"max_features={max_features} leaves no room for this basis's {needed} "
                f"unit(s) of {self.n_actions} features"
            )
        if most < self.unit_limit:
            self._cap_units(most)


# The widths a Gaussian kernel may have: the kernels divide by the squared width, which must be
# a normal float (so is its reciprocal) for the distance to mean anything.
MIN_WIDTH, MAX_WIDTH = MIN_SQUARABLE, MAX_SQUARABLE


def check_widths(name: str, value) -> None:
    """A positive number, or a sequence of them (one per state dimension), each in
    [:data:`MIN_WIDTH`, :data:`MAX_WIDTH`], or a ValueError (a TypeError for text)."""
    widths = np.atleast_1d(check_numbers(name, value))
    if widths.ndim != 1 or not widths.size or not np.all(np.isfinite(widths) & (widths > 0)):
        raise ValueError(f"{name} must be a positive number or a list of them, got {value!r:.80}")
    if not np.all((widths >= MIN_WIDTH) & (widths <= MAX_WIDTH)):
        raise ValueError(
            f"{name} must be in [{MIN_WIDTH:.1e}, {MAX_WIDTH:.1e}] (the kernels divide by its "
            f"square), got {value!r:.80}"
        )


def widths_per_dimension(name: str, value, n_dims: int) -> np.ndarray:
    """``value`` (checked by :func:`check_widths`) as one float per state dimension."""
    if np.size(value) not in (1, n_dims):
        raise ValueError(f"{name} has {np.size(value)} values but states have {n_dims} dimensions")
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n_dims,))


def widths_param(value: float | list[float]) -> float | list[float]:
    """``value`` as JSON-ready data: a number stays one, a sequence becomes a list of floats."""
    return value if np.isscalar(value) else list(np.asarray(value, dtype=float))


def check_state_bounds(state_bounds) -> np.ndarray:
    bounds = check_numbers("state_bounds", state_bounds)
    if bounds.ndim != 2 or bounds.shape[1] != 2 or bounds.shape[0] == 0:
        raise ValueError(
            "state_bounds must be a sequence of (low, high) pairs, one per state dimension, "
            f"got {state_bounds!r:.200}"
        )
    check_spans("state_bounds", bounds[:, 0], bounds[:, 1])
    return bounds


def check_spans(what: str, low: np.ndarray, high: np.ndarray) -> None:
    """Refuse bounds that cannot scale states: in every dimension, finite with a span
    high - low that is a normal positive float (a zero or denormal span divides states into
    infinities); the error names the dimensions."""
    with np.errstate(over="ignore", invalid="ignore"):
        span = high - low
        valid = np.isfinite(low) & np.isfinite(high) & np.isfinite(span)
        valid &= span >= np.finfo(np.float64).tiny
    bad = np.flatnonzero(~valid)
    if bad.size:
        pairs = [(float(low[i]), float(high[i])) for i in bad[:4]]
        raise ValueError(
            f"{what} cannot scale states in dimension(s) {bad[:8].tolist()} (low, high = "
            f"{pairs}): each needs finite bounds whose span high - low is a positive normal "
            f"float (at least {np.finfo(np.float64).tiny:.1e})"
        )


class UnboundedSpaceError(ValueError):
    """An observation space with an infinite bound and no ``state_bounds`` to scale by."""

    def __init__(self, message: str, dims: list[int]) -> None:
        super().__init__(message)
        self.dims = dims


def resolve_bounds(observation_space: spaces.Space, state_bounds) -> tuple[np.ndarray, np.ndarray]:
    """The (low, high) arrays that scale states: ``state_bounds`` if given, else the space's."""
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise TypeError(f"okbc's bases need a 1-D Box observation space, got {observation_space!r}")
    d = observation_space.shape[0]
    if not 1 <= d <= MAX_DIMS:
        raise ValueError(f"okbc's bases take 1 to {MAX_DIMS:,} state dimensions, got {d:,}")
    if state_bounds is not None:
        if state_bounds.shape[0] != d:
            raise ValueError(
                f"state_bounds has {state_bounds.shape[0]} pairs "
                f"but observations have {d} dimensions"
            )
        return state_bounds[:, 0].copy(), state_bounds[:, 1].copy()
    low = observation_space.low.astype(np.float64)
    high = observation_space.high.astype(np.float64)
    infinite = [i for i in range(d) if not (np.isfinite(low[i]) and np.isfinite(high[i]))]
    if infinite:
        raise UnboundedSpaceError(
            f"the observation space is unbounded in dimension(s) {infinite}, so states cannot be "
            "scaled: pass state_bounds=[(low, high), ...] with one pair per dimension",
            infinite,
        )
    check_spans("the observation space", low, high)
    return low, high


@njit(cache=True)
def scale_state(obs, lo, span):
    """Observation -> state scaled to [0, 1] per dimension (values beyond the bounds are kept)."""
    return (obs - lo) / span


# The copies below are loops: numba's slice assignment compiles its shape-mismatch error
# message (string formatting), about 2.5 s of every cold start.
@njit(cache=True)
def grow_rows(array, capacity, fill):
    """A 1-d or 2-d ``array`` with its first axis enlarged to ``capacity``, new entries set to
    ``fill``."""
    if array.ndim == 1:
        grown = np.full(capacity, fill, dtype=array.dtype)
        for i in range(array.shape[0]):
            grown[i] = array[i]
        return grown
    return copy_into(np.full((capacity, array.shape[1]), fill, dtype=array.dtype), array)


@njit(cache=True)
def grow_columns(array, capacity, fill):
    """A 2-d ``array`` with its second axis enlarged to ``capacity``, new columns set to
    ``fill``."""
    return copy_into(np.full((array.shape[0], capacity), fill, dtype=array.dtype), array)


@njit(cache=True)
def copy_into(target, source):
    """``target`` with the 2-d ``source`` copied into its leading rows and columns."""
    for i in range(source.shape[0]):
        for j in range(source.shape[1]):
            target[i, j] = source[i, j]
    return target


def row_list(rows, capacity: int) -> np.ndarray:
    """An ``active`` list (or a learner's trace list) of ``rows``, sorted, with room for
    ``capacity`` rows: for calling the kernels from Python."""
    rows = np.unique(np.asarray(rows, dtype=np.int64))
    listed = np.zeros(capacity + 1, dtype=np.int64)
    listed[0] = rows.size
    listed[1 : rows.size + 1] = rows
    return listed


@njit(cache=True)
def every_row(active):
    """Whether the list is rows 0..k-1 (ascending distinct rows whose last is k - 1): then a
    loop runs over ``range(k)`` directly, without the list's indirection, in the same order."""
    k = active[0]
    return k > 0 and active[k] == k - 1


@njit(cache=True)
def list_all(active, n):
    """List rows 0..n-1: a basis whose every feature may be non-zero."""
    active[0] = n
    for f in range(n):
        active[f + 1] = f


@njit(cache=True)
def list_nonzero(active, kernels, m, width):
    """List the rows of the ``m`` kernels that are not 0, kernel j owning rows j * width to
    j * width + width - 1, or every row when most kernels are not 0 (the learners' loops then
    need no indirection). Counted first, so that the list is written once."""
    count = 0
    for j in range(m):
        count += kernels[j] != 0.0
    if 2 * count > m:
        list_all(active, m * width)
        return
    listed = 0
    for j in range(m):  # without a branch: a kernel's rows are written, then kept or not
        for r in range(width):
            active[listed + 1 + r] = j * width + r
        listed += width * (kernels[j] != 0.0)
    active[0] = listed


@njit(cache=True)
def list_row(active, j):
    """Put row ``j`` on the ascending list ``active`` unless it is there (found by bisection;
    a row created last is appended)."""
    count = active[0]
    low, high = 1, count + 1  # the first entry >= j is in [low, high)
    while low < high:
        middle = (low + high) // 2
        if active[middle] < j:
            low = middle + 1
        else:
            high = middle
    if low <= count and active[low] == j:
        return
    for m in range(count, low - 1, -1):
        active[m + 1] = active[m]
    active[low] = j
    active[0] = count + 1


@njit(cache=True)
def fixed_adapt(state, n, s, a, phi_s, active_s, td_error):
    """``adapt`` of a fixed basis: it learns nothing from visits."""
    return n, 0, 0


@njit(cache=True)
def fixed_grow(state, capacity):
    """``grow`` of a fixed basis: never called, it is allocated at its final size."""
    return state


class FixedBasis(Basis):
    """A basis whose features never change: allocated at its final size by ``_allocate``
    (which sets ``state`` and ``n_features``), nothing learned to save."""

    @property
    def capacity(self) -> int:
        return self.n_features

    @property
    def max_features(self) -> int:
        return self.n_features

    def arrays(self) -> dict[str, np.ndarray]:
        return {}  # rebuilt from the parameters

    def set_state(self, arrays: dict[str, np.ndarray], n_features: int) -> None:
        if n_features != self.n_features:
            raise ValueError(
                f"a saved {type(self).__name__} basis has {n_features} features, "
                f"expected {self.n_features}"
            )
