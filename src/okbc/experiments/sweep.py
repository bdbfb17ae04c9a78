"""Sweeps: a base experiment times a grid (and/or list) of settings times seeds.

Each (setting, seed) is a work unit: one run of the base experiment with that setting. A unit's
id is a hash of its content (the experiment and the run), so it is the same on every invocation
and machine. Units run on a local process pool by default, or on an existing Dask cluster
(``scheduler="tcp://host:port"``, needs ``pip install okbc[dask]``); either way the client writes
each finished unit to disk at once, atomically, so a sweep that is interrupted (a killed worker,
client or scheduler) loses at most the units in flight, and running it again completes the rest.

Folder layout::

    OUT/sweep.json        the sweep, okbc's version and source revision
    OUT/units/<id>.csv    per-episode records of one unit
    OUT/units/<id>.json   that unit's experiment and run, and the CSV's SHA-256 (written last)
    OUT/summary.csv       one row per unit: its swept settings, run, and scores (when all are done)

A sweep file (TOML)::

    seeds = 10                     # units per setting
    [base]                         # an experiment, as for `okbc run --config`
    task = "acrobot"
    basis = "kernel_clustering"
    episodes = 100
    [base.settings]
    max_steps = 5000
    [grid]                         # every combination of these
    sigma0 = [0.02, 0.03, 0.05]
    alpha = [0.05, 0.1]
    [[points]]                     # and/or settings listed one by one
    eta = 0.1
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from okbc._io import atomic_write_text, check_depth, read_bytes, read_json, read_toml
from okbc.experiments import _pool
from okbc.experiments._pool import worker_pool
from okbc.experiments.config import (
    MAX_RUNS,
    Experiment,
    check_size,
    check_workers,
    setting_defaults,
)
from okbc.experiments.progress import DirectReports, Progress, drain, say
from okbc.experiments.results import failure_steps
from okbc.experiments.runner import (
    COLUMNS,
    UnfinishedResultsError,
    claim_folder,
    hold_folders,
    learn_run,
    parse_run,
    records_csv,
)
from okbc.experiments.statistics import impute_failures, mean_interval
from okbc.validation import check_keys

FINAL_EPISODES = 10
# The largest sweep okbc accepts: validating it builds every setting once, and resuming it
# looks at every unit's files. Beyond these, split the sweep into several files and folders.
MAX_SETTINGS = 10_000
MAX_UNITS = 100_000
DASK_MISSING = "the Dask backend needs dask.distributed: pip install 'okbc[dask]'"


@dataclasses.dataclass(frozen=True)
class Unit:
    experiment: Experiment
    run: int

    @property
    def content(self) -> dict[str, Any]:
        # A run's seed does not depend on how many runs its experiment has, nor does anything
        # else it does: an experiment given more runs keeps those it had.
        experiment = {k: v for k, v in self.experiment.to_dict().items() if k != "runs"}
        return {"experiment": experiment, "run": self.run}

    @property
    def id(self) -> str:
        canonical = json.dumps(self.content, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class Sweep:
    """``base``: experiment fields (task, basis, variant, episodes, seed, label, settings);
    ``grid``: setting -> values, every combination; ``points``: settings one by one;
    ``seeds``: units per setting."""

    base: dict[str, Any]
    grid: dict[str, list] = dataclasses.field(default_factory=dict)
    points: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    seeds: int = 10

    def __post_init__(self) -> None:
        for field, kind, what in (
            ("base", dict, "a [base] table"),
            ("grid", dict, "a [grid] table of setting = [values]"),
            ("points", list, "a list of [[points]] tables"),
        ):
            if not isinstance(getattr(self, field), kind):
                raise TypeError(f"a sweep's {field} must be {what}, got {getattr(self, field)!r}")
        if not isinstance(self.base.get("settings", {}), dict):
            raise TypeError(f"settings must be a table, got {self.base['settings']!r}")
        if any(not isinstance(p, dict) or not p for p in self.points):
            raise ValueError(f"every [[points]] entry needs settings, got {self.points!r}")
        check_size("seeds", self.seeds, MAX_RUNS, "split the seeds over sweeps with other seeds")
        for name, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(
                    f"grid setting {name!r} needs a non-empty list of values, got {values!r:.80}"
                )
        if not self.grid and not self.points:
            raise ValueError("the sweep is empty: give a [grid] of settings and/or [[points]]")
        if "runs" in self.base:
            raise ValueError("a sweep's base experiment takes no 'runs': set 'seeds' instead")
        check_depth([self.base, self.grid, self.points], "the sweep")  # before asdict recurses
        count = math.prod(len(values) for values in self.grid.values()) if self.grid else 0
        count += len(self.points)
        split = "split it into several sweeps (files and folders)"
        if count > MAX_SETTINGS:
            raise ValueError(
                f"the sweep has {count:,} settings, more than {MAX_SETTINGS:,}: {split}"
            )
        if count * self.seeds > MAX_UNITS:
            raise ValueError(
                f"the sweep has {count:,} settings x {self.seeds:,} seeds = "
                f"{count * self.seeds:,} units, more than {MAX_UNITS:,}: {split}"
            )
        seen: set = set()
        for setting in self.settings():
            key = _comparable(setting)  # == on values: 1 and 1.0 are the same setting
            if key in seen:
                raise ValueError(
                    f"the sweep lists the same setting twice: {setting}; remove the repeats"
                )
            seen.add(key)
        object.__setattr__(self, "_units", self._build_units())  # every setting validated

    @property
    def swept(self) -> list[str]:
        """The settings that the sweep varies, in order of first appearance."""
        names = list(self.grid)
        for point in self.points:
            names += [k for k in point if k not in names]
        return names

    def settings(self) -> list[dict[str, Any]]:
        combos = (
            [
                dict(zip(self.grid, values, strict=True))
                for values in itertools.product(*self.grid.values())
            ]
            if self.grid
            else []
        )
        return combos + [dict(p) for p in self.points]

    def units(self) -> list[Unit]:
        """Every (setting, seed) unit, in order (built once, when the sweep was checked)."""
        return list(self._units)

    def _build_units(self) -> list[Unit]:
        base_settings = self.base.get("settings", {})
        units = []
        for setting in self.settings():
            fields = {**self.base, "settings": {**base_settings, **setting}, "runs": self.seeds}
            experiment = Experiment.from_dict(fields)
            units += [Unit(experiment, run) for run in range(self.seeds)]
        return units

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Sweep:
        check_keys("sweep key", data, {f.name for f in dataclasses.fields(cls)})
        if "base" not in data:
            raise ValueError("a sweep needs a [base] experiment (task, basis, episodes, ...)")
        return cls(**data)


def _comparable(value: Any) -> Any:
    """``value`` as hashable data that compares as ``value`` does (lists as tuples, tables as
    sorted items), so that repeats are found in one pass."""
    if isinstance(value, dict):
        return tuple(sorted((k, _comparable(v)) for k, v in value.items()))
    if isinstance(value, list):
        return ("list", *(_comparable(v) for v in value))
    return value


def load_sweep(path: str | os.PathLike) -> Sweep:
    data = read_toml(path)
    try:
        return Sweep.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{path}: {exc}") from None


def learn_unit(experiment: dict, run: int, progress=None) -> str:
    """One unit's records as CSV text; runs in a worker (local or Dask). ``progress``
    receives reports while it runs (default: a local worker's queue; a Dask worker has none)."""
    _, records = learn_run(experiment, run, progress or _pool.progress_queue)
    return records_csv(run, records)


def unit_csv(out: Path, unit: Unit) -> Path:
    return out / "units" / f"{unit.id}.csv"


def unit_json(out: Path, unit: Unit) -> Path:
    return out / "units" / f"{unit.id}.json"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def made_by(unit: Unit) -> dict[str, Any]:
    """What a unit's results depend on beyond its content: the settings it resolves to
    (defaults included) and the code that learns (:meth:`Experiment.learning_code`)."""
    exp = unit.experiment
    return {"resolved_settings": exp.resolved_settings(), "code": exp.learning_code()}


def _save(out: Path, unit: Unit, text: str) -> None:
    """The records, then the seal: the unit's content, what made it and the records' digest."""
    atomic_write_text(unit_csv(out, unit), text)
    seal = {**unit.content, **made_by(unit), "csv_sha256": _sha256(text.encode())}
    atomic_write_text(unit_json(out, unit), json.dumps(seal, indent=2) + "\n")


def _unit_files(out: Path, unit: Unit) -> tuple[Any, bytes] | None:
    """A unit's seal (parsed) and its CSV's bytes, or None if either is missing or unreadable
    (not a regular file, too large, not JSON)."""
    try:
        return read_json(unit_json(out, unit)), read_bytes(unit_csv(out, unit))
    except (OSError, ValueError):
        return None


def read_unit(out: Path, unit: Unit) -> dict[str, np.ndarray] | None:
    """A finished unit's records, or None unless it is sealed, made by this code with these
    resolved settings, and its CSV matches the seal."""
    files = _unit_files(out, unit)
    if files is None:
        return None
    seal, data = files
    if seal != {**unit.content, **made_by(unit), "csv_sha256": _sha256(data)}:
        return None
    return parse_run(data, unit.experiment.episodes)


# What a unit's files may be found as, and what the command says of the units it redoes.
UNIT_STATES = {
    "done": None,
    "missing": None,
    "stale": "were made by other okbc code or with other defaults (their seals' code or "
    "resolved settings differ)",
    "altered": "have files that are unfinished or do not match their checksums (edited, "
    "truncated, deleted, or replaced by something that is not a regular file)",
}


def unit_state(out: Path, unit: Unit) -> str:
    """A key of :data:`UNIT_STATES`: "done" (sealed, intact, whole, made by this code),
    "missing" (never finished), "stale" (intact but made by other code or defaults) or
    "altered" (a file was edited, truncated or deleted, or the run stopped between the two
    writes)."""
    if read_unit(out, unit) is not None:
        return "done"
    files = _unit_files(out, unit)
    if files is not None:
        seal, data = files
        mine = {**unit.content, "csv_sha256": _sha256(data)}
        if isinstance(seal, dict) and all(seal.get(k) == v for k, v in mine.items()):
            return "stale"
    paths = (unit_csv(out, unit), unit_json(out, unit))
    return "altered" if any(p.exists() or p.is_symlink() for p in paths) else "missing"


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike,
    workers: int | None = None,
    scheduler: str | None = None,
    stream=sys.stderr,
) -> Path:
    """Run (or finish) ``sweep`` into ``out``; returns the path of summary.csv."""
    out = Path(out)
    check_backend(workers, scheduler)  # before anything is written
    with hold_folders([out]):
        claim_folder(out, "sweep", sweep.to_dict(), "units")
        run_units(sweep.units(), out, workers, scheduler, stream)
        return write_summary(sweep, out)


def check_backend(workers: int | None, scheduler: str | None) -> None:
    """Local ``workers`` (None: all cores) or a Dask ``scheduler``, checked before any work."""
    check_workers(workers)
    if scheduler is not None:
        _import_distributed()  # a missing extra is a clear error


def run_units(
    units: list[Unit],
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    stream=sys.stderr,
    name: str = "sweep",
    pool=None,
) -> None:
    """Run every unit that ``out/units`` lacks (locally, or on Dask when ``scheduler`` is
    given); each finished unit is saved at once. ``pool``: a :func:`worker_pool` to run them
    in (its workers keep the kernels they compiled for earlier units)."""
    states = [unit_state(out, u) for u in units]
    finished = [state == "done" for state in states]
    pending = [u for u, f in zip(units, finished, strict=True) if not f]
    for state, why in UNIT_STATES.items():
        if why is not None and states.count(state):
            say(stream, f"{out}: {states.count(state)} units {why}; running them again")
    done = [u.experiment.episodes for u, f in zip(units, finished, strict=True) if f]
    total = sum(u.experiment.episodes for u in units)
    with Progress(
        name, len(units), total, stream, done_runs=len(done), done_episodes=sum(done), what="units"
    ) as progress:
        if pending and scheduler is not None:
            _run_on_dask(pending, out, scheduler, progress)
        elif pending:
            _run_locally(pending, out, workers, progress, pool)


def _finished(out: Path, unit: Unit, text: str, progress: Progress, reported: bool) -> None:
    """Save a finished unit and count it; ``reported``: its episodes were already counted
    while it ran."""
    _save(out, unit, text)
    if reported:
        progress.update(runs=1)
        return
    column = COLUMNS.index("steps")
    steps = int(np.nansum([float(row.split(",")[column]) for row in text.splitlines()[1:]]))
    progress.update(episodes=unit.experiment.episodes, steps=steps, runs=1)


IN_FLIGHT = 2  # units submitted per worker: one running, one queued


def _run_locally(pending: list[Unit], out: Path, workers: int | None, progress, pool) -> None:
    workers = min(workers or os.cpu_count() or 1, len(pending))
    if pool is None and workers == 1:
        for unit in pending:
            text = learn_unit(unit.experiment.to_dict(), unit.run, DirectReports(progress))
            _finished(out, unit, text, progress, reported=True)
        return
    with contextlib.nullcontext(pool) if pool is not None else worker_pool(workers) as pool:
        # A few units ahead of the workers, not all of them: waiting on a future costs the
        # owner's time (a benchmark has 23,000 units).
        queued, futures = iter(pending), {}
        while True:
            for unit in itertools.islice(queued, IN_FLIGHT * workers - len(futures)):
                futures[pool.submit(learn_unit, unit.experiment.to_dict(), unit.run)] = unit
            if not futures:
                break
            done = _pool.wait_any(futures, timeout=0.5)
            drain(pool.progress_queue, progress)  # the units' reports while they run
            for future in done:
                _finished(out, futures.pop(future), future.result(), progress, reported=True)
        drain(pool.progress_queue, progress)


def _import_distributed() -> ModuleType:
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(DASK_MISSING) from exc
    return distributed


def _run_on_dask(pending: list[Unit], out: Path, scheduler: str, progress) -> None:
    distributed = _import_distributed()
    try:
        client = distributed.Client(scheduler, timeout="30s")
    except OSError as exc:
        raise ConnectionError(f"cannot reach the Dask scheduler at {scheduler} ({exc})") from exc
    with client:
        futures = {
            client.submit(
                learn_unit, u.experiment.to_dict(), u.run, key=f"okbc-{u.id}", pure=False, retries=2
            ): u
            for u in pending
        }
        try:
            for future in distributed.as_completed(futures):
                _finished(out, futures[future], future.result(), progress, reported=False)
        except (
            OSError,
            distributed.comm.CommClosedError,
            distributed.client.FutureCancelledError,  # what a future of a lost scheduler raises
            asyncio.CancelledError,
        ) as exc:
            raise ConnectionError(
                f"lost the Dask scheduler at {scheduler} ({exc}); finished units are saved: run "
                "the sweep again to complete the rest"
            ) from exc


# ---- what a sweep found ------------------------------------------------------------------------


def unit_scores(sweep: Sweep, out: Path) -> list[dict[str, Any]]:
    """One row per unit: its swept settings, run, the mean steps per episode over all episodes
    and over the last FINAL_EPISODES (a diverged run's missing episodes count as failures:
    ``failure_steps``), whether it diverged, and the final basis size (nan if it diverged)."""
    rows = []
    swept = sweep.swept
    units = sweep.units()
    failures: dict[int, float] = {}
    first = units[0].experiment
    defaults = setting_defaults(first.task, first.basis, first.learner)
    found = [read_unit(out, u) for u in units]
    unfinished = [u.id for u, records in zip(units, found, strict=True) if records is None]
    if unfinished:
        raise UnfinishedResultsError(
            f"{out}: {len(unfinished)} of {len(units)} units have no complete results (the first: "
            f"{unfinished[0]}); finish them by running okbc sweep again with --out {out}"
        )
    for unit, records in zip(units, found, strict=True):
        settings = unit.experiment.settings
        exp = unit.experiment  # one object per setting, shared by its seeds' units
        if id(exp) not in failures:
            failures[id(exp)] = failure_steps(exp)  # builds the task: once per setting
        steps = impute_failures(records["steps"], failures[id(exp)])
        rows.append(
            {
                "unit": unit.id,
                **{k: settings.get(k, defaults[k]) for k in swept},  # unset: the default
                "run": unit.run,
                "mean_steps": float(steps.mean()),
                "final_steps": float(steps[-FINAL_EPISODES:].mean()),
                "diverged": bool(np.isnan(records["steps"]).any()),
                "basis_size": float(records["basis_size"][-1]),  # nan: the run diverged
            }
        )
    return rows


def write_summary(sweep: Sweep, out: Path) -> Path:
    rows = unit_scores(sweep, out)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(
        {k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()} for r in rows
    )
    path = out / "summary.csv"
    atomic_write_text(path, buffer.getvalue())
    return path


def load_sweep_folder(folder: str | os.PathLike) -> tuple[Sweep, list[dict[str, Any]]]:
    folder = Path(folder)
    try:
        sweep = Sweep.from_dict(read_json(folder / "sweep.json")["sweep"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{folder / 'sweep.json'} is not an okbc sweep file ({exc!r})") from exc
    return sweep, unit_scores(sweep, folder)


def sensitivity_table(sweep: Sweep, rows: list[dict], score: str) -> dict[str, dict[str, list]]:
    """For each swept setting: for each combination of the other swept settings, the points
    (value, mean over seeds, its bootstrap 95% interval) of ``score``."""
    table: dict[str, dict[str, list]] = {}
    for setting in sweep.swept:
        others = [s for s in sweep.swept if s != setting]
        groups: dict[tuple, dict] = {}
        for row in rows:
            key = tuple((o, json.dumps(row[o])) for o in others)
            groups.setdefault(key, {}).setdefault(json.dumps(row[setting]), []).append(row[score])
        lines = {}
        for key, by_value in groups.items():
            label = ", ".join(f"{o}={json.loads(v)}" for o, v in key) or "all"
            lines[label] = [
                (json.loads(v), *mean_interval(np.array(scores))) for v, scores in by_value.items()
            ]
        table[setting] = lines
    return table
