"""What a Stable-Baselines3 user reaches for: evaluate_policy, learn(total_timesteps=...), an
env id in place of an env, predict(deterministic=False), and a clear refusal of vector envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import okbc
from okbc.agents import SarsaLambda
from okbc.bases import Fourier

MOUNTAIN_CAR = "okbc/MountainCar-v0"


def agent(env=MOUNTAIN_CAR, **settings) -> SarsaLambda:
    return SarsaLambda(env, Fourier(order=1), seed=0, **settings)


def test_an_env_id_is_accepted_wherever_an_env_is(tmp_path):
    made = agent()
    assert made.env.spec.id == MOUNTAIN_CAR and made.uses_compiled_path
    made.learn(episodes=1, max_episode_steps=20)
    loaded = SarsaLambda.load(made.save(tmp_path / "a.npz"), env=MOUNTAIN_CAR)
    assert loaded.env.spec.id == MOUNTAIN_CAR
    mean, std = okbc.evaluate_policy(loaded, MOUNTAIN_CAR, n_eval_episodes=2,
                                     max_episode_steps=30)  # fmt: skip
    assert mean == -30.0 and std == 0.0  # -1 a step, cut at 30 (the car needs ~100)


def test_a_vector_env_is_refused_saying_so():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(MOUNTAIN_CAR)] * 2)
    with pytest.raises(TypeError, match=r"one environment, not a vector env \(SyncVectorEnv of 2"):
        agent(envs)  # before: a message about Box(..., (2, 2), float32)


def test_learn_total_timesteps_learns_exactly_that_many_steps():
    made = agent()
    records = made.learn(total_timesteps=250, max_episode_steps=100)
    assert records["steps"].sum() == 250
    assert records["truncated"][-1]  # the last episode is cut at the budget
    with pytest.raises(TypeError, match=r"episodes or total_timesteps, one of the two"):
        made.learn(episodes=2, total_timesteps=10)
    with pytest.raises(TypeError, match=r"episodes or total_timesteps"):
        made.learn()


def test_learning_by_steps_equals_learning_by_the_same_episodes():
    by_steps = agent().learn(total_timesteps=300, max_episode_steps=100)
    by_episodes = agent().learn(episodes=3, max_episode_steps=100)
    np.testing.assert_array_equal(by_steps["return"], by_episodes["return"])


def test_predict_samples_the_exploration_policy_when_not_deterministic():
    explorer = agent(epsilon=1.0)  # every action random
    obs = np.array([-0.5, 0.0])
    sampled = {explorer.predict(obs, deterministic=False)[0] for _ in range(60)}
    assert sampled == {0, 1, 2}  # before: always the greedy action
    assert {explorer.predict(obs)[0] for _ in range(5)} == {0}  # all Q equal: the first
    greedy = agent(epsilon=0.0)
    greedy.w[:] = np.arange(greedy.w.shape[0])  # a strict maximum
    best = greedy.predict(obs)[0]
    assert {greedy.predict(obs, deterministic=False)[0] for _ in range(20)} == {best}
    with pytest.raises(TypeError, match=r"deterministic must be true or false"):
        greedy.predict(obs, deterministic="no")


def test_predicting_does_not_change_what_the_agent_learns():
    quiet, busy = agent(epsilon=0.1), agent(epsilon=0.1)
    for _ in range(10):
        busy.predict(np.array([-0.5, 0.0]), deterministic=False)
    a = quiet.learn(episodes=2, max_episode_steps=50)
    b = busy.learn(episodes=2, max_episode_steps=50)
    np.testing.assert_array_equal(a["return"], b["return"])
    np.testing.assert_array_equal(quiet.w, busy.w)


def test_evaluate_policy_returns_sb3_s_values():
    made = agent()
    env = gym.make(MOUNTAIN_CAR)
    env.reset(seed=3)
    returns, lengths = okbc.evaluate_policy(
        made, env, n_eval_episodes=3, return_episode_rewards=True, max_episode_steps=40
    )
    assert returns == [-40.0] * 3 and lengths == [40] * 3
    with pytest.raises(ValueError, match=r"n_eval_episodes must be an int >= 1"):
        okbc.evaluate_policy(made, env, n_eval_episodes=0)


def test_a_csv_log_has_sb3_s_columns_one_row_per_episode(tmp_path):
    import csv

    from okbc.agents.logger import COLUMNS, CSVLogger

    logger = CSVLogger(tmp_path / "logs" / "progress.csv")
    records = agent().learn(episodes=3, max_episode_steps=40, callback=logger)
    logger.close()
    with open(tmp_path / "logs" / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 3
    assert [int(r["time/total_timesteps"]) for r in rows] == list(np.cumsum(records["steps"]))
    assert float(rows[-1]["rollout/ep_rew_mean"]) == records["return"].mean()


def test_an_unbounded_space_is_refused_with_ranges_from_sampled_states():
    env = gym.make("CartPole-v1")  # velocities unbounded
    before = env.unwrapped.np_random_seed if hasattr(env.unwrapped, "np_random_seed") else None
    with pytest.raises(ValueError, match=r"unbounded in dimension\(s\) \[1, 3\].*for example "
                       r"state_bounds=\[\(-4\.8, 4\.8\), \(-\d"):  # fmt: skip
        SarsaLambda(env, Fourier())
    if before is not None:  # the suggestion stepped a copy, never the user's env
        assert env.unwrapped.np_random_seed == before


def test_a_tensorboard_log_holds_the_csv_columns(tmp_path):
    pytest.importorskip("tensorboardX")
    import struct

    from tensorboardX.proto.event_pb2 import Event

    from okbc.agents.logger import TensorBoardLogger

    logger = TensorBoardLogger(tmp_path / "runs")
    records = agent().learn(episodes=3, max_episode_steps=40, callback=logger)
    logger.close()
    (path,) = (tmp_path / "runs").glob("events.out.tfevents.*")
    data, scalars = path.read_bytes(), {}
    while data:  # TFRecords: length, its CRC, the Event, its CRC
        (length,) = struct.unpack("<Q", data[:8])
        event = Event.FromString(data[12 : 12 + length])
        for value in event.summary.value:
            scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
        data = data[16 + length :]
    rewards = scalars["rollout/ep_rew_mean"]
    assert [step for step, _ in rewards] == list(np.cumsum(records["steps"]))
    assert rewards[-1][1] == pytest.approx(records["return"].mean())
