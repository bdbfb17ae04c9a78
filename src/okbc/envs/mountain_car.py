"""Mountain Car: drive an under-powered car up the right hill of a valley.

State ``(x, v)``: position in [-1.2, 0.6], velocity in [-0.07, 0.07]. Actions: 0 push left,
1 no push, 2 push right. Each step:

    v <- clip(v + ((a - 1) * 0.001 + cos(3 x) * (-0.0025)), -0.07, 0.07)
    x <- clip(x + v, -1.2, 0.6);  if x == -1.2 and v < 0: v <- 0   (inelastic left wall)

Two variants share these dynamics and differ as follows.

``variant="gymnasium"`` is Gymnasium's ``MountainCar-v0`` exactly: start x ~ U(-0.6, -0.4),
v = 0 (one draw from ``np_random``); terminated when x >= 0.5 and v >= 0; reward -1 on every
step; float32 observations. Registered as ``okbc/MountainCar-v0`` with its 200-step limit.

``variant="rlglue"`` is the RL-Library task the paper ran: fixed start (-0.5, 0); terminated
when x >= 0.5, whatever the velocity; reward -1 per step and 0 on the step that reaches the goal;
float64 observations. ``random_start=True`` uses the start of RL-Library's current
``MountainCarState`` (October 2009): x = -0.5 + 0.25 (U - 0.5), then v = 0.025 (U - 0.5), two
draws of U ~ U(0, 1) from ``np_random`` in that order. No time limit: ``max_steps`` truncates.
Registered as ``okbc/MountainCar-RLGlue-v0``.

Version history: okbc 0.1 drew RL-Library's older, wider random start (x ~ U(-1.2, 0.5),
v ~ U(-0.07, 0.07)).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import (
    CompiledTask,
    OkbcEnv,
    no_reset_options,
    observe_float32,
    observe_state,
    reset_bounds,
)

MIN_POSITION = -1.2
MAX_POSITION = 0.6
MAX_SPEED = 0.07
GOAL_POSITION = 0.5
FORCE = 0.001
GRAVITY = 0.0025
RLGLUE_START = (-0.5, 0.0)
RANDOM_POSITION_SPREAD = 0.25  # RL-Library's random start: x = -0.5 + 0.25 (U - 0.5)
RANDOM_VELOCITY_SPREAD = 0.025  # and v = 0.025 (U - 0.5)


@njit(cache=True)
def _dynamics(state, action):
    position, velocity = state[0], state[1]
    velocity = velocity + ((action - 1) * FORCE + math.cos(3 * position) * (-GRAVITY))
    velocity = min(max(velocity, -MAX_SPEED), MAX_SPEED)
    position = position + velocity
    position = min(max(position, MIN_POSITION), MAX_POSITION)
    if position == MIN_POSITION and velocity < 0:
        velocity = 0.0
    return np.array([position, velocity])


@njit(cache=True)
def step_gymnasium(state, action):
    next_state = _dynamics(state, action)
    terminated = next_state[0] >= GOAL_POSITION and next_state[1] >= 0.0
    return next_state, -1.0, terminated


@njit(cache=True)
def step_rlglue(state, action):
    next_state = _dynamics(state, action)
    terminated = next_state[0] >= GOAL_POSITION
    return next_state, 0.0 if terminated else -1.0, terminated


class MountainCar(OkbcEnv):
    """Mountain Car as a ``gymnasium.Env``; the module docstring describes the two variants."""

    title = "Mountain Car"

    def __init__(
        self,
        variant: str = "gymnasium",
        random_start: bool = False,
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, random_start, max_steps, render_mode, reward_scale, reward_shift)
        self.action_space = spaces.Discrete(3)
        gymnasium_variant = self.variant == "gymnasium"
        self._obs_dtype = np.float32 if gymnasium_variant else np.float64
        self.observation_space = spaces.Box(
            np.array([MIN_POSITION, -MAX_SPEED], dtype=self._obs_dtype),
            np.array([MAX_POSITION, MAX_SPEED], dtype=self._obs_dtype),
            dtype=self._obs_dtype,
        )
        self.compiled_task = CompiledTask(
            step_gymnasium if gymnasium_variant else step_rlglue,
            observe_float32 if gymnasium_variant else observe_state,
            self.max_steps,
        )

    def _initial_state(self, options: dict | None) -> np.ndarray:
        if self.variant == "gymnasium":
            low, high = reset_bounds(options, -0.6, -0.4)
            return np.array([self.np_random.uniform(low=low, high=high), 0.0])
        no_reset_options(options)
        if self.random_start:
            position = RLGLUE_START[0] + RANDOM_POSITION_SPREAD * (self.np_random.uniform() - 0.5)
            return np.array([position, RANDOM_VELOCITY_SPREAD * (self.np_random.uniform() - 0.5)])
        return np.array(RLGLUE_START)
