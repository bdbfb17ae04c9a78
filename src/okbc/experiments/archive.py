"""A results folder's finished units as plain archives, to commit, copy or publish beside a
report: packed a part at a time (each holds only what earlier parts lack), unpacked into a
folder that a sweep or the benchmark then resumes from.

Archive folder layout::

    ARCHIVE/part-001.tar.xz   the folder's sealed units and its own files (sweep.json or
                              benchmark.json, invocations.json), as of one `pack`
    ARCHIVE/part-001.json     that part's manifest: the archive's SHA-256 and every file's

An archive is read as untrusted input: a part is used only if it matches its manifest, holds
regular files under the names a results folder has and no others, and every file matches its
digest, all checked before anything is written. What a unit says it holds is then checked by
the command that reads it (:func:`okbc.experiments.sweep.read_unit`): a unit made by other code
or edited is run again, never used.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import sys
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from okbc._io import (
    FileRefusedError,
    atomic_open,
    read_bytes,
    read_json,
    remove_stale_temporaries,
)
from okbc.experiments.config import Experiment
from okbc.experiments.progress import say
from okbc.experiments.runner import hold_folders

FORMAT = 1
# A results folder's own files, and its units (a seal and its records, the seal written last).
FOLDER_NAMES = ("benchmark.json", "sweep.json", "invocations.json")
UNIT_NAME = re.compile(r"units/[0-9a-f]{16}\.(csv|json)")
MANIFEST_NAME = re.compile(r"part-(\d{3,})\.json")  # a part is its manifest's: written last
MAX_FILE_BYTES = 1 << 26  # what okbc reads from any one results file
MAX_PART_FILES = 1_000_000


@dataclass(frozen=True)
class Part:
    """One part of an archive: its archive file and the files it holds, by digest."""

    path: Path
    files: dict[str, str]  # name in the results folder -> SHA-256 of its bytes
    archive_sha256: str


def manifest_of(path: Path) -> Path:
    """part-001.tar.xz's manifest: part-001.json beside it."""
    return path.with_name(path.name.removesuffix(".tar.xz") + ".json")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _allowed(name: str) -> bool:
    return name in FOLDER_NAMES or UNIT_NAME.fullmatch(name) is not None


def parts(archive: Path) -> list[Part]:
    """The parts of ``archive`` in order, each manifest checked (not yet the archives)."""
    if not archive.is_dir():
        return []
    found = []
    for path in archive.iterdir():
        match = MANIFEST_NAME.fullmatch(path.name)
        if match:
            found.append((int(match.group(1)), path.with_suffix(".tar.xz")))
    found.sort()
    numbers = [n for n, _ in found]
    if numbers != list(range(1, len(found) + 1)):
        raise ValueError(
            f"{archive}: its parts are numbered {numbers}; expected 1 to {len(found)}, none "
            "missing (a missing part loses its units)"
        )
    return [_read_manifest(path) for _, path in found]


def _read_manifest(path: Path) -> Part:
    manifest_path = manifest_of(path)
    try:
        manifest = read_json(manifest_path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}'s manifest cannot be read ({exc})") from exc
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if (
        not isinstance(manifest, dict)
        or manifest.get("format") != FORMAT
        or not _is_digest(manifest.get("archive_sha256"))
        or not isinstance(files, dict)
        or len(files) > MAX_PART_FILES
        or not all(_allowed(name) and _is_digest(d) for name, d in files.items())
    ):
        raise ValueError(
            f"{manifest_path} is not an okbc archive manifest: expected format {FORMAT}, "
            "archive_sha256 and files (a results folder's file names, each with its SHA-256)"
        )
    return Part(path, files, manifest["archive_sha256"])


def is_seal(name: str) -> bool:
    """Whether the results folder's file ``name`` is a unit's seal (its JSON)."""
    return name.startswith("units/") and name.endswith(".json")


def _in_write_order(names) -> list[str]:
    """Every seal after every record, as the runner writes a unit: a write cut short leaves
    records without a seal, which are run again."""
    return sorted(names, key=lambda name: (is_seal(name), name))


def _is_digest(value: object) -> bool:
    return isinstance(value, str) and re.fullmatch(r"[0-9a-f]{64}", value) is not None


def _sealed_units(folder: Path) -> Iterator[tuple[str, bytes]]:
    """The units of ``folder`` that are finished: a seal that is JSON and a CSV matching it
    (a unit being written, or one whose CSV was edited, is left out)."""
    for seal_path in sorted((folder / "units").glob("*.json")):
        name = f"units/{seal_path.name}"
        csv_path = seal_path.with_suffix(".csv")
        if not UNIT_NAME.fullmatch(name):
            continue
        try:
            seal_bytes = read_bytes(seal_path, MAX_FILE_BYTES)
            seal = json.loads(seal_bytes)
            records = read_bytes(csv_path, MAX_FILE_BYTES)
        except (OSError, ValueError):
            continue
        if isinstance(seal, dict) and seal.get("csv_sha256") == _sha256(records):
            yield f"units/{csv_path.name}", records
            yield name, seal_bytes


def pack(folder: Path, archive: Path, stream=sys.stderr) -> Part | None:
    """Add a part to ``archive`` holding what ``folder`` has that the earlier parts lack (its
    sealed units, its own files as they are now); None if there is nothing new. ``folder``
    may be in use: only finished units are read. ``stream``: where progress goes (None:
    nowhere)."""
    folder, archive = Path(folder), Path(archive)
    if not any((folder / name).is_file() for name in FOLDER_NAMES[:2]):
        raise ValueError(
            f"{folder} is not a sweep or benchmark results folder (it has no sweep.json or "
            "benchmark.json)"
        )
    earlier = parts(archive)
    packed: dict[str, str] = {}
    for part in earlier:
        packed.update(part.files)
    new: dict[str, bytes] = {}
    for name in FOLDER_NAMES:
        path = folder / name
        if path.is_file():
            new[name] = read_bytes(path, MAX_FILE_BYTES)
    new.update(_sealed_units(folder))
    new = {n: data for n, data in new.items() if packed.get(n) != _sha256(data)}
    if not new:
        return None
    path = archive / f"part-{len(earlier) + 1:03d}.tar.xz"
    size = sum(len(data) for data in new.values())
    say(stream, f"{path}: compressing {len(new):,} files ({size / 2**20:,.1f} MB)")
    names = _in_write_order(new)
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:xz", preset=9) as tar:
        for name in names:
            info = tarfile.TarInfo(name)  # no owner, time or mode: the same files, the same bytes
            info.size, info.mode = len(new[name]), 0o644
            tar.addfile(info, io.BytesIO(new[name]))
    data = buffer.getvalue()
    files = {name: _sha256(new[name]) for name in names}
    manifest = {"format": FORMAT, "archive_sha256": _sha256(data), "files": files}
    archive.mkdir(parents=True, exist_ok=True)
    part = Part(path, files, manifest["archive_sha256"])
    with atomic_open(path, "wb") as f:
        f.write(data)
    with atomic_open(manifest_of(path)) as f:  # last: a part without its manifest is not one
        f.write(json.dumps(manifest, indent=0) + "\n")
    return part


def _contents(part: Part) -> dict[str, bytes]:
    """Every file of ``part``, checked against its manifest."""
    try:
        data = read_bytes(part.path, 1 << 31)
    except (OSError, FileRefusedError) as exc:
        raise ValueError(f"{part.path} cannot be read ({exc})") from exc
    if _sha256(data) != part.archive_sha256:
        raise ValueError(
            f"{part.path} does not match its manifest's SHA-256 (truncated, edited or "
            "replaced); restore it, or remove it and every later part with their manifests"
        )
    files: dict[str, bytes] = {}
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:xz") as tar:
            for member in tar:
                if not member.isreg() or not _allowed(member.name) or member.name in files:
                    raise ValueError(
                        f"{part.path} holds {member.name!r:.80}, which is not a results "
                        "folder's file (a regular file named as sweep.json, benchmark.json, "
                        "invocations.json or units/<16 hex digits>.csv|json), or holds it twice"
                    )
                if member.size > MAX_FILE_BYTES:
                    raise ValueError(f"{part.path}: {member.name} is larger than okbc reads")
                files[member.name] = tar.extractfile(member).read()
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise ValueError(f"{part.path} is not a readable archive ({exc})") from exc
    digests = {name: _sha256(content) for name, content in files.items()}
    if digests != part.files:
        raise ValueError(f"{part.path}'s files do not match its manifest")
    return files


@dataclass(frozen=True)
class Unpacked:
    written: int  # files written into the folder
    kept: int  # files the folder had already, as the archive holds them
    differing: list[str]  # files the folder holds otherwise: left as they are
    units: int  # units in the archive
    other_code: int  # of those, made by other okbc code (or unreadable): they will run again


def _made_by_other_code(seals: list[bytes]) -> int:
    """How many of these unit seals name code other than this okbc's for their experiment
    (what a sweep or benchmark would run again)."""
    codes: dict[str, str | None] = {}
    other = 0
    for data in seals:
        try:
            seal = json.loads(data)
            key = json.dumps(seal["experiment"], sort_keys=True)
            if key not in codes:
                try:
                    codes[key] = Experiment.from_dict(seal["experiment"]).learning_code()
                except (ValueError, TypeError, KeyError):
                    codes[key] = None  # not an experiment this okbc can build
            other += codes[key] is None or seal.get("code") != codes[key]
        except (ValueError, TypeError, KeyError):
            other += 1
    return other


def unpack(archive: Path, folder: Path, stream=sys.stderr) -> Unpacked:
    """Restore ``archive`` into ``folder``: every part checked first, then each file the
    folder lacks written (a later part's over an earlier's); the folder's own files are never
    replaced. Holds the folder, as a command writing results there does. ``stream``: where
    progress goes (None: nowhere)."""
    archive, folder = Path(archive), Path(folder)
    found = parts(archive)
    if not found:
        raise ValueError(f"{archive} holds no okbc archive (part-001.tar.xz and its manifest)")
    final: dict[str, bytes] = {}
    for part in found:
        say(stream, f"{part.path}: checking {len(part.files):,} files")
        final.update(_contents(part))
    written, kept, differing = 0, 0, []
    with hold_folders([folder]):
        (folder / "units").mkdir(exist_ok=True)
        remove_stale_temporaries(folder / "units")
        for name in _in_write_order(final):
            path = folder / name
            if path.exists() or path.is_symlink():
                try:
                    same = read_bytes(path, MAX_FILE_BYTES) == final[name]
                except (OSError, ValueError):
                    same = False
                kept += same
                if not same:
                    differing.append(name)
                continue
            with atomic_open(path, "wb") as f:
                f.write(final[name])
            written += 1
    seals = [data for name, data in final.items() if is_seal(name)]
    return Unpacked(written, kept, differing, len(seals), _made_by_other_code(seals))
