"""Cart-Pole: balance a pole hinged on a cart by pushing the cart left or right.

State ``(x, x_dot, theta, theta_dot)``. Actions: 0 push left, 1 push right, with a force of
10 N. Barto, Sutton & Anderson's dynamics (gravity 9.8, cart 1.0 kg, pole 0.1 kg, half-length
0.5 m), integrated with explicit Euler over tau = 0.02 s. The episode fails (terminates) when
|x| > 2.4 or |theta| > 12 degrees.

``variant="gymnasium"`` is Gymnasium's ``CartPole-v1`` exactly: start U(-0.05, 0.05)^4 from
``np_random``; reward +1 on every step, the failing one included; float32 observations.
Registered as ``okbc/CartPole-v1`` with its 500-step limit.

``variant="rlglue"`` is the RL-Library task the paper ran: start at zeros (``random_start=True``:
x, x_dot ~ U(-0.5, 0.5) and theta, theta_dot ~ U(-1/16, 1/16), drawn as one vector of four from
``np_random``); the same dynamics and failure test with the angle limit as RL-Library writes it,
``math.radians(12)``. RL-Library wraps theta into [-pi, pi) after each step; a pole that far out
has long failed, so the wrap is kept only for fidelity. Reward: ``reward="paper"`` (default)
gives +1 per step as the paper states; ``reward="rlglue"`` gives RL-Library's 0 per step and -1
on failure. float64 observations; no time limit: ``max_steps`` truncates. Registered as
``okbc/CartPole-RLGlue-v0``.

Velocities are unbounded in both observation spaces (as in Gymnasium), so a basis that scales
states needs ``state_bounds`` here.
"""

from __future__ import annotations

import math
from typing import ClassVar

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
    rlglue_only,
)

GRAVITY = 9.8
MASS_CART = 1.0
MASS_POLE = 0.1
TOTAL_MASS = MASS_POLE + MASS_CART
HALF_LENGTH = 0.5
POLE_MASS_LENGTH = MASS_POLE * HALF_LENGTH
FORCE_MAG = 10.0
TAU = 0.02
X_THRESHOLD = 2.4
THETA_THRESHOLD_GYMNASIUM = 12 * 2 * math.pi / 360
THETA_THRESHOLD_RLGLUE = math.radians(12.0)
RLGLUE_RANDOM_START = np.array([0.5, 0.5, 1 / 16, 1 / 16])
REWARDS = ("paper", "rlglue")


@njit(cache=True)
def _euler(state, action):
    x, x_dot, theta, theta_dot = state[0], state[1], state[2], state[3]
    force = FORCE_MAG if action == 1 else -FORCE_MAG
    costheta = math.cos(theta)
    sintheta = math.sin(theta)
    temp = (force + POLE_MASS_LENGTH * theta_dot**2 * sintheta) / TOTAL_MASS
    thetaacc = (GRAVITY * sintheta - costheta * temp) / (
        HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * costheta**2 / TOTAL_MASS)
    )
    xacc = temp - POLE_MASS_LENGTH * thetaacc * costheta / TOTAL_MASS
    return np.array(
        [x + TAU * x_dot, x_dot + TAU * xacc, theta + TAU * theta_dot, theta_dot + TAU * thetaacc]
    )


@njit(cache=True)
def _failed(state, theta_threshold):
    x, theta = state[0], state[2]
    return (
        x < -X_THRESHOLD or x > X_THRESHOLD or theta < -theta_threshold or theta > theta_threshold
    )


@njit(cache=True)
def step_gymnasium(state, action):
    next_state = _euler(state, action)
    return next_state, 1.0, _failed(next_state, THETA_THRESHOLD_GYMNASIUM)


@njit(cache=True)
def _step_rlglue(state, action):
    next_state = _euler(state, action)
    while next_state[2] >= math.pi:
        next_state[2] -= 2.0 * math.pi
    while next_state[2] < -math.pi:
        next_state[2] += 2.0 * math.pi
    return next_state, _failed(next_state, THETA_THRESHOLD_RLGLUE)


@njit(cache=True)
def step_rlglue_paper_reward(state, action):
    next_state, terminated = _step_rlglue(state, action)
    return next_state, 1.0, terminated


@njit(cache=True)
def step_rlglue(state, action):
    next_state, terminated = _step_rlglue(state, action)
    return next_state, -1.0 if terminated else 0.0, terminated


class CartPole(OkbcEnv):
    """Cart-Pole as a ``gymnasium.Env``; the module docstring describes the two variants.

    Parameters (beyond :class:`~okbc.envs._base.OkbcEnv`'s)
    ----------
    reward : {"paper", "rlglue"} or None, default None
        ``variant="rlglue"`` only: +1 per step as the paper states (``None`` means
        ``"paper"``), or RL-Library's 0 per step and -1 on failure.
    """

    title = "Cart-Pole"

    longer_is_better = True  # the pole is balanced for as long as the episode lasts
    # Velocities are unbounded: RL-Library's task-spec ranges for (x, x_dot, theta, theta_dot).
    state_bounds: ClassVar[list[list[float]]] = [
        [-2.4, 2.4],
        [-6.0, 6.0],
        [-THETA_THRESHOLD_RLGLUE, THETA_THRESHOLD_RLGLUE],
        [-6.0, 6.0],
    ]

    def __init__(
        self,
        variant: str = "gymnasium",
        random_start: bool = False,
        reward: str | None = None,
        max_steps: int | None = None,
        render_mode: str | None = None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        super().__init__(variant, random_start, max_steps, render_mode, reward_scale, reward_shift)
        rlglue_only(self.variant, reward=reward)
        if self.variant == "rlglue":
            reward = "paper" if reward is None else reward
            if reward not in REWARDS:
                raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.reward = reward
        self.action_space = spaces.Discrete(2)
        gymnasium_variant = self.variant == "gymnasium"
        self._obs_dtype = np.float32 if gymnasium_variant else np.float64
        theta_threshold = THETA_THRESHOLD_GYMNASIUM if gymnasium_variant else THETA_THRESHOLD_RLGLUE
        high = np.array(
            [X_THRESHOLD * 2, np.inf, theta_threshold * 2, np.inf], dtype=self._obs_dtype
        )
        self.observation_space = spaces.Box(-high, high, dtype=self._obs_dtype)
        if gymnasium_variant:
            step, observe = step_gymnasium, observe_float32
        else:
            step = step_rlglue_paper_reward if reward == "paper" else step_rlglue
            observe = observe_state
        self.compiled_task = CompiledTask(step, observe, self.max_steps)

    def _initial_state(self, options: dict | None) -> np.ndarray:
        if self.variant == "gymnasium":
            low, high = reset_bounds(options, -0.05, 0.05)
            return self.np_random.uniform(low=low, high=high, size=(4,))
        no_reset_options(options)
        if self.random_start:
            return self.np_random.uniform(-RLGLUE_RANDOM_START, RLGLUE_RANDOM_START)
        return np.zeros(4)
