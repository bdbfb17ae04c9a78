"""What a hostile user can hand okbc: each class of input that used to exhaust memory, hang, or
break the next run is a clear error or a correct run (reliability, round three)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import okbc  # noqa: F401
from okbc.agents import AgentFileError, EnvOutputError, SarsaLambda
from okbc.agents.base import MAX_EPISODE_STEPS
from okbc.bases import RBF, Fourier, KernelClustering
from okbc.experiments import Experiment, load_results, run_experiment
from okbc.experiments.config import parse_value
from okbc.experiments.runner import FolderInUseError, checksum_file, hold_folders, run_csv
from okbc.experiments.sweep import Sweep, load_sweep, run_sweep, unit_json

EXP = Experiment(
    task="mountain_car", basis="fourier", episodes=2, runs=2, seed=1, settings={"max_steps": 200}
)


class Hung(BaseException):
    """Raised by :func:`deadline`; no ``except OSError`` or ``except Exception`` swallows it."""


@contextlib.contextmanager
def deadline(seconds: int):
    """Fail, instead of hanging the suite, if the block is still running after ``seconds``."""

    def expire(*_):
        raise Hung(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


# -- resources an input can demand -------------------------------------------------------------


@pytest.fixture
def saved_agent(tmp_path):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=0)
    agent.learn(episodes=1)
    return agent.save(tmp_path / "agent.npz")


def rewritten(path, out, replace=None, add=None):
    """A copy of the zip ``path`` with members replaced or added (name -> bytes), deflated."""
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    members.update(replace or {})
    members.update(add or {})
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return out


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def test_an_agent_file_with_a_member_okbc_never_writes_is_refused_unread(saved_agent, tmp_path):
    # 64 MB of zeros deflate to ~64 kB: before, every member was read in full.
    out = rewritten(saved_agent, tmp_path / "x.npz", add={"junk.npy": npy(np.zeros(8 << 20))})
    with pytest.raises(AgentFileError, match=r"members \['junk'\] are not arrays an agent"):
        SarsaLambda.load(out)


def test_an_array_larger_than_its_settings_allow_is_refused_before_decompressing(
    saved_agent, tmp_path
):
    meta = json.loads(str(np.load(saved_agent)["meta"]))
    meta["n_features"] = 0  # capacity: the initial one, so mu may hold a few hundred floats
    huge = npy(np.zeros((4 << 20, 2)))  # 64 MB, as a crafted (1.5e8, 2) would be 2.4 GB
    out = rewritten(
        saved_agent,
        tmp_path / "x.npz",
        replace={"meta.npy": npy(np.array(json.dumps(meta))), "basis.mu.npy": huge},
    )
    with pytest.raises(AgentFileError, match=r"array 'basis.mu' claims 67,108,992 bytes, more"):
        SarsaLambda.load(out)


@pytest.mark.parametrize("special", ["fifo", "zero", "directory"])
@pytest.mark.parametrize("victim", ["seal", "csv"])
def test_a_special_file_in_place_of_a_run_file_is_redone_never_read(tmp_path, special, victim):
    out = tmp_path / "exp"
    records = run_experiment(EXP, out, workers=1, stream=io.StringIO())
    path = checksum_file(out, 0) if victim == "seal" else run_csv(out, 0)
    path.unlink()
    if special == "fifo":
        os.mkfifo(path)  # open() would wait for a writer for ever
    elif special == "zero":
        path.symlink_to("/dev/zero")  # read() would never end
    else:
        path.mkdir()
    if special == "directory":  # a directory cannot be replaced by a rename: a clear error
        with deadline(60), pytest.raises(OSError):
            run_experiment(EXP, out, workers=1, stream=io.StringIO())
        return
    stream = io.StringIO()
    with deadline(60):
        again = run_experiment(EXP, out, workers=1, stream=stream)
    assert "run 0's files are unfinished or do not match their checksums" in stream.getvalue()
    np.testing.assert_array_equal(again["steps"], records["steps"])
    assert path.is_file() and not path.is_symlink()  # replaced by a regular file


@pytest.mark.parametrize("special", ["fifo", "zero"])
def test_a_special_config_json_is_a_clear_error_not_a_hang(tmp_path, special):
    out = tmp_path / "exp"
    out.mkdir()
    if special == "fifo":
        os.mkfifo(out / "config.json")
    else:
        (out / "config.json").symlink_to("/dev/zero")
    with deadline(60), pytest.raises(ValueError, match="not a regular file"):
        run_experiment(EXP, out, workers=1)
    with deadline(60), pytest.raises(ValueError, match="not a regular file"):
        load_results(out)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"runs": 10**9}, r"runs must be at most 10,000 \(got 1,000,000,000\): split the runs"),
        ({"runs": 2**70}, "runs must be at most 10,000"),
        ({"episodes": 10**7}, "episodes must be at most 100,000"),
        ({"seed": 2**70}, r"seed must be an int >= 0 and < 2\*\*63"),
    ],
    ids=["runs", "runs_2**70", "episodes", "seed_2**70"],
)
def test_sizes_no_machine_can_run_are_refused_before_any_write(tmp_path, fields, message):
    with pytest.raises(ValueError, match=message):
        Experiment(task="mountain_car", basis="fourier", **fields)


def test_a_sweep_too_large_is_refused_before_enumerating_it(tmp_path):
    base = {"task": "mountain_car", "basis": "fourier", "episodes": 2}
    grid = {"alpha": [0.01 + i * 1e-5 for i in range(1000)], "lam": [i / 1000 for i in range(1000)]}
    with deadline(10), pytest.raises(ValueError, match="1,000,000 settings, more than 10,000"):
        Sweep(base=base, grid=grid, seeds=1)  # before: minutes of validation, then O(n^2)
    with pytest.raises(ValueError, match=r"= 200,000 units, more than 100,000"):
        Sweep(base=base, grid={"alpha": grid["alpha"]}, seeds=200)
    with pytest.raises(ValueError, match="seeds must be at most 10,000"):
        Sweep(base=base, grid={"alpha": [0.1]}, seeds=10**9)


def test_repeated_settings_are_found_among_thousands():
    base = {"task": "mountain_car", "basis": "fourier", "episodes": 2}
    alphas = [0.01 + i * 1e-5 for i in range(2000)]
    with deadline(60), pytest.raises(ValueError, match="the same setting twice"):
        Sweep(base=base, grid={"alpha": alphas}, points=[{"alpha": alphas[1234]}], seeds=1)
    with pytest.raises(ValueError, match="the same setting twice"):  # 1 and 1.0 are one value
        Sweep(base=base, points=[{"order": 1}, {"order": 1.0}], seeds=1)


class Endless(gym.Env):
    """A 1-d walk that never terminates and has no time limit."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.0
        return np.array([self.x]), {}

    def step(self, action):
        self.x = float(np.clip(self.x + (0.01 if action else -0.01), -1, 1))
        return np.array([self.x]), -1.0, False, False, {}


def test_an_env_that_never_ends_is_cut_at_the_cap_and_the_record_says_so():
    agent = SarsaLambda(Endless(), RBF(n_centers=3), seed=0)
    with deadline(120):
        records = agent.learn(2, max_episode_steps=70)
        assert list(records["steps"]) == [70, 70]
        assert records["truncated"].all()
        default = agent.learn(1)  # before: this never returned
    assert default["steps"][0] == MAX_EPISODE_STEPS and default["truncated"][0]


def test_the_cap_truncates_alike_on_both_paths():
    runs = {}
    for path in ("compiled", "generic"):
        env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=None)
        agent = SarsaLambda(env, Fourier(order=2), seed=3, path=path)
        runs[path] = agent.learn(3, max_episode_steps=150), agent.w.copy()
    (compiled, w_compiled), (generic, w_generic) = runs["compiled"], runs["generic"]
    for key in ("steps", "return", "mean_abs_td_error", "truncated"):
        np.testing.assert_array_equal(compiled[key], generic[key])
    np.testing.assert_array_equal(w_compiled, w_generic)
    assert compiled["truncated"][0] and compiled["steps"][0] == 150


class OldGym(Endless):
    def step(self, action):
        return np.array([0.0]), 0.0, False, {}  # the old Gym API's 4 values


class OldReset(Endless):
    def reset(self, *, seed=None, options=None):
        return np.array([0.0, 0.0])  # the observation alone: would unpack as (obs, info)


@pytest.mark.parametrize(
    ("env", "message"), [(OldGym(), "4 values"), (OldReset(), "reset()")], ids=["step", "reset"]
)
def test_an_env_with_the_old_gym_api_is_an_env_output_error(env, message):
    agent = SarsaLambda(env, RBF(n_centers=3), seed=0, path="generic")
    with pytest.raises(EnvOutputError, match=message):
        agent.learn(1)


# -- the compile cache ---------------------------------------------------------------------------

MODULE = """
from okbc._jit import njit

@njit(cache=True)
def double(x):
    return 2 * x

@njit(cache=True)
def halve(x, y):
    return x / 2 + y
"""
CALL = (
    "import sys; sys.path.insert(0, {folder!r}); import hot; print(hot.double(21), hot.halve(8, 1))"
)


def run_cached(tmp_path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    code = CALL.format(folder=str(tmp_path))
    return subprocess.run(
        [sys.executable, "-W", "always", "-c", code], env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


@pytest.mark.parametrize("damage", ["random_index", "empty_index", "half_data", "swapped"])
def test_a_broken_cache_entry_is_removed_and_recompiled_with_one_warning(tmp_path, damage):
    (tmp_path / "hot.py").write_text(MODULE)
    first = run_cached(tmp_path)
    assert first.returncode == 0 and first.stdout.split() == ["42", "5.0"], first.stderr
    files = {p.name.split("-")[0] + p.suffix: p for p in (tmp_path / "cache").rglob("hot.*")}
    double_index, double_data = files["hot.double.nbi"], files["hot.double.nbc"]
    if damage == "random_index":
        double_index.write_bytes(os.urandom(300))
    elif damage == "empty_index":
        double_index.write_bytes(b"")
    elif damage == "half_data":
        double_data.write_bytes(double_data.read_bytes()[: double_data.stat().st_size // 2])
    else:  # each function's data file holds the other's code
        halve_data = files["hot.halve.nbc"]
        a, b = double_data.read_bytes(), halve_data.read_bytes()
        double_data.write_bytes(b)
        halve_data.write_bytes(a)
    repaired = run_cached(tmp_path)
    assert repaired.returncode == 0, repaired.stderr
    assert repaired.stdout.split() == ["42", "5.0"]
    assert "CacheRepairWarning" in repaired.stderr and "double" in repaired.stderr
    again = run_cached(tmp_path)  # the repaired entry loads
    assert again.stdout.split() == ["42", "5.0"] and "CacheRepairWarning" not in again.stderr


# -- two writers, one folder ---------------------------------------------------------------------


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path):
    out = tmp_path / "race"
    with hold_folders([out]):
        with (
            deadline(30),
            pytest.raises(FolderInUseError, match=rf"in use by process {os.getpid()}"),
        ):
            run_experiment(EXP, out, workers=1)
    run_experiment(EXP, out, workers=1, stream=io.StringIO())  # free again


def test_a_symlinked_lock_file_is_replaced_not_written_through(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    out = tmp_path / "race"
    out.mkdir()
    (out / ".okbc.lock").symlink_to(target)
    run_experiment(EXP, out, workers=1, stream=io.StringIO())
    assert target.read_text() == "keep me" and not (out / ".okbc.lock").is_symlink()


def test_a_lock_left_by_a_killed_process_blocks_no_one(tmp_path):
    out = tmp_path / "race"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path;"
         "from okbc.experiments.runner import hold_folders\n"
         f"with hold_folders([Path({str(out)!r})]):\n print('held', flush=True); time.sleep(600)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(FolderInUseError, match=rf"process {holder.pid}"):
        run_experiment(EXP, out, workers=1)
    holder.kill()
    holder.wait()
    run_experiment(EXP, out, workers=1, stream=io.StringIO())


# -- values that pass validation and then fail --------------------------------------------------


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"sigma0": 1e-320}, r"sigma0 must be in \[3.0e-154"),  # sigma^2 underflows to 0
        ({"sigma0": [0.03, 1e200]}, "the kernels divide by its square"),
        ({"max_steps": 2**70}, r"max_steps must be a positive int below 2\*\*63"),
        ({"random_start": "maybe"}, "random_start must be true or false, got 'maybe'"),
        ({"random_start": 1}, "random_start must be true or false, got 1"),
        (
            {"state_bounds": [[-1e308, 1e308], [-1e308, 1e308]]},
            r"state_bounds cannot scale states in dimension\(s\) \[0, 1\]",
        ),
        ({"alpha": json.loads("[" * 40 + "]" * 40)}, "nests lists or tables more than 32 deep"),
    ],
    ids=[
        "sigma0_underflow",
        "sigma0_overflow",
        "max_steps_int64",
        "bool_string",
        "bool_int",
        "bounds_span",
        "nesting",
    ],
)
def test_values_a_kernel_cannot_use_are_refused_when_set(settings, message):
    with pytest.raises((TypeError, ValueError), match=message):
        Experiment(task="mountain_car", basis="kernel_clustering", settings=settings)


def test_deep_nesting_is_a_clear_error_everywhere_okbc_parses(tmp_path):
    deep = "[" * 30000 + "]" * 30000
    with pytest.raises(ValueError, match="more than 32 deep"):
        parse_value(deep)
    (tmp_path / "sweep.toml").write_text(f"seeds = 1\n[base]\ntask = 'x'\n[grid]\na = {deep}\n")
    with pytest.raises(ValueError, match="more than 32 deep"):
        load_sweep(tmp_path / "sweep.toml")
    out = tmp_path / "exp"
    out.mkdir()
    (out / "config.json").write_text('{"experiment": ' + deep + "}")
    with pytest.raises(ValueError, match="more than 32 deep"):
        run_experiment(EXP, out, workers=1)


def test_deeply_nested_agent_meta_is_an_agent_file_error(saved_agent, tmp_path):
    text = '{"format": "okbc.agent/1", "params": ' + "[" * 100000 + "]" * 100000 + "}"
    out = rewritten(saved_agent, tmp_path / "x.npz", replace={"meta.npy": npy(np.array(text))})
    with pytest.raises(AgentFileError, match="more than 32 deep"):
        SarsaLambda.load(out)


def test_a_malformed_env_rng_is_an_agent_file_error(tmp_path):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(order=2), seed=0)
    agent.learn(episodes=1)
    path = agent.save(tmp_path / "agent.npz")
    meta = json.loads(str(np.load(path)["meta"]))
    meta["env_rng"] = {"bit_generator": "MT19937", "state": {"key": [0, 0, 0], "pos": 0}}
    out = rewritten(path, tmp_path / "x.npz", replace={"meta.npy": npy(np.array(json.dumps(meta)))})
    with pytest.raises(AgentFileError, match="meta env_rng is not a valid MT19937 state"):
        SarsaLambda.load(out, env=gym.make("okbc/MountainCar-v0"))  # before: IndexError


def test_a_malformed_seal_is_an_unsealed_run_redone_and_said(tmp_path):
    out = tmp_path / "exp"
    records = run_experiment(EXP, out, workers=1, stream=io.StringIO())
    checksum_file(out, 0).write_text('{"csv": 1, "agent": 2, "config": 3}')
    stream = io.StringIO()
    again = run_experiment(EXP, out, workers=1, stream=stream)  # before: "config.json was edited"
    assert "run 0's seal file is not a seal okbc writes" in stream.getvalue()
    np.testing.assert_array_equal(again["steps"], records["steps"])


# -- keyed by what ran -----------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["code", "resolved_settings"])
def test_a_unit_made_by_other_code_or_defaults_is_redone_and_said(tmp_path, field):
    sweep = Sweep(
        base={
            "task": "mountain_car",
            "basis": "fourier",
            "episodes": 2,
            "settings": {"max_steps": 80},
        },
        grid={"alpha": [0.01, 0.02]},
        seeds=1,
    )
    out = tmp_path / "sweep"
    run_sweep(sweep, out, workers=1, stream=io.StringIO())
    unit = sweep.units()[0]
    seal = json.loads(unit_json(out, unit).read_text())
    if field == "code":
        seal["code"] = "0" * 16
    else:
        seal["resolved_settings"]["basis"]["order"] = 9  # as if the default had been another
    unit_json(out, unit).write_text(json.dumps(seal))
    stream = io.StringIO()
    run_sweep(sweep, out, workers=1, stream=stream)
    assert "1 units were made by other okbc code or with other defaults" in stream.getvalue()
    assert json.loads(unit_json(out, unit).read_text())[field] != seal[field]
