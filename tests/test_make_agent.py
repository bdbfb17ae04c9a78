"""okbc.make_agent: one agent, no setting; its units of length from the task; its runs through
experiments and ``okbc run --env``."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import navigation
import okbc
from okbc import cli
from okbc.agents import SarsaLambda
from okbc.agents.recommended import (
    ABSURD_SPAN,
    BUDGET_DIMS,
    PROBE_STEPS,
    WIDTH,
    ablated,
    horizon,
    probe_states,
    state_bounds,
    width_for,
)
from okbc.bases import OptimisticClustering
from okbc.experiments.config import Experiment


class Counting(gym.Wrapper):
    """Counts the steps taken on the env it wraps."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        return self.env.step(action)


class Drift(gym.Env):
    """A 1-d walk with a declared space of ``high``: states stay within about +-45."""

    def __init__(self, high=np.inf):
        self.observation_space = spaces.Box(-high, high, (1,), dtype=np.float64)
        self.action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = np.zeros(1), 0
        return self.x.copy(), {}

    def step(self, action):
        self.x = self.x + (1.0 if action else -1.0)
        self.t += 1
        return self.x.copy(), -1.0, bool(abs(self.x[0]) >= 10), self.t >= 100, {}


def test_it_is_optimistic_clustering_with_sarsa_and_the_running_prior_and_nothing_else():
    agent = okbc.make_agent("okbc/MountainCar-RLGlue-v0", seed=0)
    assert isinstance(agent, SarsaLambda) and isinstance(agent.basis, OptimisticClustering)
    # the discount from the horizon, its 10,000-step cap, and R-max's prior
    assert agent.prior_value == "max_reward" and agent.gamma == 1 - 1 / 10_000
    assert agent.epsilon == 0.0
    assert agent.normalize_alpha and agent.alpha == OptimisticClustering.default_alpha
    assert agent.basis.state_bounds is None  # Mountain Car's bounds are the space's own
    with pytest.raises(TypeError, match="needs an environment"):
        okbc.make_agent(None)


@pytest.mark.parametrize(
    ("make", "steps"),
    [
        (lambda: gym.make("CartPole-v1"), 500),  # its registered time limit
        (lambda: gym.make("okbc/MountainCar-v0", max_episode_steps=5000), 5000),
        (lambda: gym.make("okbc/Acrobot-RLGlue-v0", max_steps=300), 300),  # its own step cap
        (lambda: Drift(), None),  # no spec, no cap: no horizon known
    ],
)
def test_the_discount_comes_from_the_horizon_and_without_one_gamma_is_1(make, steps):
    env = make()
    assert horizon(env) == steps
    agent = okbc.make_agent(env, seed=0)
    if steps is None:
        assert agent.gamma == 1.0 and agent.prior_value == "max_return"
    else:
        assert agent.gamma == 1.0 - 1.0 / steps and agent.prior_value == "max_reward"
    ablated_agent = ablated(make(), 0, "horizon")
    assert ablated_agent.gamma == 1.0 and ablated_agent.prior_value == "max_return"


def test_unbounded_dimensions_are_scaled_by_the_states_a_random_policy_reaches():
    env = gym.make("CartPole-v1")  # velocities unbounded
    bounds = np.array(state_bounds(env, seed=3))
    assert env.unwrapped.state is None  # a copy made from its id was probed, not the user's env
    space = env.observation_space
    np.testing.assert_array_equal(bounds[[0, 2]], np.c_[space.low, space.high][[0, 2]])
    seen = probe_states(env, seed=3)
    assert seen.shape[1] == 4 and seen.shape[0] > PROBE_STEPS  # and a state per reset
    for d in (1, 3):
        spread = seen[:, d].max() - seen[:, d].min()
        assert bounds[d, 0] == pytest.approx(seen[:, d].min() - spread / 2)
        assert bounds[d, 1] == pytest.approx(seen[:, d].max() + spread / 2)
        assert 0.5 < spread < 10  # random pushes: velocities of a few units
    np.testing.assert_array_equal(bounds, state_bounds(env, seed=3))  # the seed decides


def test_an_env_without_an_id_or_with_a_wrapper_that_cannot_be_remade_is_probed_itself():
    wrapped = Counting(gym.make("CartPole-v1"))
    state_bounds(wrapped, seed=0)
    assert wrapped.steps == PROBE_STEPS
    env = Counting(Drift())
    bounds = state_bounds(env, seed=0)
    assert env.steps == PROBE_STEPS
    seen = probe_states(Drift(), seed=0)
    spread = seen.max() - seen.min()
    assert bounds == [[seen.min() - spread / 2, seen.max() + spread / 2]]


@pytest.mark.parametrize("high", [1e30, 1e6])
def test_a_declared_span_far_wider_than_the_states_is_replaced(high):
    bounds = state_bounds(Drift(high), seed=0)
    assert bounds is not None and abs(bounds[0][0]) < 50  # the walk's range, not 1e6
    assert state_bounds(Drift(8.0), seed=0) is None  # a span the states fill is kept
    seen = probe_states(Drift(), seed=0)
    kept = (seen.max() - seen.min()) * ABSURD_SPAN / 2.01  # just within the rule's factor
    assert state_bounds(Drift(kept), seed=0) is None


def test_width_keeps_the_cells_of_the_unit_cube_at_a_budget_beyond_four_dimensions():
    for d in range(1, BUDGET_DIMS + 1):
        assert width_for(d) == WIDTH
    for d in (5, 6, 8, 12):
        assert (1 / width_for(d)) ** d == pytest.approx((1 / WIDTH) ** BUDGET_DIMS)
        assert width_for(d) > width_for(d - 1)


def test_the_same_seed_gives_the_same_agent_and_numbers():
    runs = [okbc.make_agent(gym.make("CartPole-v1"), seed=11).learn(5) for _ in range(2)]
    for key in ("steps", "return", "basis_size"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key])


def test_it_learns_gymnasiums_own_cartpole_and_a_navigation_it_never_saw():
    cartpole = okbc.make_agent(gym.make("CartPole-v1"), seed=0)  # generic path, no bounds given
    assert not cartpole.uses_compiled_path
    steps = cartpole.learn(60)["steps"]
    assert steps[-10:].mean() > 150 and steps[:2].mean() < 60  # learned, not given
    navigation_agent = okbc.make_agent(navigation.make(), seed=0)
    steps = navigation_agent.learn(40)["steps"]
    assert steps[-10:].mean() < 60 < steps[:5].mean()


def test_an_experiment_with_basis_auto_runs_make_agent():
    exp = Experiment(task="cartpole", variant="gymnasium", basis="auto", episodes=2, runs=1)
    agent = exp.build(0)
    expected = okbc.make_agent(gym.make("okbc/CartPole-v1"), seed=exp.run_seed(0))
    assert agent.get_params() == expected.get_params()
    assert agent.basis.get_params() == expected.basis.get_params()
    resolved = exp.resolved_settings()
    assert resolved["learner"]["prior_value"] == "max_reward"
    assert resolved["learner"]["gamma"] == 1 - 1 / 500  # CartPole-v1's time limit
    assert resolved["basis"]["state_bounds"] is not None  # from the probe, not the task's table
    assert resolved["basis"]["state_bounds"] != okbc.envs.CartPole.state_bounds
    with pytest.raises(ValueError, match="unknown setting 'alpha'"):
        Experiment(task="cartpole", basis="auto", settings={"alpha": 0.1})
    with pytest.raises(ValueError, match=r"basis='auto' is okbc\.make_agent's agent"):
        Experiment(task="cartpole", basis="auto", learner="online_lspi")


def test_an_experiment_on_another_packages_id_and_its_refusals():
    exp = Experiment(task="CartPole-v1", basis="auto", episodes=2, runs=1)
    assert exp.variant == "" and exp.name == "CartPole-v1-auto"
    assert not exp.build(0).uses_compiled_path
    with pytest.raises(ValueError, match="registered Gymnasium id, got 'NoSuchTask-v0'"):
        Experiment(task="NoSuchTask-v0", basis="auto")
    with pytest.raises(ValueError, match="is okbc's task 'cartpole': give task='cartpole'"):
        Experiment(task="okbc/CartPole-v1", basis="auto")
    with pytest.raises(ValueError, match="variant must be one of"):
        Experiment(task="CartPole-v1", basis="auto", variant="rlglue")
    assert Experiment(task="pendulum", basis="auto", episodes=1, runs=1).variant == "okbc"
    assert Experiment(task="acrobot", basis="fourier", episodes=1, runs=1).variant == "rlglue"


@pytest.mark.parametrize(
    ("env_id", "compiled"), [("CartPole-v1", False), ("okbc/Pendulum-v0", True)]
)
def test_okbc_run_env_uses_make_agent(tmp_path, capsys, env_id, compiled):
    out = tmp_path / "run"
    code = cli.main(["run", "--env", env_id, "--episodes", "3", "--runs", "1", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "mean return per episode" in printed
    config = json.loads((out / "config.json").read_text())
    assert config["experiment"]["basis"] == "auto"
    task = config["experiment"]["task"]
    assert (task, config["experiment"]["variant"]) == (
        ("pendulum", "okbc") if compiled else ("CartPole-v1", "")
    )
    returns = [
        float(line.split(",")[3]) for line in (out / "episodes.csv").read_text().splitlines()[1:]
    ]
    assert len(returns) == 3 and all(math.isfinite(r) for r in returns)


def test_okbc_run_env_refuses_task_and_variant_beside_it(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--env", "CartPole-v1", "--task", "cartpole"])
    assert "--env names the task" in capsys.readouterr().err


def test_okbc_plot_draws_a_make_agent_folder_on_mountain_car(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--env", "okbc/MountainCar-RLGlue-v0", "--episodes", "2", "--runs", "1"]
    assert cli.main([*args, "--set", "max_steps=300", "--out", str(out)]) == 0
    assert cli.main(["plot", str(out), "--out", str(tmp_path / "figures")]) == 0
    assert (tmp_path / "figures" / "learning_curves.png").stat().st_size > 5_000
    assert "okbc.make_agent" in (tmp_path / "figures" / "learning_curves.svg").read_text()
