"""Acrobot: swing a two-link pendulum, actuated at the elbow, until its tip rises above a line.

State ``(theta1, theta2, theta1_dot, theta2_dot)``: the angles of the two links (0: hanging
down) and their velocities, bounded by 4 pi and 9 pi. Actions: torque -1, 0, +1 on the elbow.
Links of mass 1, length 1, centre of mass 0.5, moment of inertia 1; g = 9.8. Terminated when
``-cos(theta1) - cos(theta1 + theta2) > 1``; reward -1 per step and 0 on the terminal step.

``variant="gymnasium"`` is Gymnasium's ``Acrobot-v1`` exactly: the "book" equations, one RK4
step over 0.2 s, angles wrapped into [-pi, pi] (only when beyond pi), velocities clipped; start
U(-0.1, 0.1)^4 cast to float32, as Gymnasium does; observation ``(cos t1, sin t1, cos t2, sin t2,
t1_dot, t2_dot)`` in float32. Registered as ``okbc/Acrobot-v1`` with its 500-step limit.

``variant="rlglue"`` is the RL-Library task the paper ran (``AcrobotState.update``): per action,
up to four explicit Euler substeps of 0.05 s (velocities first, then angles with the new
velocities), stopping early once terminal; RL-Library's sign of the Coriolis term in phi1
(``-(a - b)`` where the book has ``-a - b``); then velocities clipped, and an angle beyond pi
clipped to +-pi with that joint's velocity set to 0. Raw 4-d float64 observation; zero start.
``random_start=True`` draws the start of RL-Library's current ``AcrobotState`` (October 2009),
U(-0.5, 0.5)^4 for (theta1, theta2, theta1_dot, theta2_dot), as one vector of four from
``np_random`` (okbc 0.1 drew an older version's theta ~ U(-pi, pi) / 10 and velocities
~ U(-max, max) / 10). The terminal test is RL-Library's, written there as
``-(cos t1 + sin(pi/2 - t1 - t2)) > 1``, the same condition. No time limit: ``max_steps``
truncates. Registered as ``okbc/Acrobot-RLGlue-v0``.
"""

from __future__ import annotations

import math
from math import cos, pi, sin

import numpy as np
from gymnasium import spaces

from okbc._jit import njit
from okbc.envs._base import (
    CompiledTask,
    OkbcEnv,
    libm_pow,
    no_reset_options,
    observe_state,
    reset_bounds,
)

LINK_MASS_1 = 1.0
LINK_MASS_2 = 1.0
LINK_LENGTH_1 = 1.0
LINK_LENGTH_2 = 1.0
LINK_COM_POS_1 = 0.5
LINK_COM_POS_2 = 0.5
LINK_MOI = 1.0
G = 9.8
MAX_VEL_1 = 4 * pi
MAX_VEL_2 = 9 * pi
GYMNASIUM_DT = 0.2
RLGLUE_DT = 0.05
RLGLUE_SUBSTEPS = 4
RLGLUE_RANDOM_START = 0.5  # RL-Library's random start: U(-0.5, 0.5)^4


@njit(cache=True)
def _terminal(state):
    return -cos(state[0]) - cos(state[1] + state[0]) > 1.0


@njit(cache=True)
def _book_derivatives(theta1, theta2, dtheta1, dtheta2, torque):
    """Gymnasium's ``AcrobotEnv._dsdt`` with ``book_or_nips="book"``, grouping kept."""
    m1, m2 = LINK_MASS_1, LINK_MASS_2
    l1, lc1, lc2 = LINK_LENGTH_1, LINK_COM_POS_1, LINK_COM_POS_2
    I1 = I2 = LINK_MOI
    g = 9.8
    cos_theta2, sin_theta2 = cos(theta2), sin(theta2)
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos_theta2) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * cos_theta2) + I2
    phi2 = m2 * lc2 * g * cos(theta1 + theta2 - pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * libm_pow(dtheta2, 2.0) * sin_theta2
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin_theta2
        + (m1 * lc1 + m2 * l1) * g * cos(theta1 - pi / 2)
        + phi2
    )
    ddtheta2 = (
        torque + d2 / d1 * phi1 - m2 * l1 * lc2 * libm_pow(dtheta1, 2.0) * sin_theta2 - phi2
    ) / (m2 * lc2**2 + I2 - libm_pow(d2, 2.0) / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


@njit(cache=True)
def _rk4(state, torque, dt):
    """Gymnasium's ``rk4`` over one interval, on scalars: ``y0 + dt/6 (k1 + 2 k2 + 2 k3 + k4)``."""
    y0, y1, y2, y3 = state[0], state[1], state[2], state[3]
    dt2 = dt / 2.0
    a0, a1, a2, a3 = _book_derivatives(y0, y1, y2, y3, torque)
    b0, b1, b2, b3 = _book_derivatives(
        y0 + dt2 * a0, y1 + dt2 * a1, y2 + dt2 * a2, y3 + dt2 * a3, torque
    )
    c0, c1, c2, c3 = _book_derivatives(
        y0 + dt2 * b0, y1 + dt2 * b1, y2 + dt2 * b2, y3 + dt2 * b3, torque
    )
    e0, e1, e2, e3 = _book_derivatives(
        y0 + dt * c0, y1 + dt * c1, y2 + dt * c2, y3 + dt * c3, torque
    )
    h = dt / 6.0
    return np.array(
        [
            y0 + h * (a0 + 2 * b0 + 2 * c0 + e0),
            y1 + h * (a1 + 2 * b1 + 2 * c1 + e1),
            y2 + h * (a2 + 2 * b2 + 2 * c2 + e2),
            y3 + h * (a3 + 2 * b3 + 2 * c3 + e3),
        ]
    )


@njit(cache=True)
def _wrap(x, m, big_m):
    diff = big_m - m
    while x > big_m:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@njit(cache=True)
def step_gymnasium(state, action):
    ns = _rk4(state, action - 1.0, GYMNASIUM_DT)
    ns[0] = _wrap(ns[0], -pi, pi)
    ns[1] = _wrap(ns[1], -pi, pi)
    ns[2] = min(max(ns[2], -MAX_VEL_1), MAX_VEL_1)
    ns[3] = min(max(ns[3], -MAX_VEL_2), MAX_VEL_2)
    terminated = _terminal(ns)
    return ns, 0.0 if terminated else -1.0, terminated


@njit(cache=True)
def _rlglue_terminal(theta1, theta2):
    return -(LINK_LENGTH_1 * cos(theta1) + LINK_LENGTH_2 * sin(pi / 2 - theta1 - theta2)) > 1.0


@njit(cache=True)
def step_rlglue(state, action):
    m1, m2 = LINK_MASS_1, LINK_MASS_2
    l1, lc1, lc2 = LINK_LENGTH_1, LINK_COM_POS_1, LINK_COM_POS_2
    I1 = I2 = LINK_MOI
    torque = action - 1.0
    theta1, theta2, theta1_dot, theta2_dot = state[0], state[1], state[2], state[3]
    count = 0
    while not _rlglue_terminal(theta1, theta2) and count < RLGLUE_SUBSTEPS:
        count += 1
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos(theta2)) + I1 + I2
        d2 = m2 * (lc2**2 + l1 * lc2 * cos(theta2)) + I2
        phi2 = m2 * lc2 * G * cos(theta1 + theta2 - pi / 2.0)
        phi1 = (
            -(
                m2 * l1 * lc2 * theta2_dot**2 * sin(theta2)
                - 2 * m2 * l1 * lc2 * theta1_dot * theta2_dot * sin(theta2)
            )
            + (m1 * lc1 + m2 * l1) * G * cos(theta1 - pi / 2.0)
            + phi2
        )
        theta2_ddot = (
            torque + (d2 / d1) * phi1 - m2 * l1 * lc2 * theta1_dot**2 * sin(theta2) - phi2
        ) / (m2 * lc2**2 + I2 - d2**2 / d1)
        theta1_ddot = -(d2 * theta2_ddot + phi1) / d1
        theta1_dot += theta1_ddot * RLGLUE_DT
        theta2_dot += theta2_ddot * RLGLUE_DT
        theta1 += theta1_dot * RLGLUE_DT
        theta2 += theta2_dot * RLGLUE_DT
    if abs(theta1_dot) > MAX_VEL_1:
        theta1_dot = math.copysign(MAX_VEL_1, theta1_dot)
    if abs(theta2_dot) > MAX_VEL_2:
        theta2_dot = math.copysign(MAX_VEL_2, theta2_dot)
    if abs(theta2) > pi:
        theta2 = math.copysign(pi, theta2)
        theta2_dot = 0.0
    if abs(theta1) > pi:
        theta1 = math.copysign(pi, theta1)
        theta1_dot = 0.0
    terminated = _rlglue_terminal(theta1, theta2)
    return (
        np.array([theta1, theta2, theta1_dot, theta2_dot]),
        0.0 if terminated else -1.0,
        terminated,
    )


@njit(cache=True)
def observe_gymnasium(state):
    obs = np.array([cos(state[0]), sin(state[0]), cos(state[1]), sin(state[1]), state[2], state[3]])
    return obs.astype(np.float32).astype(np.float64)


class Acrobot(OkbcEnv):
    """Acrobot as a ``gymnasium.Env``; the module docstring describes the two variants."""

    title = "Acrobot"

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
        if self.variant == "gymnasium":
            self._obs_dtype = np.float32
            high = np.array([1.0, 1.0, 1.0, 1.0, MAX_VEL_1, MAX_VEL_2], dtype=np.float32)
            self.compiled_task = CompiledTask(step_gymnasium, observe_gymnasium, self.max_steps)
        else:
            self._obs_dtype = np.float64
            high = np.array([pi, pi, MAX_VEL_1, MAX_VEL_2])
            self.compiled_task = CompiledTask(step_rlglue, observe_state, self.max_steps)
        self.observation_space = spaces.Box(-high, high, dtype=self._obs_dtype)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        if self.variant == "gymnasium":
            low, high = reset_bounds(options, -0.1, 0.1)
            return self.np_random.uniform(low=low, high=high, size=(4,)).astype(np.float32)
        no_reset_options(options)
        if self.random_start:
            return self.np_random.uniform(-RLGLUE_RANDOM_START, RLGLUE_RANDOM_START, size=4)
        return np.zeros(4)

    def _initial_observation(self) -> np.ndarray:
        # Gymnasium computes the first observation from the float32 start state, so its cos and
        # sin are float32 numpy ufuncs; reproduce that here rather than in float64.
        s = self.state
        if self.variant == "rlglue":
            return s.copy()
        s32 = s.astype(np.float32)
        return np.array(
            [np.cos(s32[0]), np.sin(s32[0]), np.cos(s32[1]), np.sin(s32[1]), s32[2], s32[3]],
            dtype=np.float32,
        ).astype(np.float64)
