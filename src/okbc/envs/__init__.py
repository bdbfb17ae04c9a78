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

import gymnasium as gym

from okbc.envs._base import VARIANTS, CompiledTask, OkbcEnv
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

TASKS: dict[str, type[OkbcEnv]] = {
    "mountain_car": MountainCar,
    "cartpole": CartPole,
    "acrobot": Acrobot,
    "puddle_world": PuddleWorld,
    "pendulum": Pendulum,
    "navigation": Navigation,
}

# RL-Library tasks have no time limit; this cap only keeps a policy that never ends from running
# forever. Experiments set their own.
RLGLUE_MAX_STEPS = 10_000

# The registered ids, one per (task, variant): the Gymnasium ones with Gymnasium's
# max_episode_steps and reward_threshold, the RL-Glue ones with okbc's step cap and no limit.
ENV_IDS: dict[tuple[str, str], str] = {
    ("mountain_car", "gymnasium"): "okbc/MountainCar-v0",
    ("cartpole", "gymnasium"): "okbc/CartPole-v1",
    ("acrobot", "gymnasium"): "okbc/Acrobot-v1",
    ("mountain_car", "rlglue"): "okbc/MountainCar-RLGlue-v0",
    ("cartpole", "rlglue"): "okbc/CartPole-RLGlue-v0",
    ("acrobot", "rlglue"): "okbc/Acrobot-RLGlue-v0",
    ("puddle_world", "okbc"): "okbc/PuddleWorld-v0",
    ("pendulum", "okbc"): "okbc/Pendulum-v0",
    ("navigation", "okbc"): "okbc/Navigation-v0",
}
_GYMNASIUM_LIMITS = {  # (max_episode_steps, reward_threshold), as Gymnasium registers them
    "mountain_car": (200, -110.0),
    "cartpole": (500, 475.0),
    "acrobot": (500, -100.0),
}
_OWN_LIMITS = {"puddle_world": 1000, "pendulum": 200, "navigation": 1000}  # max_episode_steps


def register_envs() -> None:
    """Register okbc's nine ids with Gymnasium (done once by ``import okbc``)."""
    for (task, variant), env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        entry_point = f"okbc.envs:{TASKS[task].__name__}"
        if variant == "gymnasium":
            max_episode_steps, reward_threshold = _GYMNASIUM_LIMITS[task]
            gym.register(
                env_id,
                entry_point=entry_point,
                max_episode_steps=max_episode_steps,
                reward_threshold=reward_threshold,
            )
        elif variant == "okbc":
            gym.register(env_id, entry_point=entry_point, max_episode_steps=_OWN_LIMITS[task])
        else:
            gym.register(
                env_id,
                entry_point=entry_point,
                kwargs={"variant": "rlglue", "max_steps": RLGLUE_MAX_STEPS},
            )


def make_task(task: str, **kwargs) -> OkbcEnv:
    """Build a task by its short name, e.g. ``make_task("acrobot", variant="rlglue")``."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    return TASKS[task](**kwargs)
