"""Atomic file writes: a reader (or a crash) sees the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

# Temporary files okbc writes (and only those: a crash's leftovers are removed by this prefix).
TEMPORARY_PREFIX = ".okbc-"
_UMASK = os.umask(0)
os.umask(_UMASK)  # read, not changed: files get the mode the user's umask gives any new file


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w") -> Iterator[IO]:
    """Write to a temporary file beside ``path``, then rename it over ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=f"{TEMPORARY_PREFIX}{path.name}.", suffix=".tmp"
    )
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp's 0600 would keep shared results private
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def atomic_savez(path: Path, **arrays) -> None:
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def remove_stale_temporaries(folder: Path) -> None:
    """Delete the temporary files that okbc's writes interrupted by a crash left behind (its
    own prefix only: a user's ``.notes.tmp`` is not okbc's)."""
    for tmp in Path(folder).glob(f"{TEMPORARY_PREFIX}*.tmp"):
        tmp.unlink(missing_ok=True)
