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
import os
import sys
import tomllib
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path
from typing import Any

import numpy as np

from okbc._io import atomic_write_text
from okbc.experiments._pool import worker_pool
from okbc.experiments.config import Experiment, check_workers, setting_defaults
from okbc.experiments.results import failure_steps
from okbc.experiments.runner import (
    COLUMNS,
    Progress,
    claim_folder,
    learn_run,
    parse_run,
    records_csv,
)
from okbc.experiments.statistics import impute_failures, mean_interval
from okbc.validation import check_keys

FINAL_EPISODES = 10
DASK_MISSING = "the Dask backend needs dask.distributed: pip install 'okbc[dask]'"


@dataclasses.dataclass(frozen=True)
class Unit:
    experiment: Experiment
    run: int

    @property
    def content(self) -> dict[str, Any]:
        return {"experiment": self.experiment.to_dict(), "run": self.run}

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
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"seeds must be an int >= 1, got {self.seeds!r}")
        for name, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(
                    f"grid setting {name!r} needs a non-empty list of values, got {values!r}"
                )
        if not self.grid and not self.points:
            raise ValueError("the sweep is empty: give a [grid] of settings and/or [[points]]")
        if "runs" in self.base:
            raise ValueError("a sweep's base experiment takes no 'runs': set 'seeds' instead")
        self.units()  # every setting validated by building its experiment
        seen: list[dict] = []
        for setting in self.settings():
            if setting in seen:  # == on values: 1 and 1.0 are the same setting
                raise ValueError(
                    f"the sweep lists the same setting twice: {setting}; remove the repeats"
                )
            seen.append(setting)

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


def load_sweep(path: str | os.PathLike) -> Sweep:
    return Sweep.from_dict(tomllib.loads(Path(path).read_text()))


def learn_unit(experiment: dict, run: int) -> str:
    """One unit's records as CSV text; runs in a worker (local or Dask)."""
    _, records = learn_run(experiment, run)
    return records_csv(run, records)


def unit_csv(out: Path, unit: Unit) -> Path:
    return out / "units" / f"{unit.id}.csv"


def unit_json(out: Path, unit: Unit) -> Path:
    return out / "units" / f"{unit.id}.json"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _save(out: Path, unit: Unit, text: str) -> None:
    """The records, then the seal: the unit's content and the records' digest."""
    atomic_write_text(unit_csv(out, unit), text)
    seal = {**unit.content, "csv_sha256": _sha256(text.encode())}
    atomic_write_text(unit_json(out, unit), json.dumps(seal, indent=2) + "\n")


def read_unit(out: Path, unit: Unit) -> dict[str, np.ndarray] | None:
    """A finished unit's records, or None unless it is sealed and its CSV matches the seal."""
    try:
        seal = json.loads(unit_json(out, unit).read_text())
        data = unit_csv(out, unit).read_bytes()
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if seal != {**unit.content, "csv_sha256": _sha256(data)}:
        return None
    return parse_run(data, unit.experiment.episodes)


def unit_state(out: Path, unit: Unit) -> str:
    """ "done" (sealed, intact, whole), "missing" (never finished) or "altered" (a file was
    edited, truncated or deleted, or the run stopped between the two writes)."""
    if read_unit(out, unit) is not None:
        return "done"
    files = (unit_csv(out, unit), unit_json(out, unit))
    return "altered" if any(f.exists() for f in files) else "missing"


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
    altered = states.count("altered")
    if altered:
        print(
            f"{out}: {altered} units have files that are unfinished or do not match their "
            "checksums (edited, truncated or deleted); running them again",
            file=stream,
        )
    progress = Progress(name, len(units), sum(u.experiment.episodes for u in units), stream)
    done = [u.experiment.episodes for u, f in zip(units, finished, strict=True) if f]
    progress.update(episodes=sum(done), runs=len(done))
    if pending and scheduler is not None:
        _run_on_dask(pending, out, scheduler, progress)
    elif pending:
        _run_locally(pending, out, workers, progress, pool)


def _finished(out: Path, unit: Unit, text: str, progress: Progress) -> None:
    _save(out, unit, text)
    column = COLUMNS.index("steps")
    steps = int(np.nansum([float(row.split(",")[column]) for row in text.splitlines()[1:]]))
    progress.update(episodes=unit.experiment.episodes, steps=steps, runs=1)


def _run_locally(pending: list[Unit], out: Path, workers: int | None, progress, pool) -> None:
    workers = min(workers or os.cpu_count() or 1, len(pending))
    if pool is None and workers == 1:
        for unit in pending:
            _finished(out, unit, learn_unit(unit.experiment.to_dict(), unit.run), progress)
        return
    with contextlib.nullcontext(pool) if pool is not None else worker_pool(workers) as pool:
        futures = {pool.submit(learn_unit, u.experiment.to_dict(), u.run): u for u in pending}
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in done:
                _finished(out, futures.pop(future), future.result(), progress)


def _import_distributed():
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
                _finished(out, futures[future], future.result(), progress)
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
    for unit in units:
        records = read_unit(out, unit)
        if records is None:
            raise RuntimeError(f"{out}: unit {unit.id} has no complete results; run it again")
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
    sweep = Sweep.from_dict(json.loads((folder / "sweep.json").read_text())["sweep"])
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
