"""Files okbc writes and reads.

Writes are atomic: a reader (or a crash) sees the old file or the new one, never half of one.
Reads trust nothing: okbc reads only regular files (a FIFO would block, ``/dev/zero`` never
ends), of a bounded size, and JSON or TOML nested at most :data:`MAX_DEPTH` deep; anything else
is a :class:`FileRefusedError` or a ``ValueError`` naming the file, before it is parsed.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import stat
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

# The most bytes okbc reads from one results, config or seal file: a run's CSV at the most
# episodes a run may have (okbc.experiments.config.MAX_EPISODES) is about 15 MB.
MAX_READ_BYTES = 1 << 26
# The deepest nesting of lists and tables okbc accepts in JSON or TOML (its own files nest 6).
MAX_DEPTH = 32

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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # a write's errors name no file
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise


def rewrite_in_place(path: Path, text: str) -> None:
    """Overwrite ``path`` with ``text`` padded with spaces to the file's length, in the blocks
    it already has: the way to update a file, written with room to spare, on a full disk
    (where :func:`atomic_open` cannot create its temporary file). Not atomic: for a few bytes,
    after an atomic write failed."""
    data = text.encode()
    with open(path, "r+b") as f:
        size = os.fstat(f.fileno()).st_size
        if len(data) > size:
            raise OSError(errno.ENOSPC, "no room to rewrite it in place", str(path))
        f.write(data + b" " * (size - len(data)))
        f.flush()
        os.fsync(f.fileno())


def atomic_write_text(path: Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def available_memory() -> int | None:
    """Bytes this process may still allocate: the kernel's estimate of available memory
    (``MemAvailable``), or the room left under a cgroup's limit if that is less; None where
    neither can be read (not Linux)."""
    known = []
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                known.append(int(line.split()[1]) * 1024)
    with contextlib.suppress(OSError, ValueError):
        cgroup = Path("/sys/fs/cgroup")
        limit = (cgroup / "memory.max").read_text().strip()
        if limit != "max":
            known.append(int(limit) - int((cgroup / "memory.current").read_text()))
    return min(known) if known else None


def atomic_savez(path: Path, **arrays) -> None:
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def remove_stale_temporaries(folder: Path) -> None:
    """Delete the temporary files that okbc's writes interrupted by a crash left behind (its
    own prefix only: a user's ``.notes.tmp`` is not okbc's)."""
    for tmp in Path(folder).glob(f"{TEMPORARY_PREFIX}*.tmp"):
        tmp.unlink(missing_ok=True)


class FileRefusedError(ValueError):
    """A file okbc will not read: not a regular file, or larger than okbc reads for it."""


_SPECIAL_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _open_regular(path: Path) -> int:
    """A descriptor of ``path`` opened for reading, if it is a regular file (``O_NONBLOCK``:
    opening a FIFO returns at once instead of waiting for a writer)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((k for test, k in _SPECIAL_KINDS if test(mode)), "a special file")
        raise FileRefusedError(f"{path} is {kind}, not a regular file; okbc reads only those")
    return fd


def open_regular(path: str | os.PathLike) -> IO[bytes]:
    """``path`` opened for binary reading, refused unless it is a regular file."""
    return os.fdopen(_open_regular(Path(path)), "rb")


def read_bytes(path: str | os.PathLike, limit: int = MAX_READ_BYTES) -> bytes:
    """The contents of the regular file ``path``, refused if it holds more than ``limit``
    bytes (checked before reading, and again while reading: the file may grow)."""
    with open_regular(path) as f:
        size = os.fstat(f.fileno()).st_size
        data = f.read(limit + 1) if size <= limit else b""
    if size > limit or len(data) > limit:
        raise FileRefusedError(
            f"{path} holds {max(size, len(data)):,} bytes, more than the {limit:,} okbc reads "
            "from such a file"
        )
    return data


def read_text(path: str | os.PathLike, limit: int = MAX_READ_BYTES) -> str:
    """:func:`read_bytes` as UTF-8 text (a ``ValueError`` naming the file if it is not)."""
    try:
        return read_bytes(path, limit).decode()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not UTF-8 text ({exc})") from exc


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of the regular file ``path``, read in blocks (any size)."""
    with open_regular(path) as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


class NestingError(ValueError):
    """JSON or TOML nested deeper than :data:`MAX_DEPTH`."""


def check_depth(value: Any, what: str, limit: int = MAX_DEPTH) -> Any:
    """``value`` if its lists and tables nest at most ``limit`` deep, else a ValueError."""
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth > limit:
                raise NestingError(f"{what} nests lists or tables more than {limit} deep")
            children = item.values() if isinstance(item, dict) else item
            stack.extend((child, depth + 1) for child in children)
    return value


def parse_json(text: str | bytes, what: str) -> Any:
    """JSON ``text`` as Python data, nested at most :data:`MAX_DEPTH` deep; a ValueError
    naming ``what`` otherwise."""
    try:
        value = json.loads(text)
    except RecursionError:
        raise NestingError(f"{what} nests lists or tables more than {MAX_DEPTH} deep") from None
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError, an int of > 4,300 digits
        raise ValueError(f"{what} is not valid JSON for okbc ({exc})") from exc
    return check_depth(value, what)


def parse_toml(text: str, what: str) -> dict[str, Any]:
    """TOML ``text`` as a table, nested at most :data:`MAX_DEPTH` deep; a ValueError naming
    ``what`` otherwise."""
    try:
        value = tomllib.loads(text)
    except RecursionError:
        raise NestingError(f"{what} nests lists or tables more than {MAX_DEPTH} deep") from None
    except ValueError as exc:  # TOMLDecodeError, an int of more than 4,300 digits
        raise ValueError(f"{what} is not valid TOML for okbc ({exc})") from exc
    return check_depth(value, what)


def read_json(path: str | os.PathLike) -> Any:
    """The JSON file ``path``, read and parsed within okbc's limits."""
    return parse_json(read_text(path), str(path))


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """The TOML file ``path``, read and parsed within okbc's limits."""
    return parse_toml(read_text(path), str(path))


class DisplayStream:
    """A text stream for displays (progress bars and lines) that can never fail the work: the
    first write or flush that raises (stderr closed, a full disk, ``2>/dev/full``, a closed
    pipe) drops the display silently, since there is nowhere left to say so, and every later
    call does nothing."""

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream
        self.dropped = False

    @classmethod
    def of(cls, stream: IO[str] | DisplayStream) -> DisplayStream:
        """``stream`` as a display: itself if it is one already, so that a display dropped
        once stays dropped for every line written through it."""
        return stream if isinstance(stream, DisplayStream) else cls(stream)

    def write(self, text: str) -> int:
        if not self.dropped:
            try:
                self._stream.write(text)
            except (OSError, ValueError, AttributeError):  # closed, or no stderr at all
                self.dropped = True
        return len(text)

    def flush(self) -> None:
        if not self.dropped:
            try:
                self._stream.flush()
            except (OSError, ValueError, AttributeError):
                self.dropped = True

    def isatty(self) -> bool:
        try:
            return not self.dropped and self._stream.isatty()
        except (OSError, ValueError, AttributeError):
            return False

    @property
    def encoding(self) -> str:
        return getattr(self._stream, "encoding", None) or "utf-8"
