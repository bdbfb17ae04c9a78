"""Agents: SARSA(lambda) over okbc's bases, compiled for okbc's tasks, generic for any Gymnasium env."""

from okbc.agents.sarsa_lambda import DivergenceError, SarsaLambda

__all__ = ["DivergenceError", "SarsaLambda"]
