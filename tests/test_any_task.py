"""The any-task suite: its tasks scored by return with stated worst returns, make_agent and its
ablations against tuned references on fixed ends, and its report."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from okbc import cli
from okbc.experiments import benchmark as bench
from okbc.experiments.benchmark import any_task
from okbc.experiments.benchmark.protocol import (
    DEVELOPED,
    Method,
    Protocol,
    Suite,
    Task,
    experiment,
)
from okbc.experiments.config import Experiment
from okbc.experiments.results import Results
from okbc.experiments.statistics import decimals_for, interval_text

TINY = Protocol("test", tuning_runs=2, report_runs=3, max_episodes=None)
TASKS = (
    Task("puddles", "puddle_world", "okbc", 3, {"time_limit": 150}, "tiny Puddle World",
         score="return", failure_return=-150 * 81.0),
    Task("cartpole_half", "cartpole", "gymnasium", 3, {"reward_shift": -0.5},
         "tiny CartPole-v1, +0.5", {"tile_coding": {"memory_size": 512}}, score="return",
         failure_return=0.0),
)  # fmt: skip
METHODS = (
    Method("fourier", "fourier", "sarsa_lambda", "Fourier", {"order": 1}, {"alpha": [0.005, 0.05]}),
    Method("tiles", "tile_coding", "sarsa_lambda", "tiles", {"memory_size": 512},
           {"alpha": [0.1, 0.5]}),
    any_task.MAKE_AGENT,
    any_task.ABLATION_METHODS[0],
)  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("any")
    suite = Suite(TINY, TASKS, METHODS, check=None, random_policy=bench.RANDOM_POLICY)
    bench.benchmark(
        out / "runs", out / "report", workers=1, stream=None, suite=suite,
        writer=any_task.write_report,
    )  # fmt: skip
    return suite, out


def test_the_report_normalises_make_agent_between_random_and_the_best_reference(tiny):
    _, out = tiny
    data = json.loads((out / "report" / "ANY_TASK.json").read_text())
    text = (out / "report" / "ANY_TASK.md").read_text()
    for task in TASKS:
        numbers = data["tasks"][task.key]
        means = {}
        for m in (*METHODS, bench.RANDOM_POLICY):
            setting = numbers["references"][m.key]["chosen"] if m.tuned else {}
            exp = experiment(task, m, setting, TINY.report_runs, bench.REPORT_SEED, TINY)
            result = bench.results_of(exp, out / "runs", task)
            assert result.score == "return"
            np.testing.assert_array_equal(
                result.per_run_mean(), result.records["return"].mean(axis=1)
            )
            means[m.key] = float(np.mean(result.per_run_mean()))
        ends = numbers["ends"]
        assert ends["random"] == pytest.approx(means["random_policy"])
        assert ends["best"] == pytest.approx(max(means["fourier"], means["tiles"]))
        agent = numbers["agents"]["make_agent"]
        span = ends["best"] - ends["random"]
        assert agent["normalised"] == pytest.approx((means["make_agent"] - ends["random"]) / span)
        low, high = agent["normalised_ci"]
        assert low <= agent["normalised"] <= high
        assert set(numbers["agents"]) == {"make_agent", any_task.ABLATION_METHODS[0].key}
        assert task.title in text
        # The row as read: the score to two decimals (a goal of 0.9: a 0.86 printed as "1"
        # hid a miss), the return to three significant digits (Cart-Pole's -1 to 0).
        row = next(line for line in text.splitlines() if line.startswith(f"| {task.title} |"))
        score = f"{agent['normalised']:.2f} [{low:.2f}, {high:.2f}]"
        digits = decimals_for(agent["mean"], *agent["ci"])
        assert row.split(" | ")[1:3] == [interval_text(agent["mean"], agent["ci"], digits), score]
    scores = [data["tasks"][t.key]["agents"]["make_agent"]["normalised"] for t in TASKS]
    assert data["met"] == [t.key for t, s in zip(TASKS, scores, strict=True) if s >= any_task.GOAL]
    assert f"on {len(data['met'])} of 2 tasks" in text
    assert all(data["tasks"][t.key]["ends"]["ahead"] for t in TASKS)  # both have a scale
    assert "across the 2 tasks with a scale its IQM normalised score is" in text
    for task, score in zip(TASKS, scores, strict=True):  # each miss named with its shortfall
        missed = f"{task.title} {score:.2f} ["
        assert (missed in text) == (score < any_task.GOAL)
        if score < any_task.GOAL:
            assert f"{any_task.GOAL - score:.2f} short" in text
    assert "This is the short check" in text  # not the full protocol
    # make_agent's development runs are stated, as the benchmark states every method's
    assert f"counted as the benchmark counts it: {DEVELOPED['make_agent']} of" in text


def test_a_diverged_run_counts_as_the_tasks_worst_return():
    exp = Experiment(task="pendulum", basis="fourier", episodes=3, runs=2)
    records = {"return": np.array([[-5.0, -6.0, -7.0], [-4.0, np.nan, np.nan]])}
    records["steps"] = np.array([[200.0, 200, 200], [200, np.nan, np.nan]])
    result = Results(exp, records, None, {}, "return", -3000.0)
    np.testing.assert_array_equal(result.per_run_mean(), [-6.0, (-4.0 - 6000.0) / 3])


def test_a_task_scored_by_return_must_state_its_worst_and_only_it():
    with pytest.raises(ValueError, match="failure_return"):
        Task("x", "pendulum", "okbc", 3, {}, "x", score="return")
    with pytest.raises(ValueError, match="failure_return"):
        Task("x", "mountain_car", "rlglue", 3, {}, "x", failure_return=-1.0)
    with pytest.raises(ValueError, match="score must be"):
        Task("x", "mountain_car", "rlglue", 3, {}, "x", score="auc")


@pytest.mark.parametrize("task", any_task.TASKS, ids=lambda t: t.key)
def test_every_suite_tasks_worst_return_bounds_what_a_random_policy_gets(task):
    exp = experiment(task, any_task.MAKE_AGENT, {}, 1, 0, any_task.ANY_TASK_FULL)
    env = exp.build(0).env
    env.action_space.seed(0)
    for episode in range(3):
        env.reset(seed=episode)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        assert total >= task.failure_return
    assert task.higher_is_better


def test_every_suite_method_builds_on_every_task_it_runs_on():
    suite = any_task.suite(full=True)
    assert suite.budget == 10 and len(suite.tasks) == 13
    assert {m.key for m in suite.methods if not m.tuned} == {
        "make_agent",
        *(m.key for m in any_task.ABLATION_METHODS),
    }
    for task, m in suite.pairs():
        setting = suite.protocol.grid(m)[0]
        experiment(task, m, setting, 1, 0, suite.protocol)  # built and checked when made


def test_okbc_benchmark_suite_any_task_runs_the_suite_with_its_report(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(bench, "benchmark", lambda *a: calls.append(a))
    assert cli.main(["benchmark", "--suite", "any-task", "--out", str(tmp_path)]) == 0
    ((out, _, full, *_, suite, writer),) = calls
    assert out == tmp_path and not full and writer is any_task.write_report
    assert suite.tasks == any_task.TASKS and suite.protocol == any_task.ANY_TASK_SHORT


def test_an_ablation_is_make_agent_less_one_ingredient():
    cartpole = next(t for t in any_task.TASKS if t.key == "cartpole_v1")
    navigation = next(t for t in any_task.TASKS if t.key == "navigation_6d")
    agents = {}
    for m in (any_task.MAKE_AGENT, *any_task.ABLATION_METHODS):
        task = navigation if m.settings.get("ablation") == "budget" else cartpole
        agents[m.settings.get("ablation")] = experiment(
            task, m, {}, 1, 0, any_task.ANY_TASK_FULL
        ).build(0)
    full = agents[None]
    assert agents["optimism"].prior_value == 0.0 and full.prior_value == "max_reward"
    assert agents["horizon"].prior_value == "max_return" and agents["horizon"].gamma == 1.0
    assert full.gamma == agents["optimism"].gamma == 1 - 1 / 500
    assert agents["normalised_step"].alpha_bound and not full.alpha_bound
    assert agents["greedy"].epsilon == 0.1 and full.epsilon == 0.0
    table = gym.make("okbc/CartPole-v1").unwrapped.state_bounds
    assert agents["units"].basis.state_bounds.tolist() == table
    assert full.basis.state_bounds.tolist() != table
    assert agents["budget"].basis.get_params()["width"] == 0.05
    with pytest.raises(ValueError, match="ablation must be one of"):
        Experiment(task="pendulum", basis="auto", settings={"ablation": "all"})


def test_the_shifted_pendulum_is_the_pendulum_with_every_reward_positive():
    """A shift, not a scaling: the same transitions as the pendulum's, each reward 17 more,
    every one above 0 (so Q = 0 is pessimistic everywhere)."""
    tasks = {t.key: t for t in any_task.TASKS}
    rewards = {}
    for key in ("pendulum", "pendulum_plus_17"):
        env = experiment(tasks[key], any_task.MAKE_AGENT, {}, 1, 0, any_task.ANY_TASK_FULL)
        env = env.build(0).env
        env.reset(seed=3)
        actions = np.random.default_rng(3).integers(0, env.action_space.n, 200)
        rewards[key] = np.array([env.step(a)[1] for a in actions])
    assert np.allclose(rewards["pendulum_plus_17"], rewards["pendulum"] + any_task.PENDULUM_SHIFT)
    assert rewards["pendulum_plus_17"].min() > 0 > rewards["pendulum"].max()


def agent(score, low, high, ahead=True):
    """A task's numbers as task_numbers writes them, make_agent's only."""
    return {
        "agents": {"make_agent": {"normalised": score, "normalised_ci": [low, high]}},
        "ends": {"ahead": ahead},
    }


def test_the_result_names_every_miss_worst_first_with_its_shortfall():

    suite = Suite(TINY, TASKS, METHODS, check=None, random_policy=bench.RANDOM_POLICY)
    numbers = {"puddles": agent(0.86, 0.8, 0.9), "cartpole_half": agent(0.42, 0.3, 0.5)}
    text = any_task._misses_text(suite, numbers, met=[])
    assert text == (
        " Misses: tiny CartPole-v1, +0.5 0.42 [0.30, 0.50], 0.48 short;"
        " tiny Puddle World 0.86 [0.80, 0.90], 0.04 short."
    )
    assert any_task._misses_text(suite, numbers, met=["puddles", "cartpole_half"]) == ""


def test_a_task_no_tuned_method_beats_random_on_is_named_and_never_met():
    """With the best reference no better than random, 1 lies on random's wrong side: a score
    there means nothing, so the task is named apart and not counted as met, even above 0.9."""
    suite = Suite(TINY, TASKS, METHODS, check=None, random_policy=bench.RANDOM_POLICY)
    numbers = {"puddles": agent(0.95, 0.9, 1.0), "cartpole_half": agent(1.2, 1.1, 1.3, False)}
    score, met = any_task.scaled_scores(suite, numbers)
    assert score == {"puddles": 0.95} and met == ["puddles"]
    text = any_task._misses_text(suite, numbers, met)
    assert text == (
        " No score is defined on tiny CartPole-v1, +0.5: no tuned reference does better than "
        "the random policy there, so the goal is not met."
    )


def test_with_no_task_scaled_the_result_says_so_and_gives_no_score():
    suite = Suite(TINY, TASKS, METHODS, check=None, random_policy=bench.RANDOM_POLICY)
    numbers = {
        "puddles": agent(0.95, 0.9, 1.0, False),
        "cartpole_half": agent(1.2, 1.1, 1.3, False),
    }
    score, met = any_task.scaled_scores(suite, numbers)
    text = any_task._result_text(suite, numbers, score, met)
    assert text.startswith(
        "**Result.** make_agent reaches the goal of 0.9 (its mean normalised score) on 0 of 2 "
        "tasks; no task has a scale. No score is defined on tiny Puddle World, tiny CartPole-v1"
    )
