"""okbc: reinforcement learning with online basis construction.

The kernel-clustering basis of Tziortziotis & Blekas (SETN 2012), the Fourier basis, SARSA(lambda)
and the paper's three tasks, compiled with numba. ``import okbc`` registers the tasks with
Gymnasium (see :mod:`okbc.envs`). ``okbc.evaluate_policy`` is Stable-Baselines3's, for okbc's
agents (:func:`okbc.agents.evaluation.evaluate_policy`). ``okbc.make_agent(env, seed)`` is okbc's
recommended agent for any task, with no setting (:mod:`okbc.agents.recommended`).
"""

import importlib

from okbc._registry import register_envs

__version__ = "0.1.0"

register_envs()

# Imported on first use: ``import okbc`` (which registers the tasks by name) loads no numba.
SUBPACKAGES = ("agents", "bases", "envs", "experiments", "figures", "validation")


def __getattr__(name: str):
    if name in SUBPACKAGES:
        return importlib.import_module(f"okbc.{name}")
    if name == "evaluate_policy":
        from okbc.agents.evaluation import evaluate_policy

        return evaluate_policy
    if name == "make_agent":
        from okbc.agents.recommended import make_agent

        return make_agent
    raise AttributeError(f"module 'okbc' has no attribute {name!r}")
