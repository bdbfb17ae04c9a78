"""okbc's tasks: the paper's three benchmarks, as compiled dynamics and Gymnasium environments.

``import okbc`` registers six ids with Gymnasium: ``okbc/MountainCar-v0``, ``okbc/CartPole-v1``
and ``okbc/Acrobot-v1`` are Gymnasium's tasks step for step (same limits and reward thresholds);
``okbc/MountainCar-RLGlue-v0``, ``okbc/CartPole-RLGlue-v0`` and ``okbc/Acrobot-RLGlue-v0`` are the
RL-Library tasks the paper ran, with a step cap of ``RLGLUE_MAX_STEPS`` (override with
``gymnasium.make(id, max_steps=...)``).
"""

from __future__ import annotations

import gymnasium as gym

from okbc.envs._base import VARIANTS, CompiledTask, OkbcEnv
from okbc.envs.acrobot import Acrobot
from okbc.envs.cartpole import CartPole
from okbc.envs.mountain_car import MountainCar

__all__ = [
    "RLGLUE_MAX_STEPS",
    "TASKS",
    "VARIANTS",
    "Acrobot",
    "CartPole",
    "CompiledTask",
    "MountainCar",
    "OkbcEnv",
    "make_task",
    "register_envs",
]

TASKS: dict[str, type[OkbcEnv]] = {
    "mountain_car": MountainCar,
    "cartpole": CartPole,
    "acrobot": Acrobot,
}

# RL-Library tasks have no time limit; this cap only keeps a policy that never ends from running
# forever. Experiments set their own.
RLGLUE_MAX_STEPS = 10_000

# (id, class, Gymnasium's max_episode_steps, Gymnasium's reward_threshold)
_GYMNASIUM_IDS = (
    ("okbc/MountainCar-v0", "MountainCar", 200, -110.0),
    ("okbc/CartPole-v1", "CartPole", 500, 475.0),
    ("okbc/Acrobot-v1", "Acrobot", 500, -100.0),
)
_RLGLUE_IDS = (
    ("okbc/MountainCar-RLGlue-v0", "MountainCar"),
    ("okbc/CartPole-RLGlue-v0", "CartPole"),
    ("okbc/Acrobot-RLGlue-v0", "Acrobot"),
)


def register_envs() -> None:
    """Register okbc's six ids with Gymnasium (done once by ``import okbc``)."""
    for env_id, cls, max_episode_steps, reward_threshold in _GYMNASIUM_IDS:
        if env_id not in gym.registry:
            gym.register(
                env_id,
                entry_point=f"okbc.envs:{cls}",
                max_episode_steps=max_episode_steps,
                reward_threshold=reward_threshold,
            )
    for env_id, cls in _RLGLUE_IDS:
        if env_id not in gym.registry:
            gym.register(
                env_id,
                entry_point=f"okbc.envs:{cls}",
                kwargs={"variant": "rlglue", "max_steps": RLGLUE_MAX_STEPS},
            )


def make_task(task: str, **kwargs) -> OkbcEnv:
    """Build a task by its short name, e.g. ``make_task("acrobot", variant="rlglue")``."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    return TASKS[task](**kwargs)
