"""Navigation: reach the far corner of a d-dimensional unit cube, one axis at a time.

A task of any dimension from 1 to ``MAX_DIMS`` (6 by default: okbc's task of more than four
state dimensions), with noisy moves.

## Observation

``n_dims`` coordinates, each in [0, 1].

## Actions

``Discrete(2 n_dims)``: action 2 i moves coordinate i by +``STEP``, action 2 i + 1 by
-``STEP``; every coordinate also moves by Gaussian noise of standard deviation ``NOISE``; all
are clipped to the cube.

## Reward

-1 per step.

## Start and end

Start uniform in [0, ``START``]^d; terminated when every coordinate is at least ``GOAL``
(at best (GOAL - START) / STEP = 16 moves per dimension); registered as ``okbc/Navigation-v0``
with a 1,000-step limit. The noise is a pure function of the state (:mod:`okbc.envs._noise`).

## Version history

v0: okbc 0.1.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import CompiledTask, OkbcEnv, refuse_reset_options
from okbc.envs._noise import KEY_LIMIT, noisy_move
from okbc.validation import check_int

STEP = 0.05
NOISE = 0.01
START = 0.1
GOAL = 0.9
MAX_DIMS = 8
DEFAULT_DIMS = 6


@njit(cache=True)
def step(state, action):
    n_dims = state.shape[0] - 2
    move = np.zeros(n_dims)
    move[action // 2] = STEP if action % 2 == 0 else -STEP
    ns = noisy_move(state, move, NOISE, n_dims)
    return ns, -1.0, ns[:n_dims].min() >= GOAL


@njit(cache=True)
def observe(state):
    return state[: state.shape[0] - 2].copy()


class Navigation(OkbcEnv):
    """Navigation in ``n_dims`` dimensions as a ``gymnasium.Env`` (the module docstring is its
    specification)."""

    title = "Navigation"

    variants = ("okbc",)

    def __init__(
        self,
        variant: str = "okbc",
        n_dims: int = DEFAULT_DIMS,
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, False, max_steps, render_mode, reward_scale, reward_shift)
        self.n_dims = check_int("n_dims", n_dims, 1, MAX_DIMS)
        self.action_space = spaces.Discrete(2 * self.n_dims)
        self._obs_dtype = np.float64
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self.n_dims,), dtype=np.float64)
        self.compiled_task = CompiledTask(step, observe, self.max_steps)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        refuse_reset_options(options, "Navigation")
        start = self.np_random.uniform(0.0, START, size=self.n_dims)
        return np.concatenate([start, [float(self.np_random.integers(KEY_LIMIT)), 0.0]])
