"""Puddle World: reach a corner of the unit square around two puddles that cost by their depth.

Sutton (1996)'s task, as rlpy's ``PuddleWorld`` states it.

## Observation

| Num | Observation | Min | Max |
|-----|-------------|-----|-----|
| 0   | x           | 0   | 1   |
| 1   | y           | 0   | 1   |

## Actions

``Discrete(4)``: 0 up (+y), 1 down (-y), 2 right (+x), 3 left (-x), each a move of ``STEP``
plus Gaussian noise of standard deviation ``NOISE`` in each coordinate, clipped to the square.

## Reward

-1 per step, less ``PUDDLE_COST`` times how deep the agent stands in each puddle (0.1 less its
distance to the puddle's axis, where that is positive): the return is not a step count.

## Start and end

Start uniform over the square outside the goal; terminated when x + y >= ``GOAL_SUM`` (the top
right corner); registered as ``okbc/PuddleWorld-v0`` with rlpy's 1,000-step limit.

The noise is a pure function of the state: the internal state carries a key drawn at reset
from ``np_random`` and a step counter (:mod:`okbc.envs._noise`), so the compiled and
the Python path see the same noise.

## Version history

v0: okbc 0.1.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import CompiledTask, OkbcEnv, refuse_reset_options
from okbc.envs._noise import KEY_LIMIT, noisy_move

STEP = 0.05
NOISE = 0.01
GOAL_SUM = 1.9
PUDDLE_COST = 400.0
PUDDLE_RADIUS = 0.1
# Each puddle: the segment of its axis, (x0, y0, x1, y1)
PUDDLES = np.array([[0.1, 0.75, 0.45, 0.75], [0.45, 0.4, 0.45, 0.8]])
MOVES = np.array([[0.0, STEP], [0.0, -STEP], [STEP, 0.0], [-STEP, 0.0]])


@njit(cache=True)
def puddle_depth(x, y):
    """How deep (x, y) lies in the puddles: the sum over puddles of 0.1 less the distance to
    its axis segment, where positive."""
    depth = 0.0
    for p in range(PUDDLES.shape[0]):
        x0, y0, x1, y1 = PUDDLES[p, 0], PUDDLES[p, 1], PUDDLES[p, 2], PUDDLES[p, 3]
        dx, dy = x1 - x0, y1 - y0
        t = ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        distance = math.hypot(x - (x0 + t * dx), y - (y0 + t * dy))
        depth += max(PUDDLE_RADIUS - distance, 0.0)
    return depth


@njit(cache=True)
def step(state, action):
    ns = noisy_move(state, MOVES[action], NOISE, 2)
    reward = -1.0 - PUDDLE_COST * puddle_depth(ns[0], ns[1])
    return ns, reward, ns[0] + ns[1] >= GOAL_SUM


@njit(cache=True)
def observe(state):
    return state[:2].copy()


class PuddleWorld(OkbcEnv):
    """Puddle World as a ``gymnasium.Env`` (the module docstring is its specification)."""

    title = "Puddle World"

    variants = ("okbc",)

    def __init__(
        self,
        variant: str = "okbc",
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, False, max_steps, render_mode, reward_scale, reward_shift)
        self.action_space = spaces.Discrete(4)
        self._obs_dtype = np.float64
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float64)
        self.compiled_task = CompiledTask(step, observe, self.max_steps)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        refuse_reset_options(options, "PuddleWorld")
        while True:
            x, y = self.np_random.uniform(size=2)
            if x + y < GOAL_SUM:
                return np.array([x, y, float(self.np_random.integers(KEY_LIMIT)), 0.0])
