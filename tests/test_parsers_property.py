"""Every parser of input okbc reads, against generated input: it loads to a valid object or
raises okbc's own error (a ValueError or TypeError naming the field), never another exception,
and never allocates more than a bound (hypothesis)."""

from __future__ import annotations

import io
import json
import tracemalloc
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import okbc  # noqa: F401
from okbc.agents import AgentFileError, SarsaLambda
from okbc.bases import KernelClustering
from okbc.experiments import Experiment, run_experiment
from okbc.experiments.config import parse_assignments, parse_value
from okbc.experiments.runner import checksum_file, run_state, sealed_run
from okbc.experiments.sweep import Sweep, load_sweep

RUNS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
# Plain data as JSON and TOML carry it, nested a little deeper than okbc accepts.
scalars = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8)
data = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=40,
)
FIELDS = ["task", "basis", "learner", "variant", "episodes", "runs", "seed", "label", "settings"]
SETTINGS = ["alpha", "sigma0", "k_min", "max_steps", "random_start", "state_bounds", "order"]
MiB = 1 << 20


def okbc_error(exc: BaseException) -> bool:
    return isinstance(exc, ValueError | TypeError) and bool(str(exc))


@RUNS
@given(st.text(max_size=60))
def test_a_set_value_is_its_json_or_the_text_itself_or_too_deep(text):
    try:
        expected = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        expected = text
    try:
        value = parse_value(text)
    except ValueError as exc:
        assert "deep" in str(exc)
    else:  # compared as JSON text: NaN is NaN
        assert json.dumps(value) == json.dumps(expected)


@RUNS
@given(st.lists(st.text(max_size=20), max_size=4))
def test_set_assignments_parse_or_name_the_bad_one(pairs):
    try:
        parse_assignments(pairs)
    except ValueError as exc:
        assert "--set" in str(exc)


@RUNS
@given(
    st.fixed_dictionaries(
        {},
        optional={
            **{f: data for f in FIELDS},
            "task": st.sampled_from(["mountain_car", "acrobot", "nope"]) | data,
            "basis": st.sampled_from(["fourier", "kernel_clustering", "tile_coding"]) | data,
            "settings": st.dictionaries(st.sampled_from(SETTINGS), data, max_size=3),
        },
    )
)
def test_an_experiment_table_loads_or_is_refused_with_okbc_s_error(fields):
    try:
        exp = Experiment.from_dict(fields)
    except Exception as exc:
        assert okbc_error(exc), repr(exc)
    else:
        exp.build(0)  # what was accepted can run
        json.dumps(exp.to_dict(), allow_nan=False)  # and goes into config.json


@RUNS
@given(
    st.fixed_dictionaries(
        {"base": st.just({"task": "mountain_car", "basis": "fourier", "episodes": 1}) | data},
        optional={
            "grid": st.dictionaries(st.sampled_from(SETTINGS), data, max_size=2) | data,
            "points": st.lists(st.dictionaries(st.sampled_from(SETTINGS), data), max_size=2) | data,
            "seeds": st.integers(-5, 5) | data,
            "other": data,
        },
    )
)
def test_a_sweep_table_loads_or_is_refused_with_okbc_s_error(fields):
    try:
        Sweep.from_dict(fields)
    except Exception as exc:
        assert okbc_error(exc), repr(exc)


@RUNS
@given(st.binary(max_size=200) | data.map(lambda d: json.dumps(d).encode()))
def test_a_sweep_file_of_any_bytes_is_read_or_refused(tmp_path_factory, content):
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_bytes(content)
    try:
        load_sweep(path)
    except Exception as exc:
        assert okbc_error(exc), repr(exc)


EXP = Experiment(
    task="mountain_car", basis="fourier", episodes=1, runs=1, seed=0, settings={"max_steps": 50}
)


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "exp"
    run_experiment(EXP, out, workers=1, stream=io.StringIO())
    return out


@RUNS
@given(st.binary(max_size=300) | data.map(lambda d: json.dumps(d).encode()))
def test_a_seal_of_any_bytes_is_a_sealed_or_an_unsealed_run(done_run, content):
    seal = checksum_file(done_run, 0)
    good = seal.read_bytes()
    try:
        seal.write_bytes(content)
        assert sealed_run(done_run, 0, EXP.episodes) is None or content == good
        assert run_state(done_run, 0, EXP.episodes) in ("done", "altered", "malformed")
    finally:
        seal.write_bytes(good)


@RUNS
@given(st.binary(max_size=300) | data.map(lambda d: json.dumps({"experiment": d}).encode()))
def test_a_config_json_of_any_bytes_is_refused_with_okbc_s_error(tmp_path_factory, content):
    out = tmp_path_factory.mktemp("exp")
    (out / "config.json").write_bytes(content)
    try:
        run_experiment(EXP, out, workers=1, stream=io.StringIO())
    except Exception as exc:
        assert okbc_error(exc), repr(exc)


# -- saved agents ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def agent_file(tmp_path_factory):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=0)
    agent.learn(episodes=1)
    path = agent.save(tmp_path_factory.mktemp("agent") / "agent.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    return path, json.loads(str(arrays.pop("meta"))), arrays


def write_agent(path, meta_text: str, arrays: dict, raw: dict | None = None) -> None:
    """An agent file of ``meta_text`` and ``arrays``, with members ``raw`` (name -> bytes) in
    place of some."""
    members = {}
    for name, array in {"meta": np.array(meta_text), **arrays}.items():
        buffer = io.BytesIO()
        np.save(buffer, array)
        members[f"{name}.npy"] = buffer.getvalue()
    members.update(raw or {})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, content in members.items():
            archive.writestr(name, content)


def load_bounded(path) -> None:
    """Load ``path``; okbc's error or success, with at most 64 MiB allocated on the way."""
    tracemalloc.start()
    try:
        SarsaLambda.load(path)
    except Exception as exc:
        assert isinstance(exc, AgentFileError), repr(exc)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < 64 * MiB


META_FIELDS = ["n_features", "n_actions", "episodes_done", "lo", "high", "params", "basis"]
numbers = st.integers(-(2**70), 2**70) | st.floats() | data


@RUNS
@given(st.dictionaries(st.sampled_from(META_FIELDS), numbers, max_size=3))
def test_agent_meta_with_any_fields_changed_is_loaded_or_refused(
    tmp_path_factory, agent_file, change
):
    _, meta, arrays = agent_file
    path = tmp_path_factory.mktemp("crafted") / "agent.npz"
    write_agent(path, json.dumps({**meta, **change}), arrays)
    load_bounded(path)


shapes = st.one_of(  # at most a few MB each: the file, not the test, is to be refused
    st.just(()),
    st.tuples(st.integers(0, 3000)),
    st.tuples(st.integers(0, 3000), st.integers(0, 8)),
    st.tuples(st.integers(0, 60), st.integers(0, 60), st.integers(0, 60)),
)
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.uint64, np.bool_, np.complex128])


@RUNS
@given(st.sampled_from(["w", "scale", "rng", "learner.e", "basis.mu", "basis.counts", "extra"]),
       shapes, dtypes)  # fmt: skip
def test_agent_arrays_of_any_shape_and_dtype_are_loaded_or_refused(
    tmp_path_factory, agent_file, name, shape, dtype
):
    _, meta, arrays = agent_file
    path = tmp_path_factory.mktemp("crafted") / "agent.npz"
    write_agent(path, json.dumps(meta), {**arrays, name: np.ones(shape, dtype=dtype)})
    load_bounded(path)


@RUNS
@given(
    st.integers(0, 2**62),
    st.sampled_from(["basis.mu", "w", "learner.e", "junk"]),
    st.integers(0, 2**40),
)
def test_declared_shapes_far_beyond_the_file_are_refused_unallocated(
    tmp_path_factory, agent_file, n_features, name, rows
):
    _, meta, arrays = agent_file
    path = tmp_path_factory.mktemp("crafted") / "agent.npz"
    header = io.BytesIO()  # a .npy header promising rows x 2 floats, and no data
    np.lib.format.write_array_header_2_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (rows, 2)}
    )
    raw = {f"{name}.npy": header.getvalue()}
    write_agent(path, json.dumps({**meta, "n_features": n_features}), arrays, raw)
    load_bounded(path)
