"""The README's and the docs' Python examples run as written, and the limits the docs state
are the ones okbc enforces."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


def run_example(path: Path, tmp_path, monkeypatch, index: int = 1) -> dict:
    """Run the ``index``-th Python block of ``path`` (the second: the first is make_agent's)."""
    code = blocks(path)[index]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, str(path), "exec"), namespace)
    return namespace


def test_readme_python_example_runs(tmp_path, monkeypatch):
    namespace = run_example(README, tmp_path, monkeypatch)
    assert len(code_lines(README)) <= 12
    assert namespace["records"]["steps"].shape == (30,)
    assert (tmp_path / "agent.npz").exists()
    assert namespace["action"] in (0, 1, 2)
    assert namespace["agent"].episodes_done == 30


def code_lines(path: Path) -> list[str]:
    return [line for line in blocks(path)[1].splitlines() if line.strip()]


def test_the_make_agent_examples_run(tmp_path, monkeypatch):
    from okbc.agents import SarsaLambda

    for path in (README, DOCS / "getting-started.md"):
        agent = run_example(path, tmp_path, monkeypatch, index=0)["agent"]
        assert isinstance(agent, SarsaLambda) and agent.episodes_done == 100
        assert agent.prior_value == "max_reward" and agent.gamma == 1 - 1 / 500  # CartPole-v1


def test_getting_started_example_runs(tmp_path, monkeypatch):
    namespace = run_example(DOCS / "getting-started.md", tmp_path, monkeypatch)
    assert namespace["records"]["steps"].shape == (30,)
    assert namespace["action"] in (0, 1, 2)
    assert namespace["fourier"].episodes_done < 100  # the callback stopped it once solved


def test_the_docs_state_the_limits_okbc_enforces():
    from okbc._io import MAX_DEPTH, MAX_READ_BYTES
    from okbc.agents._file import MAX_META_BYTES
    from okbc.agents.base import MAX_EPISODE_STEPS
    from okbc.experiments.config import MAX_EPISODES, MAX_RUNS
    from okbc.experiments.sweep import MAX_SETTINGS, MAX_UNITS

    files = " ".join((DOCS / "files.md").read_text().split())
    for stated in (
        f"At most {MAX_READ_BYTES >> 20} MiB from any results, config or seal file",
        f"at most {MAX_RUNS:,} runs of at most {MAX_EPISODES:,} episodes",
        f"at most {MAX_SETTINGS:,} settings and {MAX_UNITS:,} units",
        f"at most {MAX_DEPTH} deep",
        f"`meta` is at most {MAX_META_BYTES >> 20} MiB",
    ):
        assert stated in files
    started = " ".join((DOCS / "getting-started.md").read_text().split())
    assert f"max_episode_steps={MAX_EPISODE_STEPS:_}" in started


def test_the_readme_links_to_pages_that_exist():
    for target in re.findall(r"\]\(((?:docs/)[^)#]+)\)", README.read_text()):
        assert (ROOT / target).is_file(), target
