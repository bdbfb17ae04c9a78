"""Digests of okbc's own source, which name what produced a compiled kernel or a result."""

from __future__ import annotations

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
    ``None``: all of it), names and contents in a fixed order."""
    roots = [PACKAGE] if parts is None else [PACKAGE / part for part in parts]
    files = sorted(
        {p for root in roots for p in ([root] if root.is_file() else root.rglob("*.py"))}
    )
    hasher = hashlib.sha256()
    for path in files:
        hasher.update(path.relative_to(PACKAGE).as_posix().encode())
        hasher.update(path.read_bytes())
    return hasher.hexdigest()


def learning_code() -> str:
    """The digest of :data:`LEARNING_CODE`, short: what results are keyed by."""
    return digest(LEARNING_CODE)[:16]
