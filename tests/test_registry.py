"""The registries name their entries without importing them: listing names, parsing the command
line and ``import okbc`` load no numba; every entry resolves to the class its name says."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import gymnasium as gym
import pytest

import okbc
from okbc import _registry, cli
from okbc.agents import LEARNERS, LinearAgent
from okbc.bases import BASES, Basis, Fourier
from okbc.envs import ENV_IDS, TASKS, OkbcEnv
from okbc.experiments.config import Experiment


@pytest.mark.parametrize(
    ("registry", "kind"), [(BASES, Basis), (LEARNERS, LinearAgent), (TASKS, OkbcEnv)]
)
def test_every_entry_is_the_class_its_name_says(registry, kind):
    for name in registry:
        cls = registry[name]
        assert issubclass(cls, kind)
        assert getattr(cls, "name", name) == name
        assert registry.location(name) == f"{cls.__module__}:{cls.__qualname__}"


def test_the_subpackages_use_the_same_registries():
    assert BASES is _registry.BASES and LEARNERS is _registry.LEARNERS
    assert TASKS is _registry.TASKS and okbc.bases.BASES is BASES


def test_a_class_of_ones_own_is_registered_by_assignment():
    class Mine(Fourier):
        name = "mine"

    BASES["mine"] = Mine
    try:
        assert BASES["mine"] is Mine and "mine" in BASES
        assert BASES.location("mine").endswith(
            ":test_a_class_of_ones_own_is_registered_by_assignment.<locals>.Mine"
        )
    finally:
        del BASES["mine"]
    assert "mine" not in BASES


def test_every_registered_id_makes_its_task():
    for (task, _), env_id in ENV_IDS.items():
        assert gym.spec(env_id).entry_point == TASKS.location(task)
        assert isinstance(gym.make(env_id).unwrapped, TASKS[task])


def test_the_command_lines_experiment_keys_are_experiments_fields():
    fields = tuple(f.name for f in dataclasses.fields(Experiment) if f.name != "settings")
    assert cli.EXPERIMENT_KEYS == fields


@pytest.mark.parametrize(
    "code",
    [
        "import okbc",
        "from okbc.cli import build_parser; build_parser()",
        "import okbc._registry as r; sorted(r.BASES), sorted(r.LEARNERS), sorted(r.TASKS)",
    ],
)
def test_naming_the_entries_imports_no_numba(code):
    numba = "sorted(m for m in sys.modules if m.split('.')[0] == 'numba')[:3]"
    check = f"{code}; import sys; print({numba})"
    out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
