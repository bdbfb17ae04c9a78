"""An experiment: task, basis, agent settings, episodes, runs and seed, checked before any work.

Settings are one flat mapping of names to values; each name belongs to exactly one of the task,
the basis or the agent (``okbc info`` lists them), so ``--set alpha=0.1`` and ``--set k_min=0.4``
need no prefix. Everything is validated by building the task, the basis and the agent once.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from typing import Any

import gymnasium as gym
import numpy as np

from okbc.agents import SarsaLambda
from okbc.bases import BASES
from okbc.envs import TASKS, VARIANTS
from okbc.validation import check_choice, check_int, check_keys

# Gymnasium ids of each task variant; the RL-Glue ones carry okbc's step cap, not a TimeLimit.
ENV_IDS = {
    ("mountain_car", "gymnasium"): "okbc/MountainCar-v0",
    ("cartpole", "gymnasium"): "okbc/CartPole-v1",
    ("acrobot", "gymnasium"): "okbc/Acrobot-v1",
    ("mountain_car", "rlglue"): "okbc/MountainCar-RLGlue-v0",
    ("cartpole", "rlglue"): "okbc/CartPole-RLGlue-v0",
    ("acrobot", "rlglue"): "okbc/Acrobot-RLGlue-v0",
}
# Cart-Pole's velocities are unbounded; these are RL-Library's task-spec ranges (x, x_dot,
# theta, theta_dot), used to scale states unless state_bounds is set.
DEFAULT_STATE_BOUNDS = {
    "cartpole": [[-2.4, 2.4], [-6.0, 6.0], [-math.radians(12), math.radians(12)], [-6.0, 6.0]]
}
_NOT_SETTINGS = {"self", "env", "basis", "seed", "path", "variant", "render_mode"}


def _parameters(callable_) -> dict[str, Any]:
    """Constructor parameters (name -> default) that an experiment may set."""
    signature = inspect.signature(callable_)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if name not in _NOT_SETTINGS and p.kind is p.POSITIONAL_OR_KEYWORD
    }


def setting_owners(task: str, basis: str) -> dict[str, str]:
    """Which of "task", "basis" or "agent" each settable name belongs to."""
    owners = {name: "task" for name in _parameters(TASKS[task])}
    owners.update({name: "basis" for name in _parameters(BASES[basis])})
    owners.update({name: "agent" for name in _parameters(SarsaLambda)})
    return owners


def setting_defaults(task: str, basis: str) -> dict[str, Any]:
    """Every settable name's default (the constructors' defaults)."""
    return {**_parameters(TASKS[task]), **_parameters(BASES[basis]), **_parameters(SarsaLambda)}


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One task and method, ``runs`` independent runs of ``episodes`` learning episodes."""

    task: str
    basis: str
    variant: str = "rlglue"
    settings: dict[str, Any] = dataclasses.field(default_factory=dict)
    episodes: int = 100
    runs: int = 10
    seed: int = 0
    label: str = ""

    def __post_init__(self) -> None:
        check_choice("task", self.task, tuple(TASKS))
        check_choice("basis", self.basis, tuple(BASES))
        check_choice("variant", self.variant, VARIANTS)
        check_int("episodes", self.episodes, 1)
        check_int("runs", self.runs, 1)
        check_int("seed", self.seed, 0)
        owners = setting_owners(self.task, self.basis)
        unknown = sorted(set(self.settings) - set(owners))
        if unknown:
            raise ValueError(
                f"unknown setting {unknown[0]!r} for task {self.task!r} with basis "
                f"{self.basis!r}; allowed: {', '.join(sorted(owners))}"
            )
        json.dumps(self.settings)  # settings must be plain data: they go into config.json
        self.build(0)  # every value checked by the classes themselves, before any run

    @property
    def name(self) -> str:
        return self.label or f"{self.task}-{self.variant}-{self.basis}"

    def split_settings(self) -> tuple[dict, dict, dict]:
        owners = setting_owners(self.task, self.basis)
        parts: dict[str, dict] = {"task": {}, "basis": {}, "agent": {}}
        for name, value in self.settings.items():
            parts[owners[name]][name] = value
        if "state_bounds" not in parts["basis"] and self.task in DEFAULT_STATE_BOUNDS:
            parts["basis"]["state_bounds"] = DEFAULT_STATE_BOUNDS[self.task]
        return parts["task"], parts["basis"], parts["agent"]

    def run_seed(self, run: int) -> int:
        """Independent seed of run ``run``, spawned from the experiment's seed."""
        child = np.random.SeedSequence(self.seed).spawn(self.runs)[run]
        return int(child.generate_state(1)[0])

    def build(self, run: int) -> SarsaLambda:
        """The agent of run ``run``, with its environment and basis, ready to learn."""
        task_settings, basis_settings, agent_settings = self.split_settings()
        env = gym.make(ENV_IDS[self.task, self.variant], **task_settings)
        basis = BASES[self.basis](**basis_settings)
        return SarsaLambda(env, basis, seed=self.run_seed(run), **agent_settings)

    def resolved_settings(self) -> dict[str, dict[str, Any]]:
        """Every setting the runs use, defaults included: task, basis and agent."""
        agent = self.build(0)
        raw = agent.env.unwrapped
        task = {name: getattr(raw, name) for name in _parameters(TASKS[self.task])}
        task.update(
            env_id=ENV_IDS[self.task, self.variant], time_limit=agent.env.spec.max_episode_steps
        )
        names = [n for n in _parameters(SarsaLambda) if n != "alpha"]
        agent_settings = {"alpha": agent.alpha, **{n: getattr(agent, n) for n in names}}
        return {"task": task, "basis": agent.basis.get_params(), "agent": agent_settings}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Experiment:
        check_keys("experiment field", data, {f.name for f in dataclasses.fields(cls)})
        return cls(**data)


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, true/false, null, lists, quoted strings), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_assignments(pairs: list[str]) -> dict[str, Any]:
    settings = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set takes name=value, got {pair!r}")
        settings[name.strip()] = parse_value(value.strip())
    return settings
