"""Agents: SARSA(lambda) over okbc's bases, compiled for okbc's tasks, generic for the rest."""

from okbc.agents.sarsa_lambda import DivergenceError, SarsaLambda

__all__ = ["DivergenceError", "SarsaLambda"]
