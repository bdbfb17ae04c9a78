"""The progress display: tqdm's bar on a terminal, plain lines in a log, nothing with --quiet;
a final line with the wall time; sweeps tick while their units run; warnings point at the
caller's line."""

from __future__ import annotations

import io
import warnings

import gymnasium as gym
import numpy as np
import pytest

import okbc  # noqa: F401
from okbc.agents import SarsaLambda
from okbc.bases import RBF, KernelClustering, TileCoding
from okbc.cli import main
from okbc.experiments import Experiment, run_experiment
from okbc.experiments import sweep as sweep_module
from okbc.experiments.progress import Progress
from okbc.experiments.sweep import Sweep, run_sweep


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_gets_tqdm_s_bar_and_a_final_line():
    stream = Terminal()
    with Progress("job", 2, 10, stream) as progress:
        progress.update(episodes=5, steps=100, runs=1)
    text = stream.getvalue()
    assert "job:" in text and "5/10" in text and "runs 1/2" in text  # tqdm's bar
    assert (
        text.rstrip().splitlines()[-1].startswith("job: runs 1/2, episodes 5/10, 100 steps in 0:0")
    )


def test_a_log_gets_plain_lines_that_say_when_the_eta_is_unknown():
    stream = io.StringIO()
    with Progress("job", 4, 100, stream, log_every=0.0) as progress:
        progress.update(episodes=5, steps=50)
        progress.update(episodes=45, steps=50, runs=2)
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert lines[0].endswith("ETA unknown")  # 5 of 100 episodes: too few to go by
    assert "ETA 0:0" in lines[1]
    assert lines[-1].startswith("job: runs 2/4, episodes 50/100, 100 steps in")


def test_quiet_commands_print_their_result_only(tmp_path, capsys):
    args = ["run", "--task", "mountain_car", "--basis", "fourier", "--set", "max_steps=100"]
    main([*args, "--episodes", "2", "--runs", "2", "--out", str(tmp_path / "r"), "--quiet"])
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.startswith("mountain_car-rlglue-fourier: mean steps per episode")


def test_a_sweep_in_a_pool_counts_episodes_while_its_units_run(tmp_path, monkeypatch):
    calls = []

    class Recording(Progress):
        def update(self, episodes=0, steps=0, runs=0):
            calls.append((episodes, runs))
            super().update(episodes, steps, runs)

    monkeypatch.setattr(sweep_module, "Progress", Recording)
    sweep = Sweep(
        base={
            "task": "mountain_car",
            "basis": "fourier",
            "episodes": 20,
            "settings": {"max_steps": 60},
        },
        grid={"alpha": [0.01, 0.02]},
        seeds=1,
    )
    run_sweep(sweep, tmp_path / "s", workers=2, stream=io.StringIO())
    assert sum(e for e, runs in calls if runs == 0) == 40  # every episode, as it ended
    assert [e for e, runs in calls if runs] == [0, 0]  # a finished unit adds no episode again


def test_run_experiment_ends_with_the_wall_time(tmp_path):
    stream = io.StringIO()
    exp = Experiment(
        task="mountain_car", basis="fourier", episodes=2, runs=2, settings={"max_steps": 80}
    )
    run_experiment(exp, tmp_path / "e", workers=1, stream=stream)
    assert "runs 2/2, episodes 4/4" in stream.getvalue().splitlines()[-1]


def test_learn_can_show_a_bar(capsys):
    agent = SarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0", max_steps=100), KernelClustering())
    agent.learn(3, progress_bar=True)
    assert "3/3" in capsys.readouterr().err
    with pytest.raises(TypeError, match="progress_bar must be true or false"):
        agent.learn(1, progress_bar="yes")


def test_the_growth_warning_points_at_the_callers_line():
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=6000)
    agent = SarsaLambda(env, KernelClustering(sigma0=0.0005), seed=0)
    with pytest.warns(RuntimeWarning, match="clusters") as caught:
        agent.learn(episodes=3)
    assert caught[0].filename == __file__  # before: okbc/agents/base.py


class Wide(gym.Env):
    """A 1-d walk on [0, 1] whose Box claims float32's whole range, as unbounded spaces do."""

    observation_space = gym.spaces.Box(-3.4e38, 3.4e38, (1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.5
        return np.array([self.x]), {}

    def step(self, action):
        self.x = min(max(self.x + (0.05 if action else -0.05), 0.0), 1.0)
        return np.array([self.x]), -1.0, self.x >= 1.0, False, {}


def test_a_space_too_wide_to_scale_by_is_warned_of_at_the_callers_line():
    with pytest.warns(RuntimeWarning, match=r"spans \[6.8e\+38\] in dimension\(s\) \[0\]") as w:
        SarsaLambda(Wide(), RBF(n_centers=3), seed=0)
    assert w[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # bounds given: nothing to warn of
        SarsaLambda(Wide(), RBF(n_centers=3, state_bounds=[(0, 1)]), seed=0)


@pytest.mark.parametrize("path", ["compiled", "generic"])
def test_states_outside_the_bounds_are_warned_of_once_naming_the_dimension(path):
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=300)
    narrow = TileCoding(state_bounds=[(-1.2, 0.6), (-0.01, 0.01)])  # velocity reaches 0.07
    agent = SarsaLambda(env, narrow, seed=0, path=path)
    with pytest.warns(
        RuntimeWarning, match=r"dimension\(s\) \[1\] \(bounds \[\(-0.01, 0.01\)\]"
    ) as w:
        agent.learn(3)
    assert len([x for x in w if "left the bounds" in str(x.message)]) == 1
    assert w[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the task's own bounds: never left
        SarsaLambda(gym.make("okbc/MountainCar-RLGlue-v0", max_steps=300), TileCoding()).learn(3)


class AtTheWall(gym.Env):
    """A 1-d task that stays at its lower bound, observed in float32 (as Gymnasium's Mountain
    Car at its wall: -1.2000000477 for -1.2), or ``beyond`` it."""

    observation_space = gym.spaces.Box(-1.2, 0.5, (1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, beyond: float = 0.0):
        self.x = np.array([-1.2 - beyond], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.x.copy(), {}

    def step(self, action):
        self.t += 1
        return self.x.copy(), -1.0, self.t >= 5, False, {}


def test_a_float32_observation_of_a_bound_is_not_outside_it():
    bounds = [(-1.2, 0.5)]  # float64: float32's -1.2 lies 4.8e-8 beyond it
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SarsaLambda(AtTheWall(), RBF(n_centers=3, state_bounds=bounds), seed=0).learn(3)
    agent = SarsaLambda(AtTheWall(beyond=1e-4), RBF(n_centers=3, state_bounds=bounds), seed=0)
    with pytest.warns(RuntimeWarning, match=r"\[0\] \(bounds \[\(-1.2, 0.5\)\]; scaled"):
        agent.learn(3)
