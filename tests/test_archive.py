"""Archives of results folders: a sweep resumes from an unpacked archive with nothing to redo,
parts hold only what is new, and a crafted, truncated or incomplete archive writes nothing."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import pytest

from okbc.cli import main
from okbc.experiments import archive
from okbc.experiments.sweep import Sweep, run_sweep, unit_state

SWEEP = Sweep(
    base={
        "task": "mountain_car",
        "basis": "fourier",
        "episodes": 2,
        "settings": {"max_steps": 300},
    },
    grid={"alpha": [0.001, 0.002]},
    seeds=2,
)


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("swept")
    run_sweep(SWEEP, out, workers=1, stream=None)
    return out


def files_of(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in folder.rglob("*")
        if p.is_file() and not p.name.startswith(".okbc")
    }


def test_a_sweep_resumes_from_an_unpacked_archive_with_nothing_to_run(swept, tmp_path):
    part = archive.pack(swept, tmp_path / "archive")
    assert part is not None and part.path.name == "part-001.tar.xz"
    assert sum(n.startswith("units/") for n in part.files) == 2 * len(SWEEP.units())
    restored = tmp_path / "restored"
    done = archive.unpack(tmp_path / "archive", restored)
    assert (done.written, done.kept, done.differing) == (len(part.files), 0, [])
    assert (done.units, done.other_code) == (len(SWEEP.units()), 0)
    before = files_of(swept)
    assert {n: b for n, b in files_of(restored).items() if n in before} == {
        n: b for n, b in before.items() if n != "summary.csv"
    }
    assert all(unit_state(restored, u) == "done" for u in SWEEP.units())
    written = {p: p.stat().st_mtime_ns for p in (restored / "units").iterdir()}
    run_sweep(SWEEP, restored, workers=1, stream=None)  # nothing to run: the summary only
    assert {p: p.stat().st_mtime_ns for p in (restored / "units").iterdir()} == written
    assert files_of(restored)["summary.csv"] == before["summary.csv"]


def test_a_second_part_holds_only_what_is_new_and_an_unfinished_unit_is_left_out(swept, tmp_path):
    folder = tmp_path / "folder"
    archive.unpack(archive.pack(swept, tmp_path / "a").path.parent, folder)
    assert archive.pack(folder, tmp_path / "a") is None  # nothing new
    # A unit being written (records, no seal yet) and one whose records were edited.
    (folder / "units" / "0123456789abcdef.csv").write_text("run,episode\n")
    edited = sorted((folder / "units").glob("*.csv"))[1]
    edited.write_bytes(edited.read_bytes() + b"\n")
    (folder / "invocations.json").write_text("[]\n")
    part = archive.pack(folder, tmp_path / "a")
    assert part.path.name == "part-002.tar.xz"
    assert set(part.files) == {"invocations.json"}
    # Unpacked, the later part's file wins; nothing is missing.
    done = archive.unpack(tmp_path / "a", tmp_path / "again")
    assert (tmp_path / "again" / "invocations.json").read_text() == "[]\n"
    assert done.written == len(archive.parts(tmp_path / "a")[0].files) + 1


def test_unpack_counts_the_units_this_okbc_would_run_again(swept, tmp_path, capsys):
    folder = tmp_path / "folder"
    shutil.copytree(swept, folder)
    seal_path = sorted((folder / "units").glob("*.json"))[0]
    seal = json.loads(seal_path.read_text())
    seal["code"] = "0" * 16  # as another version of okbc would have sealed it
    seal_path.write_text(json.dumps(seal))
    archive.pack(folder, tmp_path / "a", stream=None)
    done = archive.unpack(tmp_path / "a", tmp_path / "restored", stream=None)
    assert (done.units, done.other_code) == (len(SWEEP.units()), 1)
    states = [unit_state(tmp_path / "restored", u) for u in SWEEP.units()]
    assert sorted(states) == ["done"] * 3 + ["stale"]
    assert main(["archive", "unpack", "--quiet", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "1 of its 4 units were made by other okbc code" in capsys.readouterr().out


def test_unpack_never_replaces_a_file_the_folder_has(swept, tmp_path):
    archive.pack(swept, tmp_path / "a")
    folder = tmp_path / "folder"
    (folder / "units").mkdir(parents=True)
    seal = sorted(swept.glob("units/*.json"))[0]
    (folder / "units" / seal.name).write_text("mine\n")
    done = archive.unpack(tmp_path / "a", folder)
    assert done.differing == [f"units/{seal.name}"]
    assert (folder / "units" / seal.name).read_text() == "mine\n"
    assert archive.unpack(tmp_path / "a", folder).written == 0  # all there now


def _craft(path: Path, members: dict[str, bytes], link: str | None = None) -> None:
    """A part holding ``members`` (and a symbolic link named ``link``) with a manifest that
    matches it: only the archive's own checks can refuse it."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:xz") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        if link:
            info = tarfile.TarInfo(link)
            info.type, info.linkname = tarfile.SYMTYPE, "/etc/passwd"
            tar.addfile(info)
    data = buffer.getvalue()
    path.mkdir(parents=True, exist_ok=True)
    (path / "part-001.tar.xz").write_bytes(data)
    manifest = {
        "format": 1,
        "archive_sha256": archive._sha256(data),
        "files": {n: archive._sha256(d) for n, d in members.items() if archive._allowed(n)},
    }
    (path / "part-001.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize(
    "members, link, error",
    [
        ({"../escape.csv": b"x"}, None, "not a results folder's file"),
        ({"/tmp/absolute.json": b"x"}, None, "not a results folder's file"),
        ({"units/notahexname.csv": b"x"}, None, "not a results folder's file"),
        ({"sweep.json": b"{}"}, "units/0123456789abcdef.csv", "not a results folder's file"),
    ],
)
def test_a_crafted_part_writes_nothing(tmp_path, members, link, error):
    _craft(tmp_path / "a", {"units/0123456789abcdef.json": b"{}", **members}, link)
    with pytest.raises(ValueError, match=error):
        archive.unpack(tmp_path / "a", tmp_path / "folder")
    assert not (tmp_path / "folder").exists()
    assert not (tmp_path / "escape.csv").exists()


def test_a_damaged_or_incomplete_archive_is_refused_before_any_write(swept, tmp_path):
    a = tmp_path / "a"
    part = archive.pack(swept, a)
    data = part.path.read_bytes()
    cases = {
        "truncated": lambda: part.path.write_bytes(data[: len(data) // 2]),
        "manifest": lambda: archive.manifest_of(part.path).write_text('{"format": 1}'),
        "numbering": lambda: archive.manifest_of(part.path).rename(a / "part-002.json"),
    }
    errors = {
        "truncated": "does not match its manifest's SHA-256",
        "manifest": "is not an okbc archive manifest",
        "numbering": r"numbered \[2\]",
    }
    manifest = archive.manifest_of(part.path).read_bytes()
    for case, damage in cases.items():
        damage()
        with pytest.raises(ValueError, match=errors[case]):
            archive.unpack(a, tmp_path / case)
        assert not (tmp_path / case).exists(), case
        for stray in a.glob("part-*"):
            stray.unlink()
        part.path.write_bytes(data)
        archive.manifest_of(part.path).write_bytes(manifest)
    # A manifest that lists a file the part lacks (its digest matching a crafted archive).
    files = json.loads(manifest)["files"]
    _craft(a, {n: b"" for n in list(files)[:1]})
    listed = json.loads(archive.manifest_of(part.path).read_text())
    listed["files"]["units/ffffffffffffffff.csv"] = "0" * 64
    archive.manifest_of(part.path).write_text(json.dumps(listed))
    with pytest.raises(ValueError, match="do not match its manifest"):
        archive.unpack(a, tmp_path / "listed")


def test_pack_refuses_a_folder_that_is_not_a_sweep_or_benchmark(tmp_path):
    with pytest.raises(ValueError, match="not a sweep or benchmark results folder"):
        archive.pack(tmp_path, tmp_path / "a")


def test_cli_packs_and_unpacks_and_names_a_bad_archive(swept, tmp_path, capsys):
    assert main(["archive", "pack", str(swept), str(tmp_path / "a")]) == 0
    assert "part-001.tar.xz: 4 units, 9 files" in capsys.readouterr().out
    assert main(["archive", "pack", str(swept), str(tmp_path / "a")]) == 0
    assert "already holds every finished unit" in capsys.readouterr().out
    assert main(["archive", "unpack", str(tmp_path / "a"), str(tmp_path / "r")]) == 0
    assert "9 files restored, 0 there already" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        main(["archive", "unpack", str(tmp_path / "nothing"), str(tmp_path / "r")])
    assert exit_.value.code == 2
    assert "holds no okbc archive" in capsys.readouterr().err
