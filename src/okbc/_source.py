"""Digests of okbc's own source, which name what produced a compiled kernel or a result."""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import inspect
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
# The modules whose code decides a run's numbers: the tasks, bases and learners, their random
# generator, vectorised functions and compilation, the registries that name them, the checks of
# their settings, and how an experiment builds, seeds and runs them. A result made by other
# versions of these is not reused.
LEARNING_CODE = (
    "envs",
    "bases",
    "agents",
    "_rng.py",
    "_vecmath.py",
    "_jit.py",
    "_registry.py",
    "validation.py",
    "experiments/config.py",
    "experiments/runner.py",
)


# The modules that hold numba-compiled code, or constants it reads: what a compiled kernel is.
# Editing the command line, the experiments or the figures compiles nothing afresh.
COMPILED_CODE = ("envs", "bases", "agents", "_rng.py", "_vecmath.py", "_jit.py")


@functools.cache
def digest() -> str:
    """SHA-256 of okbc's modules that hold compiled code (:data:`COMPILED_CODE`) as they are
    written: what names a specialised kernel, which inlines functions of all of them while
    numba watches only its own file. Their bytes, not their code (:func:`_hash`): parsing every
    module took a second or more of every start."""
    hasher = hashlib.sha256()
    for path in _compiled_files():
        hasher.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        hasher.update(path.read_bytes())
    return hasher.hexdigest()


@functools.cache
def own_files() -> frozenset[str]:
    """The paths (resolved) of the modules :func:`digest` covers: a kernel from any other file
    (a basis or learner of the user's own) is named by its file's code instead."""
    return frozenset(str(p.resolve()) for p in _compiled_files())


def _compiled_files() -> list[Path]:
    return [p for part in COMPILED_CODE for p in _files(PACKAGE / part)]


def _hash(files: list[Path]) -> str:
    """SHA-256 of the modules ``files``, names and code in order: their syntax trees without
    docstrings, so that editing a comment or a docstring keeps results and compiled kernels."""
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


# A run's numbers depend on the basis and the learner it names, not on the others beside them:
# of these packages, a run's code holds the shared modules, and of the rest only those of its
# basis's and learner's classes and what they import. Their __init__ modules only import and
# register (tests/test_learning_code.py checks it); the registry's resolution of a name is
# held by the module of the class it resolves to. So adding a basis or a learner, or changing
# one, keeps every result of the others.
PER_RUN = {"bases": ("base.py",), "agents": ("base.py", "_kernels.py", "_file.py")}


def learning_files(classes: tuple[type, ...]) -> list[Path]:
    """The modules of :data:`LEARNING_CODE` that a run of these basis and learner
    ``classes`` depends on."""
    files = {p for part in LEARNING_CODE for p in _files(PACKAGE / part)}
    chosen = [Path(inspect.getsourcefile(c)).resolve() for c in classes]  # type: ignore[arg-type]
    specific = set()
    while chosen:
        path = chosen.pop()
        if path in specific or not _per_run(path):
            continue
        specific.add(path)
        chosen += _imported(path)
    return sorted(p for p in files if not _per_run(p) or p in specific)


def _files(root: Path) -> list[Path]:
    return [root] if root.is_file() else sorted(root.rglob("*.py"))


def _per_run(path: Path) -> bool:
    """``path`` is one basis's or one learner's module, or a registry of them."""
    package = path.parent.name
    return (
        path.parent.parent == PACKAGE and package in PER_RUN and path.name not in PER_RUN[package]
    )


def _imported(path: Path) -> list[Path]:
    """The modules of okbc that define what ``path`` imports from okbc: a class or a function
    by the module it is defined in (so ``from okbc.bases import Basis`` is bases/base.py, not
    the registry), anything else by the module it is taken from."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            raise ValueError(f"{path}: okbc's modules import absolutely (from okbc...)")
        if isinstance(node, ast.Import):
            names = [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [(node.module, alias.name) for alias in node.names]
        else:
            continue
        for module_name, name in names:
            if module_name != "okbc" and not module_name.startswith("okbc."):
                continue
            module = importlib.import_module(module_name)
            target = module if name is None else getattr(module, name, None)
            if target is None:  # a submodule not imported yet
                target = importlib.import_module(f"{module_name}.{name}")
            if not (
                inspect.ismodule(target) or inspect.isclass(target) or inspect.isfunction(target)
            ):
                target = module
            found.append(Path(inspect.getsourcefile(target)).resolve())  # type: ignore[arg-type]
    return found


@functools.cache
def learning_code(classes: tuple[type, ...]) -> str:
    """The digest of the modules a run of these basis and learner ``classes`` depends on
    (:func:`learning_files`), short: what its results are keyed by."""
    return _hash(learning_files(classes))[:16]
