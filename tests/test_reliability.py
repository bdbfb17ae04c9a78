"""Reliability, round four: the six classes of failure a hostile user's attack found, each with
the input that found it (memory amplification on load, counters without headroom, settings
that one path accepted and another refused, displays that failed the work, files okbc wrote
and then refused, errors that did not name their file)."""

from __future__ import annotations

import errno
import io
import json
import subprocess
import sys
import tracemalloc
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import okbc  # noqa: F401
from okbc import _io
from okbc.agents import AgentFileError, OnlineLSPI, SarsaLambda
from okbc.agents.base import LinearAgent
from okbc.bases import IFDD, Fourier, KernelClustering, OptimisticClustering, StateClustering
from okbc.cli import main
from okbc.experiments import Experiment
from okbc.experiments.benchmark import run as benchmark_run
from okbc.experiments.config import parse_assignments
from okbc.validation import MAX_COUNT, MAX_SQUARABLE, MIN_SQUARABLE, MemoryLimitError

RUNS = settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def members_of(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {info.filename: archive.read(info) for info in archive.infolist()}


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def rewritten(path, out, meta_changes=None, arrays=None):
    """A copy of the agent file ``path`` with meta fields and arrays (name -> array) replaced."""
    members = members_of(path)
    meta = json.loads(str(np.load(io.BytesIO(members["meta.npy"]))))
    meta.update(meta_changes or {})
    members["meta.npy"] = npy(np.array(json.dumps(meta)))
    for name, array in (arrays or {}).items():
        members[f"{name}.npy"] = npy(array)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return out


def state_bytes(agent: LinearAgent) -> int:
    """Bytes of every array the loaded agent holds: its basis's state, weights, step scales and
    the learner's arrays (the feature buffers beside them are scratch of the same order)."""
    arrays = [*agent.basis.state, agent.w, agent.scale, *agent.arrays.values(), *agent._phi]
    return sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))


def peak_of_load(cls, path) -> tuple[LinearAgent, int]:
    tracemalloc.start()
    try:
        agent = cls.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return agent, peak


# -- 1. memory amplification -------------------------------------------------------------------


@pytest.fixture(scope="module")
def lspi_file(tmp_path_factory):
    # Fourier O(20) in 2-d: 441 features per action, 1,323 in all (a 14 MB inverse);
    # max_features at the limit, as in the attack.
    env = gym.make("okbc/MountainCar-v0")
    agent = OnlineLSPI(env, Fourier(order=20), max_features=1 << 14, seed=0)
    agent.learn(episodes=1, max_episode_steps=30)
    return agent.save(tmp_path_factory.mktemp("lspi") / "agent.npz")


def test_loading_online_lspi_allocates_its_inverse_once(lspi_file):
    # Before: the layout's probes, _allocate() and new_arrays() each built another
    # np.eye(capacity): 4 inverses at the peak (6.3 GB for the attack's 16,384 features).
    agent, peak = peak_of_load(OnlineLSPI, lspi_file)
    assert agent.arrays["inverse"].shape == (1323, 1323)  # 441 features x 3 actions
    assert peak <= 1.3 * state_bytes(agent), (peak, state_bytes(agent))


def test_loading_ifdd_holds_its_table_once(tmp_path):
    # The attack's shape: a hashed table (2**19 slots) whose file pads it to 2**18 entries.
    # Before: the layout's probes padded it twice more and every padded array was held at
    # once beside the table (3.0 GB for a 1.4 MB file at max_conjunction_table=2**24).
    env = gym.make("okbc/MountainCar-v0")
    agent = SarsaLambda(env, IFDD(bins=1024, max_conjunction_table=1 << 18), seed=0)
    agent.learn(episodes=1, max_episode_steps=50)
    loaded, peak = peak_of_load(SarsaLambda, agent.save(tmp_path / "agent.npz"))
    assert peak <= 1.3 * state_bytes(loaded), (peak, state_bytes(loaded))  # measured 1.14
    np.testing.assert_array_equal(loaded.basis.arrays()["conjunctions"],
                                  agent.basis.arrays()["conjunctions"])  # fmt: skip


def test_loading_a_growing_basis_holds_at_most_two_of_its_states(tmp_path):
    # What remains beside the restored state: the basis bound at its initial capacity (its
    # settings' layout is probed from it, and its doubled form) until the file's arrays
    # replace it. Measured 1.93.
    env = gym.make("okbc/MountainCar-v0")
    agent = SarsaLambda(env, KernelClustering(initial_capacity=1 << 15), seed=0)
    agent.learn(episodes=1, max_episode_steps=50)
    loaded, peak = peak_of_load(SarsaLambda, agent.save(tmp_path / "agent.npz"))
    assert peak <= 2.0 * state_bytes(loaded), (peak, state_bytes(loaded))


def test_a_file_whose_arrays_would_not_fit_is_refused_before_any_is_inflated(
    lspi_file, monkeypatch
):
    read = []
    original = np.lib.format.read_array
    monkeypatch.setattr(
        np.lib.format, "read_array", lambda *a, **k: read.append(1) or original(*a, **k)
    )
    monkeypatch.setattr(_io, "available_memory", lambda: 1 << 20)  # 1 MiB left
    with pytest.raises(AgentFileError, match=r"its arrays would take 0.01 GiB, more than the "
                       r"0.00 GiB of memory available"):  # fmt: skip
        OnlineLSPI.load(lspi_file)
    assert len(read) == 1  # meta alone


def test_settings_whose_state_would_not_fit_are_refused_before_allocating(monkeypatch):
    monkeypatch.setattr(_io, "available_memory", lambda: 1 << 30)
    basis = IFDD(bins=1 << 16, max_conjunction_table=1 << 24)  # a 1.9 GB table
    with pytest.raises(MemoryLimitError, match=r"IFDD's table of 33,554,432 slots would take "
                       r"1.75 GiB, more than the 1.00 GiB"):  # fmt: skip
        basis.bind(spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64), 3)
    with pytest.raises(MemoryLimitError, match=r"online LSPI's inverse at 15,987 features would "
                       r"take 1.90 GiB"):  # fmt: skip
        OnlineLSPI(gym.make("okbc/MountainCar-v0"), Fourier(order=72), max_features=1 << 14)


# -- 2 and 5. counters with headroom; what okbc saves, okbc loads ------------------------------


@pytest.mark.parametrize("transitions", [-1, MAX_COUNT + 1, 2**63 - 5])
def test_a_counter_without_headroom_is_refused_on_load(lspi_file, tmp_path, transitions):
    # Before: 2**63 - 5 loaded, and learn() raised numba's bare OverflowError.
    out = rewritten(
        lspi_file, tmp_path / "x.npz", arrays={"learner.transitions": np.array([transitions])}
    )
    with pytest.raises(AgentFileError, match=r"transitions holds .*count must be in \[0, 2\*\*53"):
        OnlineLSPI.load(out)


def test_a_counter_at_the_limit_loads_and_learns(lspi_file, tmp_path):
    out = rewritten(
        lspi_file, tmp_path / "x.npz", arrays={"learner.transitions": np.array([MAX_COUNT])}
    )
    agent = OnlineLSPI.load(out, env=gym.make("okbc/MountainCar-v0"))
    agent.learn(episodes=1, max_episode_steps=5)  # epsilon * decay ** 2**53: 0, not an error


@pytest.mark.parametrize("done", [MAX_COUNT + 1, 2**63 - 1])
def test_episodes_done_beyond_the_limit_is_refused(lspi_file, tmp_path, done):
    out = rewritten(lspi_file, tmp_path / "x.npz", {"episodes_done": done})
    with pytest.raises(AgentFileError, match=r"'episodes_done' must be in \[0, 9007199254740992\]"):
        OnlineLSPI.load(out)


def test_whatever_okbc_saves_at_the_limit_it_loads(tmp_path):
    # Before: episodes_done = 2**63 - 1 was accepted, learning saved 2**63 + 1 (refused on
    # load) and the record's episode column became float64.
    env = gym.make("okbc/MountainCar-v0")
    agent = SarsaLambda(env, Fourier(order=1), seed=0)
    path = rewritten(agent.save(tmp_path / "a.npz"), tmp_path / "b.npz",
                     {"episodes_done": MAX_COUNT - 1})  # fmt: skip
    agent = SarsaLambda.load(path, env=env)
    records = agent.learn(episodes=1, max_episode_steps=5)
    assert records["episode"].dtype == np.int64 and records["episode"][0] == MAX_COUNT - 1
    assert SarsaLambda.load(agent.save(tmp_path / "c.npz")).episodes_done == MAX_COUNT
    with pytest.raises(ValueError, match=r"1 more would pass okbc's limit on every saved count"):
        agent.learn(episodes=1)


# -- 3. one range per setting, on every path ---------------------------------------------------


def lspi_experiment(**settings) -> Experiment:
    return Experiment(task="mountain_car", basis="fourier", learner="online_lspi",
                      episodes=1, settings=settings)  # fmt: skip


@pytest.mark.parametrize("value", [1e-320, 5e-309, 1e-200, 1e200, 0.0, -1.0])
def test_regularization_has_one_range_on_every_path(lspi_file, tmp_path, value):
    allowed = r"regularization must be in \[2.98334e-154, 6.7039e\+153\]"
    with pytest.raises(ValueError, match=allowed):
        OnlineLSPI(None, Fourier(), regularization=value)
    with pytest.raises(ValueError, match=r"regularization must be in"):
        lspi_experiment(**parse_assignments([f"regularization={value!r}"]))
    params = json.loads(str(np.load(lspi_file)["meta"]))["params"]
    out = rewritten(lspi_file, tmp_path / "x.npz", {"params": {**params, "regularization": value}})
    with pytest.raises(AgentFileError, match=r"regularization must be in"):
        OnlineLSPI.load(out)


def test_regularization_at_its_ends_learns_without_overflow():
    env = gym.make("okbc/MountainCar-v0")
    for value in (MIN_SQUARABLE, MAX_SQUARABLE):
        agent = OnlineLSPI(env, Fourier(order=1), regularization=value, seed=0)
        with np.errstate(all="raise"):  # no overflow warning either
            agent.learn(episodes=1, max_episode_steps=30)


def zero_span_env(span: float) -> gym.Env:
    class Flat(gym.Env):
        observation_space = spaces.Box(np.zeros(2), np.array([1.0, span]), dtype=np.float64)
        action_space = spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(2), {}

        def step(self, action):
            return np.zeros(2), -1.0, False, False, {}

    return Flat()


@pytest.mark.parametrize("span", [0.0, 5e-324, 1e-310])
def test_an_observation_space_with_a_zero_or_denormal_span_is_refused_naming_it(span):
    # Before: accepted on the generic path, then a DivergenceError blaming the learner.
    with pytest.raises(ValueError, match=r"observation space cannot scale states in dimension"
                       r"\(s\) \[1\]"):  # fmt: skip
        SarsaLambda(zero_span_env(span), Fourier())


def test_file_bounds_with_a_denormal_span_are_refused(lspi_file, tmp_path):
    out = rewritten(lspi_file, tmp_path / "x.npz", {"lo": [0.0, 0.0], "high": [5e-324, 1.0]})
    with pytest.raises(AgentFileError, match=r"meta lo/high cannot scale states.*dimension\(s\) "
                       r"\[0\]"):  # fmt: skip
        OnlineLSPI.load(out)
    text = rewritten(lspi_file, tmp_path / "y.npz", {"lo": ["0", 0.0], "high": [1.0, 1.0]})
    with pytest.raises(AgentFileError, match=r"meta lo/high .* must be a number"):
        OnlineLSPI.load(text)


@pytest.mark.parametrize("cls", [StateClustering, OptimisticClustering])
@pytest.mark.parametrize("width", ["0.05", ["0.05", 0.1], [True, 0.1], b"0.05"])
def test_a_width_as_text_is_refused_on_every_path(cls, width):
    # Before: stored as text, so a rerun with width=0.05 was "a different experiment".
    with pytest.raises(TypeError, match=r"width must be a number or a list of numbers"):
        cls(width=width)
    if not isinstance(width, bytes):
        with pytest.raises(TypeError, match=r"width must be a number"):
            Experiment(task="mountain_car", basis=cls.name, episodes=1, settings={"width": width})
    with pytest.raises(TypeError, match=r"sigma0 must be a number"):
        KernelClustering(sigma0="0.03")
    with pytest.raises(TypeError, match=r"state_bounds must be a number"):
        Fourier(state_bounds=[("0", "1")])


def test_a_width_as_text_in_a_file_is_an_agent_file_error(tmp_path):
    env = gym.make("okbc/MountainCar-v0")
    path = SarsaLambda(env, StateClustering(), seed=0).save(tmp_path / "a.npz")
    basis = json.loads(str(np.load(path)["meta"]))["basis"]
    basis["params"]["width"] = "0.05"
    with pytest.raises(AgentFileError, match=r"width must be a number"):
        SarsaLambda.load(rewritten(path, tmp_path / "b.npz", {"basis": basis}))


@RUNS
@given(st.floats(allow_nan=True) | st.integers(-(2**70), 2**70) | st.text(max_size=5))
def test_regularization_is_accepted_exactly_in_its_range_on_every_path(
    lspi_file, tmp_path_factory, value
):
    """The constructor, --set (an Experiment's settings) and a file's meta agree, value by
    value: accepted where the range holds, refused with okbc's error elsewhere."""
    in_range = isinstance(value, int | float) and MIN_SQUARABLE <= value <= MAX_SQUARABLE
    params = json.loads(str(np.load(lspi_file)["meta"]))["params"]
    out = tmp_path_factory.mktemp("crafted") / "x.npz"
    rewritten(lspi_file, out, {"params": {**params, "regularization": value}})
    paths = (
        lambda: OnlineLSPI(None, Fourier(), regularization=value),
        lambda: lspi_experiment(regularization=value),
        lambda: OnlineLSPI.load(out),
    )
    for build in paths:
        if in_range:
            build()
        else:
            with pytest.raises((TypeError, ValueError)):
                build()


@RUNS
@given(st.sampled_from(["learner.transitions", "episodes_done"]), st.integers(-(2**64), 2**64))
def test_a_saved_counter_loads_exactly_in_its_range(lspi_file, tmp_path_factory, field, value):
    out = tmp_path_factory.mktemp("crafted") / "x.npz"
    if field == "episodes_done":
        rewritten(lspi_file, out, {field: value})
    elif -(2**63) <= value < 2**63:
        rewritten(lspi_file, out, arrays={field: np.array([value], dtype=np.int64)})
    else:
        return  # no int64 holds it: not a file okbc could be given
    if 0 <= value <= MAX_COUNT:
        OnlineLSPI.load(out)
    else:
        with pytest.raises(AgentFileError, match=r"2\*\*53|9007199254740992"):
            OnlineLSPI.load(out)


# -- 4. displays never fail the work -----------------------------------------------------------


class Broken(io.StringIO):
    def __init__(self, error: type[Exception]) -> None:
        super().__init__()
        self.error, self.writes = error, 0

    def write(self, text):
        self.writes += 1
        raise self.error(errno.ENOSPC, "No space left on device")

    def flush(self):
        raise self.error(errno.ENOSPC, "No space left on device")

    def isatty(self):
        return True


@pytest.mark.parametrize("stderr", [Broken(OSError), None, "closed"])
def test_a_progress_bar_that_cannot_be_written_does_not_stop_learning(monkeypatch, stderr):
    if stderr == "closed":
        stderr = io.StringIO()
        stderr.close()
    monkeypatch.setattr(sys, "stderr", stderr)
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(order=1), seed=0)
    assert len(agent.learn(episodes=3, max_episode_steps=20, progress_bar=True)["steps"]) == 3


def test_a_progress_display_drops_itself_after_its_first_failure():
    from okbc.experiments.progress import Progress

    stream = Broken(OSError)
    with Progress("x", 2, 10, stream, log_every=0.0) as progress:
        for _ in range(5):
            progress.update(episodes=2, steps=10)
    assert stream.writes == 1


def test_a_dropped_display_stays_dropped_for_every_line_through_it():
    # The CLI hands one display to the progress bar and to every line it says: the first
    # failed write drops it for all of them (before, each line wrapped it anew and tried again).
    from okbc._io import DisplayStream
    from okbc.experiments.progress import Progress, say

    stream = Broken(OSError)
    display = DisplayStream(stream)
    say(display, "first")
    with Progress("x", 2, 10, display, done_runs=1, log_every=0.0) as progress:
        progress.update(episodes=2, steps=10)
    say(display, "last")
    assert stream.writes == 1 and display.dropped


def test_okbc_run_with_stderr_on_a_full_device_finishes_its_results(tmp_path):
    out = tmp_path / "run"
    with open("/dev/full", "w") as full:
        done = subprocess.run(
            [sys.executable, "-m", "okbc.cli", "run", "--task", "mountain_car", "--basis",
             "fourier", "--episodes", "2", "--runs", "1", "--set", "max_steps=50", "--out",
             str(out)],
            stderr=full, stdout=subprocess.PIPE, text=True, timeout=600,
        )  # fmt: skip
    assert done.returncode == 0, done.stdout
    assert (out / "episodes.csv").is_file()  # before: exit 2 and no episodes.csv


# -- 6. errors that name the file --------------------------------------------------------------


def test_a_huge_integer_in_a_toml_config_names_the_file(tmp_path, capsys):
    config = tmp_path / "exp.toml"
    config.write_text(f'task = "mountain_car"\nepisodes = {"9" * 5000}\n')
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--config", str(config), "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    assert f"{config} is not valid TOML" in capsys.readouterr().err


def test_a_huge_integer_in_invocations_json_names_the_file(tmp_path):
    (tmp_path / "invocations.json").write_text(f'[{{"seconds": {"1" * 5000}}}]')
    with pytest.raises(ValueError, match=rf"{tmp_path / 'invocations.json'} is not valid JSON"):
        benchmark_run.read_invocations(tmp_path)


def test_a_write_that_fills_the_disk_names_its_file(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(_io.os, "fsync", full)
    target = tmp_path / "episodes.csv"
    with pytest.raises(OSError, match=r"No space left on device: '.*episodes.csv'"):
        _io.atomic_write_text(target, "x")
    assert not target.exists() and not list(tmp_path.iterdir())  # no temporary left


def test_a_full_disk_says_what_was_kept_and_how_to_resume(monkeypatch, capsys):
    def cmd(args):
        raise OSError(errno.ENOSPC, "No space left on device", "results/x/run-0.csv")

    monkeypatch.setattr("okbc.cli.cmd_run", cmd)
    with pytest.raises(SystemExit):
        main(["run", "--task", "mountain_car"])
    err = capsys.readouterr().err
    assert "No space left on device: 'results/x/run-0.csv'" in err
    assert "finished before the disk filled is kept" in err and "run the same command" in err


def test_an_invocation_ending_on_a_full_disk_keeps_its_time(tmp_path, monkeypatch):
    # Before: its seconds stayed null and BENCHMARK.md called it killed.
    invocations = [{"started": "2026-01-01T00:00:00Z", "revision": "abc", "seconds": None}]
    benchmark_run.write_invocations(tmp_path, invocations)

    def full(*args):
        raise OSError(errno.ENOSPC, "No space left on device", "invocations.json")

    monkeypatch.setattr(benchmark_run, "atomic_write_text", full)
    invocations[0]["seconds"] = 12345.678901234567
    benchmark_run.write_invocations(tmp_path, invocations)
    assert benchmark_run.read_invocations(tmp_path) == invocations
