"""Navigation: reach a corner of the unit square while other coordinates drift at random.

A task of any observation dimension from 1 to ``MAX_DIMS`` (6 by default: okbc's task of more
than four state dimensions) in which only ``goal_dims`` of them (2 by default) are the agent's
to move and matter; the others drift at random, as irrelevant sensors do, so that a basis
which spends resolution on every dimension alike spends most of it on noise.

## Observation

``n_dims`` coordinates, each in [0, 1]: the first ``goal_dims`` the agent's position, the rest
drifting.

## Actions

``Discrete(2 goal_dims)``: action 2 i moves coordinate i by +``STEP``, action 2 i + 1 by
-``STEP``, with Gaussian noise of standard deviation ``NOISE``; every other coordinate moves by
Gaussian noise of standard deviation ``DRIFT``; all are clipped to [0, 1].

## Reward

-1 per step.

## Start and end

The position starts uniform in [0, ``START``]^goal_dims, the drifting coordinates uniform in
[0, 1]; terminated when every coordinate of the position is at least ``GOAL`` (at best
(GOAL - START) / STEP = 16 moves per coordinate); registered as ``okbc/Navigation-v0`` with a
1,000-step limit. The noise is a pure function of the state (:mod:`okbc.envs._noise`): the
internal state is the coordinates, ``goal_dims``, the noise's key and a step counter.

## Version history

v0: okbc 0.1.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import CompiledTask, OkbcEnv, refuse_reset_options
from okbc.envs._noise import KEY_LIMIT, gaussian
from okbc.validation import check_int

STEP = 0.05
NOISE = 0.01
DRIFT = 0.05
START = 0.1
GOAL = 0.9
MAX_DIMS = 8
DEFAULT_DIMS = 6
DEFAULT_GOAL_DIMS = 2


@njit(cache=True)
def step(state, action):
    n_dims = state.shape[0] - 3
    goal_dims, key, counter = int(state[n_dims]), state[n_dims + 1], state[n_dims + 2]
    ns = state.copy()
    reached = True
    for d in range(n_dims):
        if d < goal_dims:
            move = 0.0 if action // 2 != d else (STEP if action % 2 == 0 else -STEP)
            change = move + NOISE * gaussian(key, counter * n_dims + d)
        else:
            change = DRIFT * gaussian(key, counter * n_dims + d)
        ns[d] = min(max(state[d] + change, 0.0), 1.0)
        if d < goal_dims and ns[d] < GOAL:
            reached = False
    ns[n_dims + 2] = counter + 1.0
    return ns, -1.0, reached


@njit(cache=True)
def observe(state):
    return state[: state.shape[0] - 3].copy()


class Navigation(OkbcEnv):
    """Navigation with ``goal_dims`` coordinates to move among ``n_dims`` as a
    ``gymnasium.Env`` (the module docstring is its specification)."""

    title = "Navigation"

    variants = ("okbc",)

    def __init__(
        self,
        variant: str = "okbc",
        n_dims: int = DEFAULT_DIMS,
        goal_dims: int = DEFAULT_GOAL_DIMS,
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, False, max_steps, render_mode, reward_scale, reward_shift)
        self.n_dims = check_int("n_dims", n_dims, 1, MAX_DIMS)
        self.goal_dims = check_int("goal_dims", goal_dims, 1, self.n_dims)
        self.action_space = spaces.Discrete(2 * self.goal_dims)
        self._obs_dtype = np.float64
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self.n_dims,), dtype=np.float64)
        self.compiled_task = CompiledTask(step, observe, self.max_steps)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        refuse_reset_options(options, "Navigation")
        position = self.np_random.uniform(0.0, START, size=self.goal_dims)
        drifting = self.np_random.uniform(0.0, 1.0, size=self.n_dims - self.goal_dims)
        key = float(self.np_random.integers(KEY_LIMIT))
        return np.concatenate([position, drifting, [self.goal_dims, key, 0.0]])
