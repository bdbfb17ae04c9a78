"""docs/extending.md's two templates, a basis and a learner, are complete: copied into modules
and registered as its text says, they pass the contract tests (both paths give the same bits,
save -> load, growth, divergence) with each other and with okbc's own."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "extending.md"
PLUGIN = """
from okbc.agents import LEARNERS
from okbc.bases import BASES
from okbc_template_basis import StateAggregation
from okbc_template_learner import Sarsa0

BASES[StateAggregation.name] = StateAggregation
LEARNERS[Sarsa0.name] = Sarsa0
"""
# The new pieces with each other, and the new basis with okbc's SARSA(lambda), on one task
# (each combination compiles its episodes cold: about 30 s apiece).
SELECTED = (
    "((state_aggregation and sarsa_lambda) or (sarsa_zero and state_aggregation) or registry "
    "or info) and not Acrobot and not CartPole and not MountainCar-v0"
)


def templates() -> list[str]:
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)


def test_the_page_has_a_basis_and_a_learner_template():
    basis, learner = templates()
    assert "class StateAggregation(FixedBasis)" in basis
    assert "class Sarsa0(LinearAgent)" in learner


def test_the_templates_pass_the_contract_tests(tmp_path):
    basis, learner = templates()
    (tmp_path / "okbc_template_basis.py").write_text(basis)
    (tmp_path / "okbc_template_learner.py").write_text(learner)
    (tmp_path / "okbc_templates_plugin.py").write_text(PLUGIN)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get(
        "PYTHONPATH", "")])}  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/test_learners.py", "-p", "okbc_templates_plugin",
         "-o", "addopts=", "-p", "no:xdist", "-p", "no:cacheprovider", "-q", "-m", "not slow",
         "-k", SELECTED],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    passed = int(re.search(r"(\d+) passed", summary).group(1))
    assert passed >= 10, summary  # the selection reached the templates' combinations (11)
    assert "failed" not in summary, summary


def test_a_basis_of_one_s_own_that_changes_is_compiled_afresh(tmp_path, monkeypatch):
    """Its kernels are inlined into okbc's episode: the episode's cache name holds its module's
    code, so an edited basis is never run from the episode compiled for its old code (before,
    the name held okbc's code and the kernels' names only)."""
    import importlib

    from okbc.agents import SarsaLambda
    from okbc.agents._kernels import specialize

    basis, _ = templates()
    versions = {"first": basis, "edited": basis.replace("phi[j, a] = 1.0", "phi[j, a] = 2.0"),
                "again": basis}  # fmt: skip
    keys = {}
    for version, code in versions.items():
        folder = tmp_path / version
        folder.mkdir()
        (folder / "okbc_own_basis.py").write_text(code)
        monkeypatch.syspath_prepend(str(folder))
        monkeypatch.delitem(sys.modules, "okbc_own_basis", raising=False)
        module = importlib.import_module("okbc_own_basis")
        episode = specialize(module.StateAggregation.kernels, SarsaLambda.kernels)
        keys[version] = episode.transition.py_func.__qualname__
    assert keys["edited"] != keys["first"] == keys["again"]
