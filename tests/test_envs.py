"""okbc's tasks against Gymnasium's own environments (the oracle) and the RL-Library equations."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from numba import njit

import okbc  # noqa: F401  (registers the ids)
from okbc.envs import Acrobot, CartPole, MountainCar, make_task

GYMNASIUM_PAIRS = [
    ("MountainCar-v0", "okbc/MountainCar-v0"),
    ("CartPole-v1", "okbc/CartPole-v1"),
    ("Acrobot-v1", "okbc/Acrobot-v1"),
]
ALL_IDS = [ours for _, ours in GYMNASIUM_PAIRS] + [
    "okbc/MountainCar-RLGlue-v0",
    "okbc/CartPole-RLGlue-v0",
    "okbc/Acrobot-RLGlue-v0",
]


def assert_same_transition(reference, ours, action):
    ref_obs, ref_r, ref_term, ref_trunc, _ = reference.step(action)
    obs, r, term, trunc, _ = ours.step(action)
    assert obs.dtype == ref_obs.dtype
    np.testing.assert_array_equal(obs, ref_obs)
    assert (r, term, trunc) == (ref_r, ref_term, ref_trunc)
    ref_state = np.asarray(reference.unwrapped.state, dtype=np.float64)
    np.testing.assert_allclose(ours.unwrapped.state, ref_state, rtol=0, atol=1e-12)
    return term or trunc


@pytest.mark.parametrize(("gym_id", "okbc_id"), GYMNASIUM_PAIRS)
def test_matches_gymnasium_step_for_step(gym_id, okbc_id):
    steps = 0
    for seed in range(100):
        reference, ours = gym.make(gym_id), gym.make(okbc_id)
        ref_obs, _ = reference.reset(seed=seed)
        obs, _ = ours.reset(seed=seed)
        assert obs.dtype == ref_obs.dtype
        np.testing.assert_array_equal(obs, ref_obs)
        actions = np.random.default_rng(seed)
        done = False
        while not done:
            done = assert_same_transition(
                reference, ours, int(actions.integers(ours.action_space.n))
            )
            steps += 1
    assert steps >= 100 * 9  # every episode really ran


@pytest.mark.parametrize(("gym_id", "okbc_id"), GYMNASIUM_PAIRS)
def test_spaces_limits_and_thresholds_equal_gymnasium(gym_id, okbc_id):
    reference, ours = gym.make(gym_id), gym.make(okbc_id)
    assert ours.observation_space == reference.observation_space
    assert ours.action_space == reference.action_space
    assert gym.spec(okbc_id).max_episode_steps == gym.spec(gym_id).max_episode_steps
    assert gym.spec(okbc_id).reward_threshold == gym.spec(gym_id).reward_threshold


@pytest.mark.parametrize(("gym_id", "okbc_id"), GYMNASIUM_PAIRS)
def test_reset_options_match_gymnasium(gym_id, okbc_id):
    reference, ours = gym.make(gym_id), gym.make(okbc_id)
    options = {"low": -0.2, "high": 0.1}
    np.testing.assert_array_equal(
        ours.reset(seed=7, options=options)[0], reference.reset(seed=7, options=options)[0]
    )
    with pytest.raises(ValueError, match="'lo'"):
        ours.reset(options={"lo": 0.0})


def run_from_state(gym_id, okbc_id, state, actions):
    """Put both environments in ``state`` and compare every transition of ``actions``."""
    reference, ours = gym.make(gym_id).unwrapped, gym.make(okbc_id).unwrapped
    reference.reset(seed=0)
    ours.reset(seed=0)
    reference.state = np.array(state, dtype=np.float64)
    ours.state = np.array(state, dtype=np.float64)
    for a in actions:
        if assert_same_transition(reference, ours, a):
            break
    return ours


def test_mountain_car_left_wall_stops_the_car():
    ours = run_from_state("MountainCar-v0", "okbc/MountainCar-v0", [-1.15, -0.06], [0])
    assert ours.state.tolist() == [-1.2, 0.0]
    run_from_state("MountainCar-v0", "okbc/MountainCar-v0", [-1.15, -0.06], [0] * 20)


def test_mountain_car_goal_needs_non_negative_velocity_in_gymnasium_variant():
    ours = run_from_state("MountainCar-v0", "okbc/MountainCar-v0", [0.49, 0.02], [2])
    assert ours.state[0] >= 0.5


def test_acrobot_velocity_bounds_and_angle_wrapping():
    # Close to the velocity bounds, and an angle about to pass pi: both clip/wrap in one step.
    run_from_state("Acrobot-v1", "okbc/Acrobot-v1", [3.1, -3.1, 12.5, -28.0], [2, 0, 2, 0])
    ours = run_from_state("Acrobot-v1", "okbc/Acrobot-v1", [3.14, 0.0, 6.0, 0.0], [1])
    assert -math.pi <= ours.state[0] < 0  # wrapped from just above pi


@pytest.mark.parametrize(
    "state",
    [[2.39, 1.0, 0.0, 0.0], [-2.39, -1.0, 0.0, 0.0], [0.0, 0.0, 0.2, 1.0], [0, 0, -0.2, -1]],
)
def test_cartpole_failure_limits(state):
    reference, ours = gym.make("CartPole-v1").unwrapped, gym.make("okbc/CartPole-v1").unwrapped
    for env in (reference, ours):
        env.reset(seed=0)
        env.state = np.array(state, dtype=np.float64)
    assert_same_transition(reference, ours, 1)
    assert ours._done


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_passes(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Cart-Pole's velocities are unbounded, in Gymnasium's own space too.
        warnings.filterwarnings("ignore", message=".*Box observation space .* is -?infinity")
        check_env(gym.make(env_id).unwrapped)


def test_compiled_step_callable_from_numba():
    @njit
    def total_reward(step, state, n):
        total = 0.0
        for i in range(n):
            state, reward, terminated = step(state, i % 3)
            total += reward
            if terminated:
                break
        return total

    task = MountainCar(variant="rlglue").compiled_task
    assert total_reward(task.step, np.array([-0.5, 0.0]), 10) == -10.0


# ---- RL-Glue variants, against the RL-Library equations written out by hand ----


def test_mountain_car_rlglue_fixed_start_and_hand_step():
    env = MountainCar(variant="rlglue")
    obs, _ = env.reset(seed=123)
    np.testing.assert_array_equal(obs, [-0.5, 0.0])
    assert obs.dtype == np.float64
    obs, reward, terminated, truncated, _ = env.step(2)
    v = 0.0 + (1 * 0.001 + math.cos(3 * -0.5) * -0.0025)
    assert obs.tolist() == [-0.5 + v, v]
    assert (reward, terminated, truncated) == (-1.0, False, False)


def test_mountain_car_rlglue_goal_reward_ignores_velocity():
    env = MountainCar(variant="rlglue")
    env.reset()
    env.state = np.array([0.49, 0.015])
    obs, reward, terminated, _, _ = env.step(0)
    assert obs[0] >= 0.5 and obs[1] < 0.015
    assert (reward, terminated) == (0.0, True)


def test_mountain_car_rlglue_random_start_ranges_and_seeding():
    env = MountainCar(variant="rlglue", random_start=True)
    starts = np.array([env.reset(seed=s)[0] for s in range(200)])
    assert starts[:, 0].min() >= -0.625 and starts[:, 0].max() <= -0.375  # -0.5 + 0.25 (U - 0.5)
    assert np.abs(starts[:, 1]).max() <= 0.0125  # 0.025 (U - 0.5)
    assert starts[:, 0].std() > 0.06 and starts[:, 1].std() > 0.006  # spread over the ranges
    rng = np.random.default_rng(3)  # np_random of seed 3: two uniform draws, x then v
    x, v = rng.uniform(), rng.uniform()
    np.testing.assert_array_equal(
        env.reset(seed=3)[0], [-0.5 + 0.25 * (x - 0.5), 0.025 * (v - 0.5)]
    )


def test_cartpole_rlglue_hand_step_and_rewards():
    env = CartPole(variant="rlglue")
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, np.zeros(4))
    obs, reward, terminated, _, _ = env.step(1)
    temp = 10.0 / 1.1
    thetaacc = (0.0 - temp) / (0.5 * (4.0 / 3.0 - 0.1 / 1.1))
    xacc = temp - 0.05 * thetaacc / 1.1
    np.testing.assert_allclose(obs, [0.0, 0.02 * xacc, 0.0, 0.02 * thetaacc], rtol=1e-15)
    assert (reward, terminated) == (1.0, False)

    sutton_barto = CartPole(variant="rlglue", reward="rlglue")
    sutton_barto.reset()
    assert sutton_barto.step(1)[1] == 0.0
    sutton_barto.state = np.array([0.0, 0.0, math.radians(12) - 1e-4, 1.0])
    _, reward, terminated, _, _ = sutton_barto.step(1)
    assert (reward, terminated) == (-1.0, True)


def test_cartpole_rlglue_random_start_ranges():
    env = CartPole(variant="rlglue", random_start=True)
    starts = np.array([env.reset(seed=s)[0] for s in range(200)])
    np.testing.assert_array_less(np.abs(starts).max(axis=0), [0.5, 0.5, 1 / 16, 1 / 16])
    assert np.abs(starts).max(axis=0)[0] > 0.4


def rlglue_acrobot_by_hand(theta1, theta2, dtheta1, dtheta2, torque):
    """RL-Library's AcrobotState.update, transcribed from the Java source."""

    def terminal(t1, t2):
        return -(math.cos(t1) + math.sin(math.pi / 2 - t1 - t2)) > 1.0

    count = 0
    while not terminal(theta1, theta2) and count < 4:
        count += 1
        d1 = 0.25 + (1.0 + 0.25 + math.cos(theta2)) + 2.0
        d2 = (0.25 + 0.5 * math.cos(theta2)) + 1.0
        phi_2 = 0.5 * 9.8 * math.cos(theta1 + theta2 - math.pi / 2.0)
        phi_1 = (
            -(
                0.5 * dtheta2 * dtheta2 * math.sin(theta2)
                - 2 * 0.5 * dtheta1 * dtheta2 * math.sin(theta2)
            )
            + 1.5 * 9.8 * math.cos(theta1 - math.pi / 2.0)
            + phi_2
        )
        theta2_ddot = (
            torque + (d2 / d1) * phi_1 - 0.5 * dtheta1 * dtheta1 * math.sin(theta2) - phi_2
        ) / (0.25 + 1.0 - d2 * d2 / d1)
        theta1_ddot = -(d2 * theta2_ddot + phi_1) / d1
        dtheta1 += theta1_ddot * 0.05
        dtheta2 += theta2_ddot * 0.05
        theta1 += dtheta1 * 0.05
        theta2 += dtheta2 * 0.05
    dtheta1 = max(-4 * math.pi, min(4 * math.pi, dtheta1))
    dtheta2 = max(-9 * math.pi, min(9 * math.pi, dtheta2))
    if abs(theta2) > math.pi:
        theta2, dtheta2 = math.copysign(math.pi, theta2), 0.0
    if abs(theta1) > math.pi:
        theta1, dtheta1 = math.copysign(math.pi, theta1), 0.0
    return [theta1, theta2, dtheta1, dtheta2], terminal(theta1, theta2)


def test_acrobot_rlglue_random_start_is_uniform_in_half_a_unit():
    env = Acrobot(variant="rlglue", random_start=True)
    starts = np.array([env.reset(seed=s)[0] for s in range(200)])
    assert np.abs(starts).max() <= 0.5 and starts.std(axis=0).min() > 0.25
    expected = np.random.default_rng(4).uniform(-0.5, 0.5, size=4)
    np.testing.assert_array_equal(env.reset(seed=4)[0], expected)


def test_acrobot_rlglue_matches_the_java_equations():
    env = Acrobot(variant="rlglue", random_start=True)
    actions = np.random.default_rng(0)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        for _ in range(300):
            a = int(actions.integers(3))
            expected, expected_terminal = rlglue_acrobot_by_hand(*obs, a - 1.0)
            obs, reward, terminated, _, _ = env.step(a)
            np.testing.assert_allclose(obs, expected, rtol=1e-9, atol=1e-9)
            assert terminated == expected_terminal
            assert reward == (0.0 if terminated else -1.0)
            if terminated:
                break


def test_acrobot_rlglue_differs_from_the_book_where_the_sign_matters():
    state = np.array([0.3, -0.4, 2.0, -3.0])
    rlglue = Acrobot(variant="rlglue")
    rlglue.reset()
    rlglue.state = state.copy()
    gymnasium_like = rlglue_acrobot_by_hand(*state, 0.0)[0]
    np.testing.assert_allclose(rlglue.step(1)[0], gymnasium_like, rtol=1e-9)
    # The book's phi1 (-a - b) against RL-Library's -(a - b): different accelerations.
    a, b = 0.5 * 9.0 * math.sin(-0.4), 2 * 0.5 * 2.0 * -3.0 * math.sin(-0.4)
    assert not math.isclose(-a - b, -(a - b))


def test_acrobot_rlglue_start_and_angle_clipping():
    env = Acrobot(variant="rlglue")
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs, np.zeros(4))
    env.state = np.array([math.pi - 0.01, -(math.pi - 0.01), 5.0, 0.0])
    obs, _, terminated, _, _ = env.step(1)
    assert not terminated
    assert (obs[0], obs[2]) == (math.pi, 0.0)  # clipped, and that joint stopped
    assert (obs[1], obs[3]) == (-math.pi, 0.0)


@pytest.mark.parametrize("cls", [MountainCar, CartPole, Acrobot])
def test_step_cap_truncates(cls):
    env = cls(variant="rlglue", max_steps=3)
    env.reset(seed=0)
    assert [env.step(0)[2:4] for _ in range(3)] == [(False, False)] * 2 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_registered_rlglue_ids_have_a_cap_and_no_time_limit_wrapper():
    env = gym.make("okbc/Acrobot-RLGlue-v0", max_steps=2)
    assert env.spec.max_episode_steps is None
    env.reset(seed=0)
    env.step(0)
    assert env.step(0)[3] is True


# ---- Bad input ----


def test_unknown_variant_is_refused():
    with pytest.raises(
        ValueError, match=r"variant must be one of \('gymnasium', 'rlglue'\), got 'rl'"
    ):
        MountainCar(variant="rl")


def test_unknown_option_is_refused():
    with pytest.raises(TypeError, match="goal_velocity"):
        MountainCar(goal_velocity=0.1)
    with pytest.raises(ValueError, match="'random_start' exists only for variant='rlglue'"):
        Acrobot(random_start=True)
    with pytest.raises(ValueError, match=r"reward must be one of \('paper', 'rlglue'\), got 'x'"):
        CartPole(variant="rlglue", reward="x")
    with pytest.raises(ValueError, match="task must be one of"):
        make_task("lunar_lander")


@pytest.mark.parametrize("action", [3, -1, 1.0, "1", True, None])
def test_action_outside_the_space_is_refused(action):
    env = MountainCar()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \{0, \.\.\., 2\}"):
        env.step(action)


def test_numpy_integer_actions_are_accepted():
    env = MountainCar()
    env.reset(seed=0)
    env.step(np.int64(2))
    env.step(np.array(1))


@pytest.mark.parametrize("max_steps", [0, -5])
def test_non_positive_step_cap_is_refused(max_steps):
    message = rf"max_steps must be a positive int below 2\*\*63 or None, got {max_steps}"
    with pytest.raises(ValueError, match=message):
        CartPole(variant="rlglue", max_steps=max_steps)
    with pytest.raises(TypeError, match="max_steps must be a positive int"):
        CartPole(max_steps=2.5)


def test_step_before_reset_is_refused():
    with pytest.raises(RuntimeError, match="reset"):
        Acrobot().step(0)
