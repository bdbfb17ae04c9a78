"""Running the benchmark: the tuning units, each method's choice of setting, the report units
(resumable, local or on Dask), then the report."""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from okbc._io import atomic_write_text, read_json, rewrite_in_place
from okbc.experiments._pool import worker_pool
from okbc.experiments.benchmark.protocol import (
    CONFIRMATION_SEED,
    FULL,
    REPORT_SEED,
    SHORT,
    TUNING_SEED,
    Method,
    Protocol,
    Suite,
    Task,
    experiment,
    units_of,
)
from okbc.experiments.benchmark.report import write_report
from okbc.experiments.config import Experiment
from okbc.experiments.progress import say
from okbc.experiments.results import Results
from okbc.experiments.runner import COLUMNS, claim_folder, hold_folders, source_revision
from okbc.experiments.statistics import (
    bad_side_bound,
    mean_interval,
)
from okbc.experiments.sweep import check_backend, read_unit, run_units


def results_of(exp: Experiment, out: Path, task: Task | None = None) -> Results:
    """The units of ``exp`` under ``out``, as an experiment's Results, scored as ``task``
    says (default: by steps)."""
    runs = [read_unit(out, unit) for unit in units_of(exp)]
    if any(r is None for r in runs):
        raise RuntimeError(f"{out}: some units of {exp.label} have no complete results")
    records = {c: np.stack([r[c] for r in runs]) for c in COLUMNS}
    if task is None:
        return Results(exp, records, out, {})
    return Results(exp, records, out, {}, task.score, task.failure_return)


def benchmark(
    out: Path,
    report_dir: Path | None = None,
    full: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    stream=sys.stderr,
    suite: Suite | None = None,
    writer=write_report,
) -> Path:
    """Tune, choose, run and rank every method (resuming what ``out`` holds); write
    BENCHMARK.md, BENCHMARK.json and the figures into ``report_dir`` (default ``out``).
    ``suite`` (default: okbc's, with the full or the short protocol) is what runs, and
    ``writer`` its report (the any-task suite's: :func:`okbc.experiments.benchmark.any_task.
    write_report`)."""
    start = time.monotonic()
    suite = suite or Suite(FULL if full else SHORT)
    check_backend(workers, scheduler)
    with hold_folders([out]):
        previous = read_invocations(out)  # checked before anything is written
        claim_folder(out, "benchmark", suite.definition(), "units")
        invocations = [*previous, {
            "started": f"{datetime.now(UTC):%Y-%m-%dT%H:%M:%SZ}",
            "revision": source_revision(),
            "seconds": None,  # until it ends: a killed invocation's stays None
            "suite": suite.protocol.name,  # suites share a folder: each report times its own
        }]  # fmt: skip
        write_invocations(out, invocations)
        report_dir = report_dir or out
        workers = workers or os.cpu_count() or 1
        local = scheduler is None and workers > 1
        try:
            # One pool for both phases: its workers keep the kernels they compiled while tuning.
            with worker_pool(workers) if local else contextlib.nullcontext() as pool:
                blocks, chosen, learning = _run(suite, out, workers, scheduler, stream, pool)
        finally:  # an interrupted invocation's time counts too
            invocations[-1]["seconds"] = time.monotonic() - start
            write_invocations(out, invocations)
        say(stream, "benchmark: statistics (bootstrap intervals, permutation tests) and figures")
        path = writer(report_dir, suite, blocks, chosen, invocations, learning)
    say(stream, f"report: {path}\nfigures: {report_dir / 'figures'}")
    return path


INVOCATIONS = "invocations.json"  # each invocation's start, revision, wall time and suite


# Spaces after the JSON of invocations.json: room for this invocation's time to replace its
# null in place when the disk is too full for a new file (a full disk is a common way for a
# long benchmark to end, and its time should count, not read as killed).
TIME_ROOM = 40


def write_invocations(out: Path, invocations: list[dict[str, Any]]) -> None:
    text = json.dumps(invocations, indent=1) + "\n"
    try:
        atomic_write_text(out / INVOCATIONS, text + " " * TIME_ROOM)
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):  # the disk or the quota is full
            raise
        rewrite_in_place(out / INVOCATIONS, text)


def read_invocations(out: Path) -> list[dict[str, Any]]:
    """The invocations recorded in ``out`` (none before the first), checked: a list of
    {"started": text, "revision": text, "seconds": a finite number >= 0 or null, "suite":
    text (its protocol's name; absent in records written before it was kept)}."""
    path = out / INVOCATIONS
    if not (path.exists() or path.is_symlink()):
        return []
    entries = read_json(path)
    if not isinstance(entries, list):
        raise ValueError(f"{path}: expected a list of invocations, got {entries!r:.80}")
    for i, entry in enumerate(entries):
        seconds = entry.get("seconds") if isinstance(entry, dict) else None
        if (
            not isinstance(entry, dict)
            or set(entry) - {"suite"} != {"started", "revision", "seconds"}
            or not all(isinstance(entry[k], str) for k in ("started", "revision"))
            or not isinstance(entry.get("suite", ""), str)
            or not (
                seconds is None
                or (isinstance(seconds, int | float) and not isinstance(seconds, bool)
                    and math.isfinite(seconds) and seconds >= 0)
            )
        ):  # fmt: skip
            raise ValueError(
                f"{path}: invocation {i} is {entry!r:.120}; expected started and revision "
                "(text), seconds (a finite number >= 0, or null) and optionally suite (text)"
            )
    return entries


def _run(suite: Suite, out: Path, workers, scheduler, stream, pool) -> tuple[dict, dict, dict]:
    """Tune, choose, and run the chosen settings on the report seeds, then on the
    confirmation seeds: ({"report": results, "confirmation": results}, choices, each phase's
    learning seconds per method, summed over its units)."""
    protocol = suite.protocol
    tuning = {
        (t.key, m.key, i): experiment(t, m, s, protocol.tuning_runs, TUNING_SEED, protocol)
        for t, m in suite.pairs()
        if t.tuned_on is None
        for i, s in enumerate(protocol.grid(m))
    }
    units = [u for exp in tuning.values() for u in units_of(exp)]
    run_units(units, out, workers, scheduler, stream, "benchmark: tuning", pool)
    say(stream, "benchmark: choosing each method's setting (bootstrap intervals)")
    tuning_results = {k: results_of(exp, out, suite.task(k[0])) for k, exp in tuning.items()}
    learning = {"tuning": _per_method(tuning_results)}
    chosen = {
        (t.key, m.key): choose(suite.task(t.tuned_on or t.key), m, tuning_results, protocol)
        for t, m in suite.pairs()
    }
    blocks = {}
    for block, runs, seed in (
        ("report", protocol.report_runs, REPORT_SEED),
        ("confirmation", protocol.confirmation_runs, CONFIRMATION_SEED),
    ):
        if runs == 0:
            continue
        experiments = {
            (t, m): experiment(
                suite.task(t), suite.method(m), choice["setting"], runs, seed, protocol
            )
            for (t, m), choice in chosen.items()
        }
        fixed = (suite.random_policy,) + (() if suite.check is None else (suite.check,))
        for t, m in suite.pairs(methods=fixed):
            experiments[t.key, m.key] = experiment(t, m, {}, runs, seed, protocol)
        units = [u for exp in experiments.values() for u in units_of(exp)]
        run_units(units, out, workers, scheduler, stream, f"benchmark: {block}", pool)
        blocks[block] = {
            k: results_of(exp, out, suite.task(k[0])) for k, exp in experiments.items()
        }
        learning[block] = _per_method(blocks[block])
    return blocks, chosen, learning


def _per_method(results: dict) -> dict[str, float]:
    """Learning seconds per method, summed over the units of ``results`` (keyed by (task,
    method, ...)), whenever they ran."""
    seconds: dict[str, float] = {}
    for (_, method, *_), result in results.items():
        seconds[method] = seconds.get(method, 0.0) + result.wall_seconds
    return seconds


def choose(task: Task, m: Method, tuning: dict, protocol: Protocol) -> dict[str, Any]:
    """The method's setting with the best conservative bound on ``task``'s tuning runs, and
    every setting's score."""
    scores = []
    for i, setting in enumerate(protocol.grid(m)):
        result = tuning[task.key, m.key, i]
        values = result.per_run_mean()
        mean, ci = mean_interval(values)
        scores.append(
            {
                "setting": setting,
                "mean": mean,
                "ci": list(ci),
                "bound": bad_side_bound(mean, ci, task.higher_is_better),
                "n_diverged": result.diverged_runs,
            }
        )
    best = min(scores, key=lambda s: s["bound"])
    return {"setting": best["setting"], "scores": scores}
