"""The specialised episode kernels are cached on disk, one entry per basis and learner that
serves every task (each task's functions called through pointers): two tasks run their own
dynamics from it, in the process that compiled it and in a new one that loads it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = """
import json
import gymnasium as gym
import okbc
from okbc.agents import SarsaLambda
from okbc.bases import Fourier

steps = {}
# Mountain Car's and Acrobot's states are both 1-d float64 arrays: the same signatures.
for env_id in ("okbc/MountainCar-RLGlue-v0", "okbc/Acrobot-RLGlue-v0"):
    for path in ("compiled", "generic"):
        env = gym.make(env_id, max_steps=500)
        agent = SarsaLambda(env, Fourier(order=2), seed=4, path=path, epsilon=0.05)
        records = agent.learn(episodes=2)
        steps[env_id + " " + path] = [*records["steps"], *records["mean_abs_td_error"]]
print(json.dumps(steps, default=float))
"""


def test_one_cache_entry_serves_every_task_and_a_new_process_loads_it(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    runs = []
    for _ in range(2):  # the first compiles and writes the cache, the second reads it
        done = subprocess.run(
            [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr
        runs.append(json.loads(done.stdout))
    assert runs[0] == runs[1]
    for task in ("okbc/MountainCar-RLGlue-v0", "okbc/Acrobot-RLGlue-v0"):
        assert runs[1][f"{task} compiled"] == runs[1][f"{task} generic"]
    assert (
        runs[1]["okbc/MountainCar-RLGlue-v0 compiled"] != runs[1]["okbc/Acrobot-RLGlue-v0 compiled"]
    )
    indexes = {p.name.split("-")[0] for p in tmp_path.rglob("*run_episode_*.nbi")}
    assert len(indexes) == 1  # the task is not compiled in: both share it
    for task in ("mountain_car", "acrobot"):
        assert list(tmp_path.rglob(f"{task}.step_rlglue-*.nbi")), task
    _prune_keeps_what_the_runs_wrote(tmp_path, env)


def _okbc_cache(env: dict, *flags: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "okbc.cli", "cache", *flags],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def _prune_keeps_what_the_runs_wrote(cache: Path, env: dict) -> None:
    """``okbc cache`` counts every file the runs wrote as in use, and --prune deletes only an
    entry of another okbc (an episode named after other source) beside them."""
    written = sorted(p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc"))
    episode = next(p for p in written if "run_episode_" in p.name)
    old = episode.with_name("_kernels.run_episode_0123456789abcdef-1.py311.1.nbc")
    old.write_bytes(b"an old okbc's episode")
    text = _okbc_cache(env)
    assert f"in use: {len(written):,} files" in text and "stale:  1 file," in text, text
    assert "deleted 1 file," in _okbc_cache(env, "--prune")
    assert sorted(p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc")) == written
    assert f"deleted {len(written):,} files" in _okbc_cache(env, "--clear")
    assert not [p for p in cache.rglob("*") if p.is_file()]


def test_a_comment_or_docstring_keeps_the_code_digest_and_code_does_not():
    from okbc._source import code_of

    source = 'def f(x):\n    """Twice x."""\n    return 2 * x  # doubled\n'
    assert code_of(source) == code_of('def f(x):\n    """Twice."""\n    return 2 * x\n')
    assert code_of(source) == code_of("def f(x):\n    return 2 * x\n")
    assert code_of(source) != code_of("def f(x):\n    return 3 * x\n")
    assert code_of(source) != code_of('def f(x):\n    y = "Twice x."\n    return 2 * x\n')


def test_a_task_whose_step_returns_other_types_is_refused_by_name():
    """The compiled episode calls a task's step through a pointer of one signature: a step
    that returns another type (a float32 state) would be read as the wrong bytes."""
    import numba
    import numpy as np
    import pytest

    from okbc.agents import _kernels as K

    @numba.njit
    def float32_step(state, action):
        return state.astype(np.float32), -1.0, False

    @numba.njit
    def observe(state):
        return state.copy()

    with pytest.raises(TypeError, match=r"float32_step does not compile as .*float64, bool\)"):
        K.task_functions(float32_step, observe)


def test_the_compile_key_covers_every_compiled_module_and_no_other(tmp_path, monkeypatch):
    """Editing the command line or the experiments compiles nothing afresh; editing a module
    with compiled code does (numba watches only the specialised copy's own file)."""
    from okbc import _source

    compiled = {p.resolve() for p in _source._compiled_files()}
    for path in _source.PACKAGE.rglob("*.py"):
        uses_numba = "njit" in path.read_text(encoding="utf-8")
        if uses_numba and path.name != "_source.py":
            assert path.resolve() in compiled, f"{path} compiles code outside the compile key"

    def digest_with(edited: str) -> str:
        original = Path.read_bytes

        def read_bytes(path):
            data = original(path)
            return data + b"\n# edited\n" if path.name == edited else data

        monkeypatch.setattr(Path, "read_bytes", read_bytes)
        try:
            return _source.digest.__wrapped__()
        finally:
            monkeypatch.setattr(Path, "read_bytes", original)

    before = _source.digest.__wrapped__()
    assert digest_with("cli.py") == before
    assert digest_with("figures.py") == before
    assert digest_with("fourier.py") != before
    assert digest_with("_rng.py") != before
