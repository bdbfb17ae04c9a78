"""Digests of okbc's own source, which name what produced a compiled kernel or a result."""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

PACKAGE = Path(__file__).parent
# The modules whose code decides a run's numbers: the tasks, bases and learners, their random
# generator, vectorised functions and compilation, the checks of their settings, and how an
# experiment builds, seeds and runs them. A result made by other versions of these is not reused.
LEARNING_CODE = (
    "envs",
    "bases",
    "agents",
    "_rng.py",
    "_vecmath.py",
    "_jit.py",
    "validation.py",
    "experiments/config.py",
    "experiments/runner.py",
)


@functools.cache
def digest(parts: tuple[str, ...] | None = None) -> str:
    """SHA-256 of the installed modules under ``parts`` (files or folders of the package;
    ``None``: all of it), names and code in a fixed order: their syntax trees without
    docstrings, so that editing a comment or a docstring keeps results and compiled kernels."""
    roots = [PACKAGE] if parts is None else [PACKAGE / part for part in parts]
    files = sorted(
        {p for root in roots for p in ([root] if root.is_file() else root.rglob("*.py"))}
    )
    hasher = hashlib.sha256()
    for path in files:
        hasher.update(path.relative_to(PACKAGE).as_posix().encode())
        hasher.update(_file_code(path).encode())
    return hasher.hexdigest()


@functools.cache
def _file_code(path: Path) -> str:  # both digests read most files: parsed once
    return code_of(path.read_text(encoding="utf-8"))


def code_of(source: str) -> str:
    """The code of a module's ``source``: its syntax tree, less comments and docstrings."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def learning_code() -> str:
    """The digest of :data:`LEARNING_CODE`, short: what results are keyed by."""
    return digest(LEARNING_CODE)[:16]
