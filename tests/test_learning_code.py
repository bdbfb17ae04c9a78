"""What results are keyed by: the code a run depends on, of the bases and learners only its own."""

from __future__ import annotations

import ast
import itertools

import pytest

from okbc import _source
from okbc.agents import LEARNERS
from okbc.bases import BASES

PAIRS = list(itertools.product(BASES.values(), LEARNERS.values()))


def relative(paths):
    return {p.relative_to(_source.PACKAGE).as_posix() for p in paths}


def test_a_runs_code_holds_the_shared_modules_its_own_and_what_they_import_only():
    roots = (_source.PACKAGE / part for part in _source.LEARNING_CODE)
    every = relative(p for root in roots for p in _source._files(root))

    def one_of_each(path):  # a basis's or a learner's module, or a registry
        package, _, name = path.partition("/")
        return package in _source.PER_RUN and name not in _source.PER_RUN[package]

    shared = {f for f in every if not one_of_each(f)}
    for basis, learner in PAIRS:
        files = relative(_source.learning_files((basis, learner)))
        own = {f"bases/{basis.__module__.rsplit('.', 1)[1]}.py",
               f"agents/{learner.__module__.rsplit('.', 1)[1]}.py"}  # fmt: skip
        imported = {  # ifdd's hash, the state clustering optimistic clustering configures
            BASES["ifdd"]: {"bases/tile_coding.py"},
            BASES["optimistic_clustering"]: {"bases/state_clustering.py"},
        }.get(basis, set())
        assert files == shared | own | imported, (basis, learner)
    assert "envs/mountain_car.py" in shared and "agents/_kernels.py" in shared
    assert "bases/__init__.py" not in shared and "bases/fourier.py" not in shared


def test_changing_a_basis_changes_its_runs_code_and_no_other_basiss(monkeypatch):
    before = {pair: _source.learning_code.__wrapped__(pair) for pair in PAIRS}
    original = _source._file_code
    monkeypatch.setattr(
        _source, "_file_code",
        lambda path: original(path) + ("x" if path.name == "tile_coding.py" else ""),
    )  # fmt: skip
    after = {pair: _source.learning_code.__wrapped__(pair) for pair in PAIRS}
    changed = {basis.name for (basis, _), code in after.items() if code != before[basis, _]}
    assert changed == {"tile_coding", "ifdd"}  # iFDD+ imports tile coding's hash


def test_the_registries_only_import_and_register():
    """The digest leaves the registries out: the module of the class a name resolves to holds
    the resolution. Anything else in them (code run on import) would go unkeyed."""
    for package, registry in (("bases", "BASES"), ("agents", "LEARNERS")):
        tree = ast.parse((_source.PACKAGE / package / "__init__.py").read_text())
        for i, node in enumerate(tree.body):
            if i == 0 and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue  # the docstring
            if isinstance(node, ast.ImportFrom):
                continue
            target = (
                node.target
                if isinstance(node, ast.AnnAssign)
                else getattr(node, "targets", [None])[0]
            )
            if isinstance(target, ast.Name) and target.id == "__all__":
                continue
            if isinstance(target, ast.Name) and target.id == registry:
                assert isinstance(node.value, ast.Dict)
                assert all(
                    isinstance(k, ast.Attribute) and k.attr == "name" for k in node.value.keys
                )
                assert all(isinstance(v, ast.Name) for v in node.value.values)
                continue
            # agents' load(): one return of LinearAgent.load
            assert isinstance(node, ast.FunctionDef) and node.name == "load", ast.dump(node)[:200]
            body = [n for n in node.body if not isinstance(n, ast.Expr)]
            assert len(body) == 1 and isinstance(body[0], ast.Return)
            assert ast.unparse(body[0].value) == "LinearAgent.load(path, env=env)"


def test_a_relative_import_in_a_basis_is_refused(tmp_path):
    module = tmp_path / "bases" / "x.py"
    module.parent.mkdir()
    module.write_text("from . import base\n")
    with pytest.raises(ValueError, match="import absolutely"):
        _source._imported(module)
