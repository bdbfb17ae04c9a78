"""Noise that is a pure function of a task's state: a key drawn at reset and a step counter,
carried in the float64 state after the coordinates, drive a counter-based stream
(:func:`okbc._rng.hashed_uniform`), so a compiled ``step`` stays pure and both paths see the
same noise."""

from __future__ import annotations

import math

import numpy as np

from okbc._jit import njit
from okbc._rng import hashed_uniform

KEY_LIMIT = 1 << 52  # keys and counters stay integers a float64 holds exactly


@njit(cache=True)
def gaussian(key, counter):
    """A standard normal draw from two uniforms of the stream (Box-Muller)."""
    u1 = 1.0 - hashed_uniform(key, 2 * counter)
    u2 = hashed_uniform(key, 2 * counter + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def noisy_move(state, move, noise, n_dims):
    """The state after moving its first ``n_dims`` coordinates by ``move`` plus Gaussian noise
    of standard deviation ``noise`` each, clipped to [0, 1]; its key kept, its counter + 1."""
    key, counter = state[n_dims], state[n_dims + 1]
    ns = np.empty(n_dims + 2)
    for d in range(n_dims):
        step = move[d] + noise * gaussian(key, counter * n_dims + d)
        ns[d] = min(max(state[d] + step, 0.0), 1.0)
    ns[n_dims], ns[n_dims + 1] = key, counter + 1.0
    return ns
