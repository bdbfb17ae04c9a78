"""The learners' prior value: Q = prior_value + phi^T w, a fixed number, the highest
return-to-go seen ("max_return", gamma = 1) or R-max's bound from the highest reward seen
("max_reward", gamma < 1), on both paths; and the invariance they buy to the rewards' scale
and, with a discount, to a shift of the rewards where no state is terminal."""

from __future__ import annotations

import io
import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import okbc
from okbc.agents import AgentFileError, SarsaLambda, TrueOnlineSarsaLambda, load
from okbc.agents.base import RECORD_KEYS
from okbc.bases import Fourier, OptimisticClustering

LEARNERS = (SarsaLambda, TrueOnlineSarsaLambda)


class RewardMinusPrior(gym.Wrapper):
    """What a learner with a fixed prior c learns from, as a reward: r - c where the episode
    terminates, r - (1 - gamma) c elsewhere (the generic path: a wrapper is not transparent)."""

    def __init__(self, env, prior, gamma):
        super().__init__(env)
        self.prior, self.gamma = prior, gamma

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        shift = self.prior if terminated else (1.0 - self.gamma) * self.prior
        return obs, reward - shift, terminated, truncated, info


class Rewards(gym.Wrapper):
    """Records every episode's rewards."""

    def __init__(self, env):
        super().__init__(env)
        self.episodes = []

    def reset(self, **kwargs):
        self.episodes.append([])
        return self.env.reset(**kwargs)

    def step(self, action):
        result = self.env.step(action)
        self.episodes[-1].append(result[1])
        return result


def highest_return_to_go(rewards) -> float:
    return max(sum(rewards[t:]) for t in range(len(rewards)))


def puddles(**kwargs):
    # rewards above 0 on most steps, below in the puddles: a prior that rises
    return gym.make("okbc/PuddleWorld-v0", max_episode_steps=200, reward_shift=2.0, **kwargs)


@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_a_fixed_prior_learns_what_prior_zero_learns_from_the_reward_less_the_prior(learner, gamma):
    prior = -7.5
    shifted = learner(
        puddles(), Fourier(order=2), alpha=0.01, gamma=gamma, prior_value=prior, seed=4
    )
    plain = learner(
        RewardMinusPrior(puddles(), prior, gamma), Fourier(order=2), alpha=0.01, gamma=gamma,
        seed=4,
    )  # fmt: skip
    fresh = shifted.q_values(np.array([0.2, 0.3]))
    np.testing.assert_array_equal(fresh, np.full(4, prior))  # zero weights: Q is the prior
    a, b = shifted.learn(5), plain.learn(5)
    np.testing.assert_array_equal(a["steps"], b["steps"])
    np.testing.assert_array_equal(shifted.w, plain.w)
    obs = np.array([0.6, 0.1])
    np.testing.assert_array_equal(shifted.q_values(obs), plain.q_values(obs) + prior)
    # the record keeps the task's own reward: the wrapper's less what it subtracted
    ended = ~a["truncated"]
    subtracted = prior * ended + (1.0 - gamma) * prior * (a["steps"] - ended)
    np.testing.assert_allclose(a["return"] - subtracted, b["return"], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("learner", LEARNERS)
def test_the_running_prior_is_the_highest_return_to_go_seen_after_each_episode(learner):
    env = Rewards(puddles())
    agent = learner(env, OptimisticClustering(), prior_value="max_return", seed=2)
    priors = []
    agent.learn(6, callback=lambda record, a: priors.append(a.current_prior))
    best = np.maximum.accumulate([max(0.0, highest_return_to_go(e)) for e in env.episodes])
    np.testing.assert_allclose(priors, best, rtol=1e-12)
    assert priors[-1] > 0  # it rose: rewards above 0


@pytest.mark.parametrize("learner", LEARNERS)
def test_the_rmax_prior_is_the_highest_reward_seen_over_one_minus_gamma(learner):
    env = Rewards(puddles())
    agent = learner(env, OptimisticClustering(), gamma=0.99, prior_value="max_reward", seed=2)
    priors = []
    agent.learn(6, callback=lambda record, a: priors.append(a.current_prior))
    best = np.maximum.accumulate([max(0.0, max(e) / (1.0 - 0.99)) for e in env.episodes])
    np.testing.assert_array_equal(priors, best)
    assert priors[-1] > 0  # it rose: rewards above 0


def test_with_a_discount_a_shift_where_no_state_is_terminal_changes_little():
    """The pendulum never terminates. Shifted by c with every reward above 0, R-max's prior is
    (r_max + c) / (1 - gamma), so every learned reward r + c - (1 - gamma) prior is r - r_max,
    whatever c: two shifts learn the same, up to rounding. With gamma = 1 and the highest
    return-to-go (make_agent's earlier design) the values of positive rewards grow without
    bound: shifted, it keeps the first action it tries and swings far less well."""
    episodes = 3
    returns = {}
    for prior, gamma, shifts in (
        ("max_reward", 0.995, (17.0, 34.0)),
        ("max_return", 1.0, (0.0, 17.0)),
    ):
        for c in shifts:  # the pendulum's rewards are above -16.3: shifted, all positive
            env = gym.make("okbc/Pendulum-v0", reward_shift=c)
            agent = SarsaLambda(env, OptimisticClustering(), gamma=gamma, prior_value=prior, seed=3)
            returns[prior, c] = agent.learn(episodes)["return"] - 200 * c
    np.testing.assert_allclose(returns["max_reward", 17.0], returns["max_reward", 34.0], rtol=1e-6)
    assert (returns["max_return", 17.0] < 1.3 * returns["max_return", 0.0]).all()


@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize("task", ["okbc/PuddleWorld-v0", "okbc/Pendulum-v0", "okbc/Navigation-v0"])
@pytest.mark.parametrize(("prior", "gamma"), [("max_return", 1.0), ("max_reward", 0.99)])
def test_both_paths_give_identical_numbers_with_a_running_prior_and_shifted_rewards(
    learner, task, prior, gamma
):
    runs = {}
    for path in ("compiled", "generic"):
        env = gym.make(task, max_episode_steps=150, reward_scale=0.5, reward_shift=1.5)
        agent = learner(
            env, OptimisticClustering(), gamma=gamma, prior_value=prior, seed=5, path=path
        )
        runs[path] = agent.learn(4), agent
    (compiled, a), (generic, b) = runs["compiled"], runs["generic"]
    for key in RECORD_KEYS:
        if key != "seconds":
            np.testing.assert_array_equal(compiled[key], generic[key], err_msg=key)
    np.testing.assert_array_equal(a.w, b.w)
    assert a.current_prior == b.current_prior > 0


@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize("factor", [2.0**-10, 2.0**12])
def test_rewards_scaled_by_a_power_of_two_change_no_action(learner, factor):
    """Optimistic clustering, alpha / phi^T phi and the running prior: nothing depends on the
    rewards' scale (the prior is a return, so it scales with them), so every action is the
    same and every value scales exactly (a power of 2 scales floating-point numbers without
    rounding)."""
    runs = []
    for scale in (1.0, factor):
        env = gym.make(
            "okbc/PuddleWorld-v0", max_episode_steps=200, reward_scale=scale, reward_shift=2 * scale
        )
        agent = learner(env, OptimisticClustering(), prior_value="max_return", seed=8)
        runs.append((agent.learn(6), agent))
    (a, one), (b, scaled) = runs
    np.testing.assert_array_equal(a["steps"], b["steps"])
    np.testing.assert_array_equal(a["return"] * factor, b["return"])
    np.testing.assert_array_equal(one.w * factor, scaled.w)
    assert one.current_prior * factor == scaled.current_prior > 0


def test_a_prior_in_the_rewards_units_is_not_scale_free():
    """The test above can fail: linear TD from zero weights scales with the rewards at any
    step size, but a prior in the rewards' units (a fixed 1.0 where returns are in the
    hundreds) does not scale with them, and the actions change."""
    steps = []
    for scale in (1.0, 2.0**12):
        env = gym.make(
            "okbc/PuddleWorld-v0", max_episode_steps=200, reward_scale=scale, reward_shift=2 * scale
        )
        agent = SarsaLambda(env, OptimisticClustering(), prior_value=100.0, seed=8)
        steps.append(agent.learn(6)["steps"])
    assert not np.array_equal(steps[0], steps[1])


def test_on_cartpole_v1_q_zero_learns_nothing_and_the_running_prior_learns_it():
    """Gymnasium's CartPole-v1 pays +1 a step: Q = 0 makes an untried action look worse than a
    tried one, so the first one tried is kept (about 9 steps an episode)."""
    last = {}
    for prior in (0.0, "max_return"):
        env = gym.make("okbc/CartPole-v1")
        basis = OptimisticClustering(state_bounds=okbc.envs.CartPole.state_bounds)
        agent = SarsaLambda(env, basis, prior_value=prior, seed=1)
        last[prior] = agent.learn(60)["steps"][-10:].mean()
    assert last[0.0] < 15
    assert last["max_return"] > 150


@pytest.mark.parametrize(
    ("value", "gamma", "message"),
    [
        ("max_return", 0.99, r"prior_value='max_return' takes gamma=1"),
        ("max_reward", 1.0, r"prior_value='max_reward' takes gamma < 1"),
        ("largest", 1.0, r"must be a number, 'max_return' or 'max_reward', got 'largest'"),
        (float("nan"), 1.0, "prior_value"),
        (float("inf"), 1.0, "prior_value"),
    ],
)
def test_bad_priors_are_refused(value, gamma, message):
    with pytest.raises((TypeError, ValueError), match=message):
        SarsaLambda(puddles(), Fourier(), gamma=gamma, prior_value=value)


@pytest.mark.parametrize(("prior", "gamma"), [("max_return", 1.0), ("max_reward", 0.99)])
def test_the_running_prior_is_saved_and_learning_goes_on_as_if_never_saved(tmp_path, prior, gamma):
    kwargs = {"prior_value": prior, "gamma": gamma, "seed": 3}
    straight = SarsaLambda(puddles(), OptimisticClustering(), **kwargs)
    straight.learn(6)
    halves = SarsaLambda(puddles(), OptimisticClustering(), **kwargs)
    halves.learn(3)
    path = halves.save(tmp_path / "agent")
    loaded = load(path, env=halves.env)
    assert loaded.current_prior == halves.current_prior > 0
    loaded.learn(3)
    assert loaded.current_prior == straight.current_prior
    np.testing.assert_array_equal(loaded.w, straight.w)


def _rewrite_meta(path, change):
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    meta = json.loads(str(np.load(io.BytesIO(members["meta.npy"]))))
    change(meta)
    buffer = io.BytesIO()
    np.save(buffer, np.array(json.dumps(meta)))
    members["meta.npy"] = buffer.getvalue()
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


@pytest.mark.parametrize(
    ("prior", "value", "message"),
    [
        ("max_return", "NaN", "current_prior must be a finite number"),
        ("max_return", "1e999", "current_prior must be a finite number"),
        ("max_return", "high", "current_prior must be a finite number"),
        ("max_return", -3.5, r"current_prior=-3.5 is below 0; a running prior"),
        ("max_reward", -1, r"current_prior=-1 is below 0; a running prior"),
        (-2.0, 5.0, r"current_prior=5.0 differs from the fixed prior_value=-2.0"),
    ],
)
def test_a_crafted_current_prior_is_refused(tmp_path, prior, value, message):
    gamma = 0.99 if prior == "max_reward" else 1.0  # R-max's bound needs a discount
    agent = SarsaLambda(puddles(), OptimisticClustering(), prior_value=prior, gamma=gamma, seed=3)
    agent.learn(1)
    path = agent.save(tmp_path / "agent")

    def change(meta):
        meta["current_prior"] = float(value) if value in ("NaN", "1e999") else value

    _rewrite_meta(path, change)
    with pytest.raises(AgentFileError, match=message):
        load(path)


def test_a_file_from_before_priors_loads_with_prior_zero(tmp_path):
    agent = SarsaLambda(puddles(), OptimisticClustering(), seed=3)
    agent.learn(1)
    path = agent.save(tmp_path / "agent")

    def change(meta):
        del meta["current_prior"]
        del meta["params"]["prior_value"]

    _rewrite_meta(path, change)
    assert load(path).current_prior == 0.0
