"""A small counter-based generator (SplitMix64) that numba code and Python share.

The agents draw tie-breaks, exploration and new weights from it. Its whole state is one uint64
in a length-1 array, so the compiled and the generic path advance the very same stream, and a
saved agent stores it as plain data.
"""

from __future__ import annotations

import numpy as np
from numba import uint64

from okbc._jit import njit

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_MIX1 = uint64(0xBF58476D1CE4E5B9)
_MIX2 = uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = uint64(30), uint64(27), uint64(31), uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def new_state(seed_sequence: np.random.SeedSequence) -> np.ndarray:
    return seed_sequence.generate_state(1, dtype=np.uint64)


@njit(cache=True)
def next_u64(state):
    state[0] += _GOLDEN
    z = state[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True)
def uniform(state):
    """A float in [0, 1) with 53 random bits."""
    return float(next_u64(state) >> _S11) * _TO_UNIT


@njit(cache=True)
def integer(state, n):
    """An integer in [0, n); the bias of scaling is below 2**-40 for the n used here."""
    return min(int(uniform(state) * n), n - 1)


@njit(cache=True)
def hashed_uniform(key, counter):
    """A float in [0, 1) from ``(key, counter)`` alone (the same mixing as :func:`next_u64`):
    a stream that a task can carry in its float64 state as two integers below 2**53, so its
    noise is a pure function of the state."""
    z = uint64(key) + uint64(counter + 1) * _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return float((z ^ (z >> _S31)) >> _S11) * _TO_UNIT
