"""The saved agent file, read as untrusted input.

A file is a zip (``.npz``) of ``.npy`` members: ``meta`` (the settings, as JSON text) and the
arrays the agent learns. It is checked from the outside in, so that nothing a crafted file says
is obeyed before it is known to fit: the zip's directory first (a regular file, no member okbc
does not write, none twice), then ``meta`` (at most :data:`MAX_META_BYTES`, its fields), then,
once the settings say which arrays the agent has and how large its capacity may be, every
member's declared size and ``.npy`` header, and only then the data.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from okbc import _io
from okbc.bases.base import MAX_ACTIONS, MAX_DIMS, check_spans
from okbc.validation import INT64_MAX, MAX_COUNT, MemoryLimitError, check_memory, check_numbers

FILE_FORMAT = "okbc.agent/1"
# meta is a few kB (the env's generator state is the largest part); a .npy header is at most
# 65,535 bytes plus its preamble.
MAX_META_BYTES = 1 << 20
MAX_HEADER_BYTES = (1 << 16) + 12
_META_TYPES = {
    "format": str,
    "learner": str,
    "params": dict,
    "basis": dict,
    "n_features": int,
    "n_actions": int,
    "lo": list,
    "high": list,
    "episodes_done": int,
}
_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}
_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError, KeyError)

# name -> (shape, dtype) of every array a file holds, for a given capacity.
Layout = dict[str, tuple[tuple[int, ...], np.dtype]]


def current_prior(meta: dict, prior_value: float | str, path: Path) -> float:
    """The prior a saved agent learns with next (meta's ``current_prior``; a file written
    before priors existed learned with its fixed prior, 0): a finite number, equal to a fixed
    ``prior_value``, or at least 0 for a running one (it starts at 0 and only rises)."""
    fixed = None if isinstance(prior_value, str) else prior_value
    value = meta.get("current_prior", 0.0 if fixed is None else fixed)
    if not isinstance(value, int | float) or isinstance(value, bool) or not np.isfinite(value):
        raise AgentFileError(
            f"{path}: meta current_prior must be a finite number, got {value!r:.80}"
        )
    if fixed is not None and value != fixed:
        raise AgentFileError(
            f"{path}: meta current_prior={value!r} differs from the fixed prior_value={fixed!r}"
        )
    if fixed is None and value < 0:
        raise AgentFileError(
            f"{path}: meta current_prior={value!r} is below 0; a running prior "
            f"({prior_value!r}) starts at 0 and only rises"
        )
    return float(value)


class AgentFileError(ValueError):
    """A saved agent file that okbc refuses to read: it names the file and the bad field."""


class AgentArchive:
    """An agent file with its zip directory read and checked; nothing decompressed yet."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._file = _io.open_regular(path)
            self._zip = zipfile.ZipFile(self._file)
            infos = self._zip.infolist()
        except FileNotFoundError:
            raise
        except _ERRORS as exc:
            self.close()
            raise AgentFileError(f"{path} is not a readable okbc agent file ({exc})") from exc
        names = [info.filename for info in infos]
        odd = sorted({n for n in names if names.count(n) > 1 or not n.endswith(".npy")})
        if odd:
            self.close()
            raise AgentFileError(f"{path}: members {odd[:5]} are not one .npy array each")
        self.members = {info.filename.removesuffix(".npy"): info for info in infos}
        if "meta" not in self.members:
            self.close()
            raise AgentFileError(f"{path} is not an okbc agent file (it has no meta)")

    def __enter__(self) -> AgentArchive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for handle in (getattr(self, "_zip", None), getattr(self, "_file", None)):
            if handle is not None:
                handle.close()

    def error(self, message: str) -> AgentFileError:
        return AgentFileError(f"{self.path}: {message}")

    # -- meta ----------------------------------------------------------------------------------

    def meta(self) -> dict:
        """The settings, every field checked for its type and range."""
        if self.members["meta"].file_size > MAX_META_BYTES:
            raise self.error(
                f"meta claims {self.members['meta'].file_size:,} bytes, more than "
                f"{MAX_META_BYTES:,}"
            )
        text = self._read("meta", ((), None))
        if text.dtype.kind != "U":
            raise self.error(f"meta must be text, got {text.dtype}")
        try:
            meta = _io.parse_json(str(text), "meta")
        except ValueError as exc:
            raise self.error(str(exc)) from None
        if not isinstance(meta, dict) or meta.get("format") != FILE_FORMAT:
            raise AgentFileError(
                f"{self.path} is not an okbc agent file (expected format {FILE_FORMAT})"
            )
        for field, kind in _META_TYPES.items():
            value = meta.get(field)
            if not isinstance(value, kind) or isinstance(value, bool):
                raise self.error(
                    f"meta field {field!r} must be a {kind.__name__}, got {value!r:.80}"
                )
        limits = (("n_features", 0, INT64_MAX), ("n_actions", 1, MAX_ACTIONS))
        for field, low, high in (*limits, ("episodes_done", 0, MAX_COUNT)):
            if not low <= meta[field] <= high:
                raise self.error(
                    f"meta field {field!r} must be in [{low}, {high}], got {meta[field]}"
                )
        if len(meta["lo"]) > MAX_DIMS:
            raise self.error(
                f"meta lo/high have {len(meta['lo'])} dimensions, more than {MAX_DIMS}"
            )
        try:
            bounds = check_numbers("meta lo/high", [meta["lo"], meta["high"]])
            if bounds.ndim != 2 or bounds.shape[1] < 1:
                raise ValueError(f"they must be two lists of one number per dimension: {bounds}")
            check_spans("meta lo/high", bounds[0], bounds[1])
        except (TypeError, ValueError) as exc:
            raise self.error(f"meta lo/high cannot scale states: {exc}") from None
        basis = meta["basis"]
        if not isinstance(basis.get("name"), str) or not isinstance(basis.get("params"), dict):
            raise self.error("meta field 'basis' must hold a name and params")
        return meta

    # -- arrays --------------------------------------------------------------------------------

    def arrays(
        self,
        layout_at: Callable[[int], Layout],
        capacities: tuple[int, int],
        trim: Callable[[str, np.ndarray], np.ndarray] | None = None,
    ) -> dict:
        """Every array, refused unless it is one ``layout_at(capacity)`` names, with its
        shape and dtype, for a capacity in ``capacities`` (low, high); each passed through
        ``trim(name, array)`` as soon as it is read (a basis drops its padding there, so that
        the padded arrays never coexist). Declared sizes are
        checked against the largest capacity before anything is decompressed, headers
        against the file's own capacity (the length of ``w``) before any data is read."""
        low, high = capacities
        largest = layout_at(high)
        names = set(self.members) - {"meta"}
        unknown, missing = sorted(names - set(largest)), sorted(set(largest) - names)
        if unknown:
            raise self.error(f"members {unknown[:5]} are not arrays an agent of these settings has")
        if missing:
            raise AgentFileError(f"{self.path} is an incomplete okbc agent file: missing {missing}")
        for name, (shape, dtype) in largest.items():
            most = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize + MAX_HEADER_BYTES
            if self.members[name].file_size > most:
                raise self.error(
                    f"array {name!r} claims {self.members[name].file_size:,} bytes, more than "
                    f"the {most:,} its settings allow"
                )
        headers = {name: self._header(name) for name in largest}
        w_shape = headers["w"][0]
        capacity = w_shape[0] if len(w_shape) == 1 else -1
        if not low <= capacity <= high:
            raise self.error(
                f"array 'w' has shape {w_shape}; its length, the capacity, must be in "
                f"[{low}, {high}] for these settings"
            )
        try:
            layout = layout_at(capacity)
        except ValueError as exc:
            raise self.error(str(exc)) from exc
        try:
            check_memory(
                "its arrays",
                sum(int(np.prod(shape)) * dtype.itemsize for shape, dtype in layout.values()),
                "it cannot be loaded on this machine",
            )
        except MemoryLimitError as exc:
            raise self.error(str(exc)) from None
        for name, expected in layout.items():
            if headers[name] != expected:
                (shape, dtype), (got_shape, got_dtype) = expected, headers[name]
                raise self.error(
                    f"array {name!r} must be {dtype} of shape {shape} for a capacity of "
                    f"{capacity}, got {got_dtype} {got_shape}"
                )
        arrays = {}
        for name in layout:
            arrays[name] = self._read(name, layout[name])
            if trim is not None:
                try:
                    arrays[name] = trim(name, arrays[name])
                except ValueError as exc:
                    raise self.error(str(exc)) from exc
        return arrays

    def _header(self, name: str) -> tuple[tuple[int, ...], np.dtype]:
        try:
            with self._zip.open(self.members[name]) as f:
                version = np.lib.format.read_magic(f)
                read_header = _HEADER_READERS.get(version)
                if read_header is None:
                    raise ValueError(f".npy format {version}")
                shape, fortran, dtype = read_header(f)
        except _ERRORS as exc:
            raise self.error(f"array {name!r} has no readable .npy header ({exc})") from exc
        if fortran or dtype.hasobject:
            raise self.error(f"array {name!r} must be a C-ordered array of numbers")
        return tuple(shape), dtype

    def _read(self, name: str, expected) -> np.ndarray:
        try:
            with self._zip.open(self.members[name]) as f:
                array = np.lib.format.read_array(f, allow_pickle=False)
        except _ERRORS as exc:
            raise self.error(f"array {name!r} is unreadable ({exc})") from exc
        shape, dtype = expected
        if array.shape != shape or (dtype is not None and array.dtype != dtype):
            raise self.error(f"array {name!r} must be {dtype} of shape {shape}")
        return array
