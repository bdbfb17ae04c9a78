"""The generic path checks what an env returns before the kernels see it: an observation of the
wrong shape or type, a non-finite observation or reward is an error naming the env, the step
and the value, never a broadcast, a numba error, or a divergence."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import okbc  # noqa: F401
from okbc.agents import LEARNERS, EnvOutputError
from okbc.bases import Fourier


class Faulty(gym.Wrapper):
    """Mountain Car that returns ``bad`` instead of the observation (or the reward) at step
    ``at``."""

    def __init__(self, env, at: int, bad, what: str = "obs"):
        super().__init__(env)
        self.at, self.bad, self.what, self.count = at, bad, what, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.count += 1
        if self.count == self.at:
            if self.what == "obs":
                obs = self.bad
            else:
                reward = self.bad
        return obs, reward, terminated, truncated, info


CASES = [
    ("obs", np.float64(0.3), r"shape \(\) where the space says \(2,\)"),
    ("obs", np.zeros(3), r"shape \(3,\) where the space says \(2,\)"),
    ("obs", np.array([0.1, np.nan]), "a non-finite observation"),
    ("obs", np.array([np.inf, 0.0]), "a non-finite observation"),
    ("obs", ["a", "b"], "not a vector of numbers"),
    ("obs", None, r"shape \(\) where the space says \(2,\): None"),
    ("reward", float("nan"), "a reward nan that is not a finite number"),
    ("reward", float("-inf"), "a reward -inf"),
    ("reward", "x", "a reward 'x'"),
]


@pytest.mark.parametrize("learner", sorted(LEARNERS))
@pytest.mark.parametrize(("what", "bad", "message"), CASES)
def test_a_bad_observation_or_reward_is_named(learner, what, bad, message):
    env = Faulty(gym.make("MountainCar-v0"), at=7, bad=bad, what=what)
    agent = LEARNERS[learner](env, Fourier(order=1), seed=0)
    with pytest.raises(EnvOutputError, match=message) as exc:
        agent.learn(1)
    assert "MountainCar-v0 returned" in str(exc.value)
    assert "at step 7 of episode 0" in str(exc.value)
