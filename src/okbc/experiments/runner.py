"""Running an experiment: runs in parallel, results on disk, atomically, resumable.

Folder layout::

    OUT/config.json              the experiment, every setting it resolves to (defaults
                                 included), okbc's version and source revision
    OUT/runs/run-0003.csv        per-episode records of run 3, written when the run ends
    OUT/runs/run-0003.agent.npz  the agent at the end of run 3 (okbc.agents.load reads it)
    OUT/runs/run-0003.sha256     SHA-256 of run 3's two files and of config.json, written last
    OUT/episodes.csv             all runs' records, written when every run has ended

A run whose TD error diverges (:class:`okbc.agents.DivergenceError`) is a result, not a crash:
its CSV keeps the episodes it completed, and the rest have ``nan`` records; statistics count
it as diverged (see :mod:`okbc.experiments.results`).

Every file is written to a temporary name and renamed. Running the same experiment into the
same folder again skips the runs whose files match their checksums and completes the rest (a
run whose files were edited, truncated or deleted is run again, and the command says so); each
run depends only on its own seed, so the results equal those of an uninterrupted run. Reading
results back (:func:`collect`) verifies the same checksums, and a folder whose config.json was
edited after its runs were written is refused.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import filelock
import numpy as np

import okbc
from okbc._io import (
    FileRefusedError,
    atomic_write_text,
    file_digest,
    read_bytes,
    read_json,
    read_text,
    remove_stale_temporaries,
)
from okbc.agents import DivergenceError, LinearAgent
from okbc.agents.base import RECORD_KEYS
from okbc.experiments import _pool
from okbc.experiments.config import Experiment, check_workers
from okbc.experiments.progress import DirectReports, Progress, drain, say

COLUMNS = ("run", *RECORD_KEYS)
# Columns written as integers (``nan`` once a run has diverged); the rest as floats.
_INTEGER_COLUMNS = frozenset({"run", "episode", "steps", "truncated", "basis_size"})
CHUNKS = 20  # progress reports per run


def source_revision() -> str:
    """The git commit okbc runs from (``-dirty`` if its source differs from it), or "unknown"."""
    root = Path(__file__).resolve().parents[3]

    def git(*args: str) -> str:
        result = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=10
        )
        return result.stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", "src")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("-dirty" if dirty.strip() else "")


def run_csv(out: Path, run: int) -> Path:
    return out / "runs" / f"run-{run:04d}.csv"


def agent_file(out: Path, run: int) -> Path:
    return out / "runs" / f"run-{run:04d}.agent.npz"


def checksum_file(out: Path, run: int) -> Path:
    return out / "runs" / f"run-{run:04d}.sha256"


def _digest(path: Path) -> str | None:
    """The file's SHA-256, or None if it is missing or not a regular file."""
    try:
        return file_digest(path)
    except (OSError, FileRefusedError):
        return None


def _digests(out: Path, run: int, records: bytes) -> dict[str, str | None]:
    """What seals run ``run``: the digests of its CSV (``records``, its bytes), its agent and
    config.json."""
    return {
        "csv": hashlib.sha256(records).hexdigest(),
        "agent": _digest(agent_file(out, run)),
        "config": _digest(out / "config.json"),
    }


def write_checksums(out: Path, run: int, records: bytes) -> None:
    """Seal a finished run, after its files are written; ``records``: its CSV's bytes."""
    atomic_write_text(checksum_file(out, run), json.dumps(_digests(out, run, records)) + "\n")


def _is_seal(sealed: object) -> bool:
    """Whether ``sealed`` is what :func:`write_checksums` writes: three SHA-256 digests (the
    agent's may be null: the run wrote no agent file)."""
    if not isinstance(sealed, dict) or set(sealed) != {"csv", "agent", "config"}:
        return False
    digests = [v for k, v in sealed.items() if not (k == "agent" and v is None)]
    return all(isinstance(v, str) and len(v) == 64 for v in digests)


def sealed_run(out: Path, run: int, episodes: int) -> dict[str, np.ndarray] | None:
    """Run ``run``'s records if it is sealed and its files match the seal, else None (never
    finished, a malformed seal, or edited, truncated, deleted or replaced by a special file
    since). Raises if config.json changed after the run was sealed: the folder no longer
    records what produced the runs."""
    try:
        sealed = read_json(checksum_file(out, run))
        records = read_bytes(run_csv(out, run))
    except (OSError, ValueError):
        return None
    if not _is_seal(sealed):
        return None
    now = _digests(out, run, records)
    if sealed["config"] != now["config"]:
        raise ValueError(
            f"{out / 'config.json'} was edited after run {run} was written, so it no longer "
            "records what produced the runs; restore it or start a new folder"
        )
    return parse_run(records, episodes) if sealed == now else None


# What a run's files may be found as, and what the command says of the runs it redoes.
RUN_STATES = {
    "done": None,
    "missing": None,
    "altered": "files are unfinished or do not match their checksums (edited, truncated, "
    "deleted, or replaced by something that is not a regular file)",
    "malformed": "seal file is not a seal okbc writes, so the run counts as unsealed",
}


def run_state(out: Path, run: int, episodes: int) -> str:
    """A key of :data:`RUN_STATES`: "done" (sealed and intact), "missing" (never started
    writing), "malformed" (a seal file okbc did not write) or "altered" (files changed since
    they were sealed, or a run stopped between its writes)."""
    if sealed_run(out, run, episodes) is not None:
        return "done"
    try:
        seal = read_json(checksum_file(out, run))
    except (OSError, ValueError):
        seal = None
    if seal is not None and not _is_seal(seal):
        return "malformed"
    files = (run_csv(out, run), agent_file(out, run), checksum_file(out, run))
    return "altered" if any(f.is_symlink() or f.exists() for f in files) else "missing"


def parse_run(data: bytes, episodes: int) -> dict[str, np.ndarray] | None:
    """A run's records from its CSV's bytes, or None when they are not a whole run."""
    try:
        rows = list(csv.DictReader(data.decode().splitlines()))
        if len(rows) != episodes or tuple(rows[0]) != COLUMNS:
            return None
        return {c: np.array([float(r[c]) for r in rows]) for c in COLUMNS}
    except (UnicodeDecodeError, ValueError, KeyError, IndexError):
        return None


def _cell(column: str, value: float) -> str:
    if np.isnan(value):
        return "nan"
    return str(int(value)) if column in _INTEGER_COLUMNS else repr(float(value))


def records_csv(run: int, records: dict[str, np.ndarray]) -> str:
    """One run's records (keyed by :data:`RECORD_KEYS`) as CSV text with :data:`COLUMNS`."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    rows = {"run": np.full(len(records["episode"]), run), **records}
    for i in range(len(records["episode"])):
        writer.writerow([_cell(c, rows[c][i]) for c in COLUMNS])
    return buffer.getvalue()


def learn_run(
    experiment: dict, run: int, progress=None
) -> tuple[LinearAgent, dict[str, np.ndarray]]:
    """Learn run ``run`` of an experiment; returns (agent, per-episode records).

    ``progress``, if given, receives ``(run, episodes, steps)`` every few episodes. A run that
    diverges stops there; its remaining episodes get ``nan`` records.
    """
    exp = Experiment.from_dict(experiment)
    agent = exp.build(run)
    every = max(1, exp.episodes // CHUNKS)
    parts, unreported = [], []
    for episode in range(exp.episodes):
        try:
            records = agent.learn(episodes=1)
        except DivergenceError:
            break
        parts.append(records)
        unreported.append(int(records["steps"][0]))
        if progress is not None and (len(unreported) == every or episode == exp.episodes - 1):
            progress.put((run, len(unreported), sum(unreported)))
            unreported = []
    merged = {
        k: np.concatenate([p[k] for p in parts]) if parts else np.zeros(0) for k in RECORD_KEYS
    }
    missing = exp.episodes - len(parts)
    if missing:
        merged = _pad_diverged(merged, missing)
        if progress is not None:
            progress.put((run, missing + len(unreported), sum(unreported)))
    return agent, merged


def _pad_diverged(records: dict[str, np.ndarray], missing: int) -> dict[str, np.ndarray]:
    start = len(records["episode"])
    pad = {"episode": np.arange(start, start + missing), "seconds": np.zeros(missing)}
    return {
        k: np.concatenate([v, pad.get(k, np.full(missing, np.nan))]) for k, v in records.items()
    }


def execute_run(experiment: dict, run: int, out: str, progress=None) -> int:
    """Learn one run and write its files; returns its total steps. Runs in a worker process."""
    agent, records = learn_run(experiment, run, progress)
    out_dir = Path(out)
    agent.save(agent_file(out_dir, run))
    text = records_csv(run, records)
    atomic_write_text(run_csv(out_dir, run), text)
    write_checksums(out_dir, run, text.encode())
    return int(np.nansum(records["steps"]))


FOLDER_FILES = {"experiment": "config.json", "sweep": "sweep.json", "benchmark": "benchmark.json"}


def claim_folder(
    out: Path,
    kind: str,
    content: dict,
    data: str,
    extra: dict | None = None,
    stale_seals: str | None = None,
) -> list[str]:
    """Make ``out`` hold this ``kind`` (a key of :data:`FOLDER_FILES`) of ``content``: write
    its file (with ``extra`` beside the content), or check that the one there holds the same
    content, so that a re-run resumes it and anything else is refused, as is a folder that
    holds another kind. Creates ``out/<data>`` and clears temporaries that a crash left.

    An ``extra`` that differs (what the content resolves to, the code that ran it) means the
    folder's results were made by other code or defaults: refused, or, given ``stale_seals``
    (a pattern under ``out/<data>``), those seals are removed first, so that every result is
    made again, and the file rewritten. Returns the keys of ``extra`` that differed."""
    path = out / FOLDER_FILES[kind]
    for other, name in FOLDER_FILES.items():
        if other != kind and ((out / name).exists() or (out / name).is_symlink()):
            raise ValueError(
                f"{out} holds {name} ({other} results), so it cannot hold {kind} results; "
                "choose another output folder"
            )
    content = json.loads(json.dumps(content))  # as it reads back
    extra = json.loads(json.dumps(extra or {}))
    changed: list[str] = []
    if path.exists() or path.is_symlink():
        try:
            record = read_json(path)
            stored = record[kind]
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path} is not an okbc {kind} file ({exc})") from exc
        if not isinstance(stored, dict):
            raise ValueError(f"{path} is not an okbc {kind} file: {kind} is {stored!r:.80}")
        if stored != content:
            differ = sorted(k for k in content if stored.get(k) != content[k])
            raise ValueError(
                f"{out} holds a different {kind} (differs in {', '.join(differ)}); "
                "choose another output folder or delete this one"
            )
        changed = sorted(k for k in extra if record.get(k) != extra[k])
        if changed and stale_seals is None:
            raise ValueError(
                f"{path}'s {', '.join(changed)} differ from what this okbc resolves the same "
                f"{kind} to (edited, or okbc's code or defaults changed); choose another "
                "output folder"
            )
        for seal in (out / data).glob(stale_seals) if changed else ():
            seal.unlink()  # first: a crash before the rewrite leaves unsealed results to redo
    if changed or not path.exists():
        record = {
            kind: content,
            **extra,
            "okbc_version": okbc.__version__,
            "source_revision": source_revision(),
        }
        atomic_write_text(path, json.dumps(record, indent=2) + "\n")
    (out / data).mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    remove_stale_temporaries(out / data)
    return changed


class UnfinishedResultsError(RuntimeError):
    """A results folder read back before all of its runs or units were finished and sealed."""


LOCK_FILE, HOLDER_FILE = ".okbc.lock", ".okbc.pid"


class FolderInUseError(OSError):
    """Another process holds the results folder."""


@contextlib.contextmanager
def hold_folders(folders: list[Path]) -> Iterator[None]:
    """Hold each results folder for this process alone (an OS lock on ``.okbc.lock``,
    released when the process ends, however it ends: a killed holder blocks no one), or a
    :class:`FolderInUseError` at once naming the process that holds one."""
    with contextlib.ExitStack() as stack:
        for folder in folders:
            folder.mkdir(parents=True, exist_ok=True)
            if (folder / LOCK_FILE).is_symlink():  # okbc never makes one: replaced, not followed
                (folder / LOCK_FILE).unlink()
            lock = filelock.FileLock(folder / LOCK_FILE, timeout=0, thread_local=False)
            try:
                stack.enter_context(lock)
            except filelock.Timeout:
                try:
                    holder = read_text(folder / HOLDER_FILE, 64).strip()
                except (OSError, ValueError):
                    holder = "unknown"
                raise FolderInUseError(
                    f"{folder} is in use by process {holder} (another okbc command writing "
                    "results there); wait for it to end, or choose another output folder"
                ) from None
            atomic_write_text(folder / HOLDER_FILE, f"{os.getpid()}\n")
        yield


def run_experiment(
    exp: Experiment, out: str | os.PathLike, workers: int | None = None, stream=sys.stderr
) -> dict[str, np.ndarray]:
    """Run (or finish) ``exp`` into ``out``; returns its records as (runs, episodes) arrays."""
    return run_experiments([(exp, Path(out))], workers, stream, exp.name)[0]


def run_experiments(
    jobs: list[tuple[Experiment, Path]],
    workers: int | None = None,
    stream=sys.stderr,
    name: str = "experiments",
    kept: Callable[[int], None] | None = None,
) -> list[dict[str, np.ndarray]]:
    """Run (or finish) every (experiment, folder) pair, all runs in one pool of processes.

    ``workers``: processes (default: the machine's cores, at most one per pending run); 1 runs
    everything in this process. ``kept``, if given, is told how many runs an earlier
    invocation had finished (and this one kept). Returns each experiment's records, in order.
    """
    check_workers(workers)  # before anything is written
    with hold_folders([Path(out) for _, out in jobs]):
        return _run_experiments(jobs, workers, stream, name, kept)


def _run_experiments(jobs, workers, stream, name, kept) -> list[dict[str, np.ndarray]]:
    for exp, out in jobs:
        made_by = {"resolved_settings": exp.resolved_settings(), "code": exp.learning_code()}
        changed = claim_folder(
            Path(out), "experiment", exp.to_dict(), "runs", made_by, "run-*.sha256"
        )
        if changed:
            say(
                stream,
                f"{out}: its runs were made by other okbc code or defaults (config.json's "
                f"{' and '.join(changed)} differ); running them all again",
            )
    pending = []
    for exp, out in jobs:
        for run in range(exp.runs):
            state = run_state(Path(out), run, exp.episodes)
            if RUN_STATES[state] is not None:
                say(stream, f"{out}: run {run}'s {RUN_STATES[state]}; running it again")
            if state != "done":
                pending.append((exp, Path(out), run))
    total_runs = sum(exp.runs for exp, _ in jobs)
    if kept is not None:
        kept(total_runs - len(pending))
    total_episodes = sum(exp.runs * exp.episodes for exp, _ in jobs)
    done_episodes = total_episodes - sum(exp.episodes for exp, _, _ in pending)
    workers = min(workers or os.cpu_count() or 1, max(len(pending), 1))
    with Progress(
        name,
        total_runs,
        total_episodes,
        stream,
        done_runs=total_runs - len(pending),
        done_episodes=done_episodes,
    ) as progress:
        if workers == 1:
            for exp, out, run in pending:
                execute_run(exp.to_dict(), run, str(out), DirectReports(progress))
                progress.update(runs=1)
        elif pending:
            _run_in_pool(pending, workers, progress)
    results = []
    for exp, out in jobs:
        records = collect(exp, Path(out))
        text = "".join(read_text(run_csv(Path(out), r)).split("\n", 1)[1] for r in range(exp.runs))
        atomic_write_text(Path(out) / "episodes.csv", ",".join(COLUMNS) + "\n" + text)
        results.append(records)
    return results


def _execute_in_worker(experiment: dict, run: int, out: str) -> int:
    return execute_run(experiment, run, out, _pool.progress_queue)


def _run_in_pool(pending: list[tuple[Experiment, Path, int]], workers: int, progress) -> None:
    with _pool.worker_pool(workers) as pool:  # each run depends only on its own seed
        futures = {
            pool.submit(_execute_in_worker, exp.to_dict(), run, str(out))
            for exp, out, run in pending
        }
        while futures:
            finished = _pool.wait_any(futures, timeout=0.5)  # a Ctrl-C leaves no lock taken
            futures -= finished
            drain(pool.progress_queue, progress)
            for future in finished:
                future.result()  # a failed run raises here, with the worker's error
                progress.update(runs=1)
        drain(pool.progress_queue, progress)


def collect(exp: Experiment, out: Path) -> dict[str, np.ndarray]:
    """All runs' records as (runs, episodes) arrays; an error if a run is unfinished or its
    files do not match their checksums."""
    runs = [sealed_run(out, r, exp.episodes) for r in range(exp.runs)]
    missing = [r for r, records in enumerate(runs) if records is None]
    if missing:
        raise UnfinishedResultsError(
            f"{out}: runs {missing} have no complete results, or their files do not match "
            "their checksums; finish them by running the command that made the folder again "
            f"(okbc run ... --out {out}; its experiment is in {out / 'config.json'})"
        )
    return {c: np.stack([records[c] for records in runs]) for c in COLUMNS}
