"""Stable-Baselines3's ``evaluate_policy`` for okbc's agents."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from okbc.agents.base import MAX_EPISODE_STEPS, LinearAgent, resolve_env
from okbc.validation import check_bool, check_int


def evaluate_policy(
    model: LinearAgent,
    env: gym.Env | str,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    return_episode_rewards: bool = False,
    max_episode_steps: int = MAX_EPISODE_STEPS,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Run ``n_eval_episodes`` episodes of ``model``'s policy in ``env`` without learning.

    As Stable-Baselines3's: returns the mean and standard deviation of the episodes' returns,
    or, with ``return_episode_rewards=True``, the list of returns and the list of lengths.

    Parameters
    ----------
    model : LinearAgent
        Any okbc agent; its ``predict`` chooses the actions, so it is not changed.
    env : gymnasium.Env or str
        The environment (or a registered id); it is reset before every episode, unseeded, so
        seed it first (``env.reset(seed=...)``) for a repeatable evaluation.
    n_eval_episodes : int >= 1, default 10
    deterministic : bool, default True
        Greedy actions, or samples of the agent's exploration policy.
    return_episode_rewards : bool, default False
    max_episode_steps : int >= 1, default 100,000
        An episode still running after this many steps is cut (an env without a time limit of
        its own would otherwise never end), as ``learn`` cuts one.
    """
    if not isinstance(model, LinearAgent):
        raise TypeError(f"model must be an okbc agent, got {model!r:.80}")
    env = resolve_env(env)
    if env is None:
        raise TypeError("evaluate_policy needs an environment, got None")
    check_int("n_eval_episodes", n_eval_episodes, 1)
    check_bool("deterministic", deterministic)
    check_bool("return_episode_rewards", return_episode_rewards)
    check_int("max_episode_steps", max_episode_steps, 1)
    returns: list[float] = []
    lengths: list[int] = []
    for _ in range(n_eval_episodes):
        obs, _ = env.reset()
        total, steps, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated or steps >= max_episode_steps
        returns.append(total)
        lengths.append(steps)
    if return_episode_rewards:
        return returns, lengths
    return float(np.mean(returns)), float(np.std(returns))
