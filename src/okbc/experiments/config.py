"""An experiment: task, basis, learner, settings, episodes, runs and seed, checked before any work.

Settings are one flat mapping of names to values; each name belongs to exactly one of the task,
the basis or the learner (``okbc info`` lists them), so ``--set alpha=0.1`` and
``--set k_min=0.4`` need no prefix. Everything is validated by building the task, the basis and
the agent once. Tasks, bases and learners come from their registries (``okbc.envs.TASKS``,
``okbc.bases.BASES``, ``okbc.agents.LEARNERS``); a task may also be any registered Gymnasium id
(run on the generic path, its only setting ``time_limit``), and the basis ``"auto"``:
:func:`okbc.make_agent`'s agent, which takes no basis or learner setting.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from typing import Any

import gymnasium as gym
import numpy as np

from okbc._io import NestingError, check_depth, parse_json
from okbc._registry import AUTO, DEFAULT_LEARNER
from okbc._source import learning_code
from okbc.agents import LEARNERS, LinearAgent
from okbc.agents.base import NOT_SETTINGS
from okbc.agents.recommended import ABLATIONS, ablated, make_agent
from okbc.bases import BASES
from okbc.envs import ENV_IDS, TASKS, OkbcEnv
from okbc.validation import check_choice, check_int, check_keys

# Constructor arguments of tasks and bases that are not experiment settings.
_NOT_TASK_OR_BASIS_SETTINGS = frozenset({"self", "variant", "render_mode"})
OWNERS = ("task", "basis", "learner", "agent")
# basis="auto"'s one setting, for the any-task report's ablation only: make_agent has none.
ABLATION = "ablation"
# A task setting that is not a constructor argument: the TimeLimit of the registered id
# (gymnasium.make's max_episode_steps). None keeps the id's own: 200 for okbc/MountainCar-v0,
# 500 for CartPole-v1 and Acrobot-v1, none for the RL-Glue ids (their max_steps caps them).
TIME_LIMIT = "time_limit"
TIME_LIMIT_HELP = "TimeLimit of the registered id in steps; None keeps the id's own"
# The largest experiment okbc accepts: each run is three files and each episode a CSV row, and
# validating or resuming an experiment looks at every run. Beyond these, split the work into
# several experiments (other seeds, other folders).
MAX_RUNS = 10_000
MAX_EPISODES = 100_000
# The variant of an experiment on a Gymnasium id that is not okbc's (it has none).
NO_VARIANT = ""


def task_class(task: str) -> type[OkbcEnv] | None:
    """okbc's class of ``task``, or None for a Gymnasium id of another package."""
    return TASKS.get(task)


def check_task(task: object) -> str:
    """One of okbc's task names, or a registered Gymnasium id (not one of okbc's: those are
    its tasks and variants)."""
    if task in TASKS:
        return task  # type: ignore[return-value]
    own = {env_id: key for key, env_id in ENV_IDS.items()}
    if task in own:
        name, variant = own[task]
        raise ValueError(
            f"{task!r} is okbc's task {name!r}: give task={name!r}, variant={variant!r}"
        )
    if isinstance(task, str) and task:
        try:
            gym.spec(task)
            return task
        except gym.error.Error:
            pass
    raise ValueError(
        f"task must be one of okbc's ({', '.join(TASKS)}) or a registered Gymnasium id, "
        f"got {task!r}"
    )


def default_variant(task: str) -> str:
    """The variant an experiment runs unless told: the paper's RL-Glue task where there is one,
    the task's own where okbc's task has one variant, none for another package's id."""
    cls = task_class(task)
    if cls is None:
        return NO_VARIANT
    return "rlglue" if "rlglue" in cls.variants else cls.variants[0]


def env_id(task: str, variant: str) -> str:
    return task if task_class(task) is None else ENV_IDS[task, variant]


def parameters(callable_) -> dict[str, Any]:
    """Constructor parameters (name -> default) of a task, basis or learner that an experiment
    may set."""
    skip = NOT_SETTINGS | _NOT_TASK_OR_BASIS_SETTINGS
    if callable_ is None:  # another package's task: its time limit only
        return {TIME_LIMIT: None}
    signature = inspect.signature(callable_)
    found = {
        name: p.default
        for name, p in signature.parameters.items()
        if name not in skip and p.kind is p.POSITIONAL_OR_KEYWORD
    }
    return {**found, TIME_LIMIT: None} if callable_ in TASKS.values() else found


def _classes(task: str, basis: str, learner: str) -> dict[str, Any]:
    """The classes whose settings an experiment takes (make_agent's agent: the task's alone)."""
    classes = {"task": task_class(task)}
    if basis != AUTO:
        classes.update(basis=BASES[basis], learner=LEARNERS[learner])
    return classes


def setting_owners(task: str, basis: str, learner: str = DEFAULT_LEARNER) -> dict[str, str]:
    """Which of "task", "basis", "learner" (or, for basis="auto", "agent") each settable name
    belongs to."""
    owners = {
        name: owner
        for owner, cls in _classes(task, basis, learner).items()
        for name in parameters(cls)
    }
    return {**owners, ABLATION: "agent"} if basis == AUTO else owners


def setting_defaults(task: str, basis: str, learner: str = DEFAULT_LEARNER) -> dict[str, Any]:
    """Every settable name's default (the constructors' defaults)."""
    defaults: dict[str, Any] = {ABLATION: None} if basis == AUTO else {}
    for cls in _classes(task, basis, learner).values():
        defaults.update(parameters(cls))
    return defaults


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One task and method, ``runs`` independent runs of ``episodes`` learning episodes.

    Every field is checked when the experiment is made, and an agent is built from it then, so
    that a bad setting is refused before any work.

    Attributes
    ----------
    task : str
        A key of ``okbc.envs.TASKS`` (``mountain_car``, ``cartpole``, ``acrobot``, ...), or a
        registered Gymnasium id of another package (``CartPole-v1``: the generic path).
    basis : str
        A key of ``okbc.bases.BASES``, or ``"auto"``: :func:`okbc.make_agent`'s agent.
    learner : str, default "sarsa_lambda"
        A key of ``okbc.agents.LEARNERS`` (with ``basis="auto"``, the default only).
    variant : {"rlglue", "gymnasium", "okbc"} or None, default None
        The task's registered variant (``okbc info`` lists the ids); ``None``: ``"rlglue"``
        where the task has it, else its one variant ("" for another package's id).
    settings : dict, default {}
        The task's, the basis's and the learner's settings by name (``--set``), plain JSON
        data; each goes to the class that takes it.
    episodes : int in [1, 100,000], default 100
        Learning episodes per run.
    runs : int in [1, 10,000], default 10
        Independent runs, each with its own seed spawned from ``seed``.
    seed : int >= 0, default 0
    label : str, default ""
        The experiment's name in figures and folders (default: task, basis and learner).
    """

    task: str
    basis: str
    learner: str = DEFAULT_LEARNER
    variant: str | None = None
    settings: dict[str, Any] = dataclasses.field(default_factory=dict)
    episodes: int = 100
    runs: int = 10
    seed: int = 0
    label: str = ""

    def __post_init__(self) -> None:
        check_task(self.task)
        check_choice("basis", self.basis, (*BASES, AUTO))
        check_choice("learner", self.learner, tuple(LEARNERS))
        if self.basis == AUTO and self.learner != DEFAULT_LEARNER:
            raise ValueError(
                f"basis='auto' is okbc.make_agent's agent, which has its own learner: leave "
                f"learner at {DEFAULT_LEARNER!r}, got {self.learner!r}"
            )
        if self.variant is None:
            object.__setattr__(self, "variant", default_variant(self.task))
        cls = task_class(self.task)
        check_choice("variant", self.variant, cls.variants if cls else (NO_VARIANT,))
        check_size("episodes", self.episodes, MAX_EPISODES, "split learning over several runs")
        check_size("runs", self.runs, MAX_RUNS, "split the runs over experiments with other seeds")
        check_int("seed", self.seed, 0)
        check_label(self.label)
        if not isinstance(self.settings, dict):
            raise TypeError(f"settings must be a table of name = value, got {self.settings!r}")
        owners = setting_owners(self.task, self.basis, self.learner)
        unknown = sorted(set(self.settings) - set(owners))
        if unknown:
            raise ValueError(
                f"unknown setting {unknown[0]!r} for task {self.task!r}, basis {self.basis!r} "
                f"and learner {self.learner!r}; allowed: {', '.join(sorted(owners))}"
            )
        check_depth(self.settings, "settings")  # plain data: they go into config.json
        try:
            json.dumps(self.settings)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"settings must be plain JSON data ({exc})") from None
        agent = self.build(0)  # every value checked by the classes themselves, before any run
        object.__setattr__(self, "_resolved", _resolve(self, agent))

    @property
    def name(self) -> str:
        learner = "" if self.learner == DEFAULT_LEARNER else f"-{self.learner}"
        task = self.task.replace("/", "_").replace(":", "_")  # an id may name a namespace
        variant = f"-{self.variant}" if self.variant else ""
        return self.label or f"{task}{variant}-{self.basis}{learner}"

    def split_settings(self) -> dict[str, dict[str, Any]]:
        """The settings by owner: ``{"task": ..., "basis": ..., "learner": ...}``."""
        owners = setting_owners(self.task, self.basis, self.learner)
        parts: dict[str, dict] = {owner: {} for owner in OWNERS}
        for name, value in self.settings.items():
            parts[owners[name]][name] = value
        cls = task_class(self.task)
        bounds = None if cls is None or self.basis == AUTO else cls.state_bounds
        if "state_bounds" not in parts["basis"] and bounds is not None:
            parts["basis"]["state_bounds"] = bounds
        return parts

    def run_seed(self, run: int) -> int:
        """Independent seed of run ``run``, spawned from the experiment's seed: child ``run``
        of ``SeedSequence(seed).spawn(runs)``, built directly (O(1), not O(runs))."""
        child = np.random.SeedSequence(self.seed, spawn_key=(run,))
        return int(child.generate_state(1)[0])

    def build(self, run: int) -> LinearAgent:
        """The agent of run ``run``, with its environment and basis, ready to learn."""
        parts = self.split_settings()
        task = dict(parts["task"])
        time_limit = task.pop(TIME_LIMIT, None)
        if time_limit is not None:
            task["max_episode_steps"] = check_int(TIME_LIMIT, time_limit, 1)
        env = gym.make(env_id(self.task, self.variant), **task)
        if self.basis == AUTO:
            without = parts["agent"].get(ABLATION)
            if without is not None and without not in ABLATIONS:
                raise ValueError(f"ablation must be one of {sorted(ABLATIONS)}, got {without!r}")
            return ablated(env, self.run_seed(run), without)
        basis = BASES[self.basis](**parts["basis"])
        return LEARNERS[self.learner](env, basis, seed=self.run_seed(run), **parts["learner"])

    def learning_code(self) -> str:
        """The digest of the code its runs' numbers depend on: okbc's learning code, of the
        bases and learners only its own (:func:`okbc._source.learning_code`)."""
        if self.basis == AUTO:
            return learning_code((make_agent,))
        return learning_code((BASES[self.basis], LEARNERS[self.learner]))

    def resolved_settings(self) -> dict[str, dict[str, Any]]:
        """Every setting the runs use, defaults included: task, basis and learner (as JSON
        data: what config.json and a unit's seal record)."""
        return json.loads(self._resolved)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Experiment:
        if not isinstance(data, dict):
            raise TypeError(f"an experiment must be a table of fields, got {data!r}")
        check_keys("experiment field", data, {f.name for f in dataclasses.fields(cls)})
        for name, registry in (("task", TASKS), ("basis", (*BASES, AUTO))):
            if name not in data:
                raise ValueError(f"an experiment needs a {name}: one of {', '.join(registry)}")
        return cls(**data)


def _resolve(exp: Experiment, agent: LinearAgent) -> str:
    """``exp``'s resolved settings as JSON text, read off its built ``agent``."""
    raw = agent.env.unwrapped
    names = set(parameters(task_class(exp.task))) - {TIME_LIMIT}
    task = {name: getattr(raw, name) for name in sorted(names)}
    task.update(env_id=env_id(exp.task, exp.variant), time_limit=agent.env.spec.max_episode_steps)
    learner = {name: getattr(agent, name) for name in agent.parameter_names()}
    resolved = {"task": task, "basis": agent.basis.get_params(), "learner": learner}
    if exp.basis == AUTO:
        resolved["agent"] = {ABLATION: exp.settings.get(ABLATION)}
    return json.dumps(resolved)


def check_size(name: str, value: object, limit: int, how: str) -> int:
    """A count of work in [1, limit], or an error naming the limit and how to go past it."""
    if isinstance(value, int) and not isinstance(value, bool) and value > limit:
        raise ValueError(f"{name} must be at most {limit:,} (got {value:,}): {how}")
    return check_int(name, value, 1, limit)


def check_label(label: object) -> str:
    """A label names the method in figures and, by default, its results folder: a plain name,
    never a path."""
    if not isinstance(label, str):
        raise TypeError(f"label must be a string, got {label!r}")
    if "/" in label or "\\" in label or label in (".", "..") or "\0" in label:
        raise ValueError(
            f"label must be a name without path separators and not '.' or '..', got {label!r}"
        )
    return label


def check_workers(workers: object) -> int | None:
    """``None`` (all cores) or a positive number of worker processes."""
    return None if workers is None else check_int("workers", workers, 1)


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, true/false, null, lists, quoted strings), else a
    string; lists nested deeper than okbc accepts are refused."""
    try:
        return parse_json(text, f"--set value {text:.40}")
    except NestingError:
        raise
    except ValueError:
        return text


def parse_assignments(pairs: list[str]) -> dict[str, Any]:
    settings = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set takes name=value, got {pair!r}")
        settings[name.strip()] = parse_value(value.strip())
    return settings
