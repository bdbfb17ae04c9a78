"""okbc's registries by name: the tasks, bases and learners the command line, configs,
``okbc info``, figures and contract tests read, and Gymnasium's ids of the tasks.

An entry names its class as ``"module:Class"`` and is imported on its first lookup, so that
listing the names (``okbc --help``, checking an argument, registering the ids) imports no
numba and no task; a class of one's own is registered by assignment
(``BASES["mine"] = MyBasis``).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping
from typing import Any


class Registry(MutableMapping):
    """name -> class, each entry imported from its ``"module:Class"`` when first looked up."""

    def __init__(self, entries: dict[str, str]):
        self._entries: dict[str, Any] = dict(entries)

    def __getitem__(self, name: str) -> Any:
        entry = self._entries[name]
        if isinstance(entry, str):
            module, _, attribute = entry.partition(":")
            entry = self._entries[name] = getattr(importlib.import_module(module), attribute)
        return entry

    def __setitem__(self, name: str, value: Any) -> None:
        self._entries[name] = value

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({sorted(self._entries)})"

    def location(self, name: str) -> str:
        """Where ``name``'s class is, ``"module:Class"``, without importing it."""
        entry = self._entries[name]
        return entry if isinstance(entry, str) else f"{entry.__module__}:{entry.__qualname__}"


TASKS = Registry(
    {
        "mountain_car": "okbc.envs.mountain_car:MountainCar",
        "cartpole": "okbc.envs.cartpole:CartPole",
        "acrobot": "okbc.envs.acrobot:Acrobot",
        "puddle_world": "okbc.envs.puddle_world:PuddleWorld",
        "pendulum": "okbc.envs.pendulum:Pendulum",
        "navigation": "okbc.envs.navigation:Navigation",
    }
)
BASES = Registry(
    {
        "kernel_clustering": "okbc.bases.kernel_clustering:KernelClustering",
        "fourier": "okbc.bases.fourier:Fourier",
        "tile_coding": "okbc.bases.tile_coding:TileCoding",
        "rbf": "okbc.bases.rbf:RBF",
        "state_clustering": "okbc.bases.state_clustering:StateClustering",
        "ifdd": "okbc.bases.ifdd:IFDD",
        "adaptive_tiles": "okbc.bases.adaptive_tiles:AdaptiveTiles",
        "optimistic_clustering": "okbc.bases.optimistic_clustering:OptimisticClustering",
    }
)
LEARNERS = Registry(
    {
        "sarsa_lambda": "okbc.agents.sarsa_lambda:SarsaLambda",
        "true_online_sarsa_lambda": "okbc.agents.true_online_sarsa:TrueOnlineSarsaLambda",
        "online_lspi": "okbc.agents.online_lspi:OnlineLSPI",
    }
)
DEFAULT_LEARNER = "sarsa_lambda"
AUTO = "auto"  # the basis of okbc.make_agent's agent, which takes no setting

VARIANTS = ("gymnasium", "rlglue", "okbc")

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
    """Register okbc's nine ids with Gymnasium (done once by ``import okbc``); each task is
    imported when an id is first made."""
    import gymnasium as gym

    for (task, variant), env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        entry_point = TASKS.location(task)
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
