"""Agents: linear learners over okbc's bases, compiled for okbc's tasks, generic for the rest.

``LEARNERS`` is the registry the CLI, configs, ``okbc info``, figures and contract tests read;
a learner is one module plus one entry in :mod:`okbc._registry` (the contract:
:mod:`okbc.agents.base`).
"""

from okbc._registry import LEARNERS
from okbc.agents.base import AgentFileError, DivergenceError, EnvOutputError, LinearAgent
from okbc.agents.online_lspi import OnlineLSPI
from okbc.agents.sarsa_lambda import SarsaLambda
from okbc.agents.true_online_sarsa import TrueOnlineSarsaLambda


def load(path, env=None) -> LinearAgent:
    """Read any learner's saved agent (:meth:`LinearAgent.save`); pass ``env`` to go on learning."""
    return LinearAgent.load(path, env=env)


__all__ = [
    "LEARNERS",
    "AgentFileError",
    "DivergenceError",
    "EnvOutputError",
    "LinearAgent",
    "OnlineLSPI",
    "SarsaLambda",
    "TrueOnlineSarsaLambda",
    "load",
]
