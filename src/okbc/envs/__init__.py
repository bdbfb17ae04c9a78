"""okbc's tasks: the paper's three benchmarks and three of okbc's own, as compiled dynamics and
Gymnasium environments.

``import okbc`` registers nine ids with Gymnasium: ``okbc/MountainCar-v0``, ``okbc/CartPole-v1``
and ``okbc/Acrobot-v1`` are Gymnasium's tasks step for step (same limits and reward thresholds);
``okbc/MountainCar-RLGlue-v0``, ``okbc/CartPole-RLGlue-v0`` and ``okbc/Acrobot-RLGlue-v0`` are the
RL-Library tasks the paper ran, with a step cap of ``RLGLUE_MAX_STEPS`` (override with
``gymnasium.make(id, max_steps=...)``); ``okbc/PuddleWorld-v0``, ``okbc/Pendulum-v0`` and
``okbc/Navigation-v0`` are okbc's own (variant ``"okbc"``), tasks none of okbc's methods was
developed on: Sutton's puddles, a swing-up whose return is not a step count, and a navigation
among 6 (1-8) observed coordinates, most of them drifting noise.
"""

from __future__ import annotations

from okbc._registry import ENV_IDS, RLGLUE_MAX_STEPS, TASKS, VARIANTS, register_envs
from okbc.envs._base import CompiledTask, OkbcEnv
from okbc.envs.acrobot import Acrobot
from okbc.envs.cartpole import CartPole
from okbc.envs.mountain_car import MountainCar
from okbc.envs.navigation import Navigation
from okbc.envs.pendulum import Pendulum
from okbc.envs.puddle_world import PuddleWorld

__all__ = [
    "ENV_IDS",
    "RLGLUE_MAX_STEPS",
    "TASKS",
    "VARIANTS",
    "Acrobot",
    "CartPole",
    "CompiledTask",
    "MountainCar",
    "Navigation",
    "OkbcEnv",
    "Pendulum",
    "PuddleWorld",
    "make_task",
    "register_envs",
]


def make_task(task: str, **kwargs) -> OkbcEnv:
    """Build a task by its short name, e.g. ``make_task("acrobot", variant="rlglue")``."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    return TASKS[task](**kwargs)
