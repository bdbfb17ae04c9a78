"""Pendulum swing-up with three torques: Gymnasium's ``Pendulum-v1`` with a Discrete action.

## Observation

| Num | Observation      | Min  | Max |
|-----|------------------|------|-----|
| 0   | cos(theta)       | -1   | 1   |
| 1   | sin(theta)       | -1   | 1   |
| 2   | theta_dot (rad/s)| -8   | 8   |

theta is 0 upright; float32 observations, as Gymnasium's.

## Actions

``Discrete(3)``: a torque of ``TORQUES[a]`` N m (-2, 0 or 2: Gymnasium's bounds and 0).

## Reward

-(angle² + 0.1 theta_dot² + 0.001 torque²), of the state before the step with the angle
normalised to [-pi, pi): between about -16.3 and 0 per step, so the return is not a step count
and it is a regulation, not a race (every episode lasts the time limit).

## Start and end

theta ~ U(-pi, pi), theta_dot ~ U(-1, 1) from ``np_random`` (Gymnasium's); never terminates;
registered as ``okbc/Pendulum-v0`` with Gymnasium's 200-step limit. The dynamics are
Gymnasium's step for step (g = 10, m = l = 1, dt = 0.05, speed clipped to 8).

## Version history

v0: okbc 0.1.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import (
    CompiledTask,
    OkbcEnv,
    libm_pow,
    observe_float32,
    refuse_reset_options,
)

MAX_SPEED = 8.0
DT = 0.05
G = 10.0
MASS = 1.0
LENGTH = 1.0
TORQUES = (-2.0, 0.0, 2.0)
START_HIGH = (math.pi, 1.0)


@njit(cache=True)
def _remainder(a, b):
    """NumPy's float remainder (fmod, moved to the divisor's sign), which Gymnasium's angle
    normalisation uses; numba's own % rounds differently."""
    mod = np.fmod(a, b)
    if mod != 0.0 and (b < 0.0) != (mod < 0.0):
        mod += b
    return mod


@njit(cache=True)
def step(state, action):
    theta, theta_dot = state[0], state[1]
    torque = -2.0 if action == 0 else (0.0 if action == 1 else 2.0)
    angle = _remainder(theta + math.pi, 2 * math.pi) - math.pi
    # NumPy squares with libm's pow (okbc.envs._base.libm_pow); Gymnasium's torque is a float32
    # action, and NumPy keeps 0.001 u^2 in float32
    torque_cost = np.float64(np.float32(0.001) * np.float32(torque * torque))
    cost = libm_pow(angle, 2.0) + 0.1 * libm_pow(theta_dot, 2.0) + torque_cost
    new_theta_dot = (
        theta_dot
        + (3 * G / (2 * LENGTH) * math.sin(theta) + 3.0 / (MASS * LENGTH**2) * torque) * DT
    )
    new_theta_dot = min(max(new_theta_dot, -MAX_SPEED), MAX_SPEED)
    never = state.shape[0] < 0  # never terminates: a bool, where False would type as a literal
    return np.array([theta + new_theta_dot * DT, new_theta_dot]), -cost, never


@njit(cache=True)
def observe(state):
    return observe_float32(np.array([math.cos(state[0]), math.sin(state[0]), state[1]]))


class Pendulum(OkbcEnv):
    """The discrete-torque pendulum as a ``gymnasium.Env`` (the module docstring is its
    specification)."""

    title = "Pendulum swing-up"

    variants = ("okbc",)
    longer_is_better = True  # every episode lasts the time limit: only the return ranks

    def __init__(
        self,
        variant: str = "okbc",
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, False, max_steps, render_mode, reward_scale, reward_shift)
        self.action_space = spaces.Discrete(3)
        self._obs_dtype = np.float32
        high = np.array([1.0, 1.0, MAX_SPEED], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.compiled_task = CompiledTask(step, observe, self.max_steps)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        refuse_reset_options(options, "Pendulum")
        high = np.array(START_HIGH)
        return self.np_random.uniform(low=-high, high=high)
