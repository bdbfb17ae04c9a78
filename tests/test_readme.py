"""The README's Python example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(tmp_path, monkeypatch):
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert namespace["records"]["steps"].shape == (30,)
    assert (tmp_path / "agent.npz").exists()
    assert namespace["action"] in (0, 1, 2)
    assert namespace["fourier"].episodes_done < 100  # the callback stopped it once solved


def test_readme_states_the_limits_okbc_enforces():
    from okbc._io import MAX_DEPTH, MAX_READ_BYTES
    from okbc.agents._file import MAX_META_BYTES
    from okbc.agents.base import MAX_EPISODE_STEPS
    from okbc.experiments.config import MAX_EPISODES, MAX_RUNS
    from okbc.experiments.sweep import MAX_SETTINGS, MAX_UNITS

    text = " ".join(README.read_text().split())
    for stated in (
        f"At most {MAX_READ_BYTES >> 20} MiB from any results, config or seal file",
        f"at most {MAX_RUNS:,} runs of at most {MAX_EPISODES:,} episodes",
        f"at most {MAX_SETTINGS:,} settings and {MAX_UNITS:,} units",
        f"at most {MAX_DEPTH} deep",
        f"`meta` is at most {MAX_META_BYTES >> 20} MiB",
        f"max_episode_steps={MAX_EPISODE_STEPS:_}",
    ):
        assert stated in text
