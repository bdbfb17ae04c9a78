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
