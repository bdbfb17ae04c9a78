"""The earlier revision a side-by-side benchmark compares this tree with, checked out for the
length of the comparison (shared by ``rows.py``, ``side_by_side.py`` and ``compile.py``)."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def checked_out(revision: str, folder: Path) -> Iterator[Path]:
    """``revision`` in a ``git worktree`` at ``folder`` (removed afterwards); yields the folder."""
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(folder), revision],
        check=True, capture_output=True,
    )  # fmt: skip
    try:
        yield folder
    finally:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(folder)],
            check=False, capture_output=True,
        )  # fmt: skip
