"""okbc's own tasks (Puddle World, the discrete pendulum, Navigation in 1-8 dimensions), their
noise, and every task's reward scale and shift."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy import stats

import okbc  # noqa: F401
from okbc._rng import hashed_uniform
from okbc.envs import ENV_IDS, TASKS, Navigation, Pendulum, PuddleWorld
from okbc.envs.puddle_world import GOAL_SUM, PUDDLE_COST, puddle_depth

OWN = [ENV_IDS[task, "okbc"] for task, cls in TASKS.items() if cls.variants == ("okbc",)]


def test_the_own_tasks_are_registered_with_their_limits():
    assert OWN == ["okbc/PuddleWorld-v0", "okbc/Pendulum-v0", "okbc/Navigation-v0"]
    limits = [gym.spec(env_id).max_episode_steps for env_id in OWN]
    assert limits == [1000, 200, 1000]


@pytest.mark.parametrize("env_id", OWN)
def test_gymnasiums_env_checker_passes(env_id):
    check_env(gym.make(env_id).unwrapped)


def test_the_pendulum_is_gymnasiums_pendulum_v1_step_for_step():
    ours, theirs = Pendulum(), gym.make("Pendulum-v1").unwrapped
    torques = np.array([[-2.0], [0.0], [2.0]], dtype=np.float32)
    for seed in range(10):
        a, _ = ours.reset(seed=seed)
        b, _ = theirs.reset(seed=seed)
        np.testing.assert_array_equal(a, b)
        actions = np.random.default_rng(seed).integers(3, size=500)
        for action in actions:
            a, ra, terminated, truncated, _ = ours.step(int(action))
            b, rb, *_ = theirs.step(torques[action])
            np.testing.assert_array_equal(a, b)
            assert ra == rb and not terminated and not truncated


def test_puddle_depth_by_hand():
    assert puddle_depth(0.3, 0.75) == pytest.approx(0.1)  # on the first puddle's axis
    assert puddle_depth(0.45, 0.6) == pytest.approx(0.1)  # on the second's
    assert puddle_depth(0.45, 0.75) == pytest.approx(0.2)  # where they cross
    assert puddle_depth(0.3, 0.8) == pytest.approx(0.05)
    assert puddle_depth(0.5, 0.9) == 0.0 and puddle_depth(0.9, 0.1) == 0.0


def test_puddle_world_moves_costs_and_ends():
    env = PuddleWorld()
    env.reset(seed=0)
    env.state = np.array([0.3, 0.65, 12345.0, 0.0])  # up into the first puddle
    _, reward, terminated, _, _ = env.step(0)
    x, y = env.state[:2]
    assert abs(x - 0.3) < 0.05 and abs(y - 0.7) < 0.05
    assert reward == pytest.approx(-1.0 - PUDDLE_COST * puddle_depth(x, y))
    assert reward < -1.0 and not terminated
    env.state = np.array([0.97, 0.9, 12345.0, 7.0])
    *_, terminated, _, _ = env.step(0)  # up: x + y passes 1.9
    assert terminated and env.state[0] + env.state[1] >= GOAL_SUM
    for _ in range(50):
        start, _ = env.reset()
        assert start.sum() < GOAL_SUM


def test_the_noise_is_a_function_of_the_state_with_the_stated_spread():
    env = PuddleWorld()
    env.reset(seed=3)
    moves = []
    for counter in range(2000):
        env.state = np.array([0.5, 0.2, 99.0, float(counter)])
        env._done = False
        env.step(2)  # right
        moves.append(env.state[:2] - [0.5, 0.2])
        env.state = np.array([0.5, 0.2, 99.0, float(counter)])
        env._done = False
        env.step(2)
        np.testing.assert_array_equal(moves[-1], env.state[:2] - [0.5, 0.2])  # the same again
    moves = np.array(moves)
    assert moves[:, 0].mean() == pytest.approx(0.05, abs=0.001)
    assert moves[:, 1].mean() == pytest.approx(0.0, abs=0.001)
    assert moves.std(axis=0) == pytest.approx([0.01, 0.01], rel=0.08)
    assert stats.kstest(moves[:, 1] / 0.01, "norm").pvalue > 0.001


def test_hashed_uniforms_are_uniform_and_keyed():
    draws = np.array([hashed_uniform(7.0, float(c)) for c in range(5000)])
    assert stats.kstest(draws, "uniform").pvalue > 0.001
    other = np.array([hashed_uniform(8.0, float(c)) for c in range(5000)])
    assert abs(np.corrcoef(draws, other)[0, 1]) < 0.05


@pytest.mark.parametrize("n_dims", range(1, 9))
def test_navigation_moves_its_goal_coordinates_and_the_others_drift(n_dims):
    goal_dims = min(2, n_dims)
    env = Navigation(n_dims=n_dims, goal_dims=goal_dims)
    obs, _ = env.reset(seed=n_dims)
    assert obs.shape == (n_dims,) and env.action_space.n == 2 * goal_dims
    assert (obs[:goal_dims] <= 0.1).all() and (obs >= 0).all() and (obs <= 1).all()
    drift = []
    for d in range(goal_dims):
        before = env.state[:n_dims].copy()
        env.step(2 * d)  # coordinate d up
        change = env.state[:n_dims] - before
        assert change[d] == pytest.approx(0.05, abs=0.05)
        assert np.delete(np.abs(change[:goal_dims]), d).max(initial=0) < 0.05
        drift.append(change[goal_dims:])
    env.state = np.concatenate([np.full(n_dims, 0.95), [goal_dims, 5.0, 0.0]])
    assert env.step(0)[2]  # every goal coordinate at least 0.9, whatever the drifting ones


def test_the_drifting_coordinates_move_by_the_stated_noise_and_do_not_end_the_episode():
    env = Navigation(n_dims=6, goal_dims=2)
    env.reset(seed=0)
    changes = []
    for counter in range(3000):
        state = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 2, 77.0, float(counter)])
        env.state, env._done = state, False
        env.step(1)
        changes.append(env.state[2:6] - 0.5)
    changes = np.array(changes)
    assert changes.std(axis=0) == pytest.approx([0.05] * 4, rel=0.08)
    assert abs(changes.mean()) < 0.003
    env.state = np.array([0.99, 0.5, 0.99, 0.99, 0.99, 0.99, 2, 77.0, 0.0])
    assert not env.step(0)[2]  # the second goal coordinate is at 0.5


def test_navigation_refuses_impossible_dimensions():
    with pytest.raises(ValueError, match="n_dims"):
        Navigation(n_dims=9)
    with pytest.raises(ValueError, match="goal_dims"):
        Navigation(n_dims=3, goal_dims=4)


@pytest.mark.parametrize("env_id", ["okbc/MountainCar-RLGlue-v0", *OWN])
def test_rewards_are_scaled_and_shifted_as_stated(env_id):
    plain, changed = gym.make(env_id), gym.make(env_id, reward_scale=-2.5, reward_shift=0.75)
    plain.reset(seed=1)
    changed.reset(seed=1)
    for action in np.random.default_rng(0).integers(plain.action_space.n, size=30):
        _, r, *_ = plain.step(int(action))
        _, s, *_ = changed.step(int(action))
        assert s == r * -2.5 + 0.75


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e13, "2"])
@pytest.mark.parametrize("name", ["reward_scale", "reward_shift"])
def test_bad_reward_factors_are_refused(name, value):
    with pytest.raises((TypeError, ValueError), match=name):
        gym.make("okbc/PuddleWorld-v0", **{name: value})
