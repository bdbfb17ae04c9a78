"""Reading an experiment folder back, and scoring it as the figures and reports do."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from okbc._io import read_json
from okbc.experiments.config import Experiment, task_class
from okbc.experiments.runner import collect
from okbc.experiments.statistics import impute_failures


def failure_steps(exp: Experiment) -> float:
    """What each missing episode of a diverged run counts as, in steps: the worst the task
    allows, its step cap, or 0 where longer episodes are better (Cart-Pole)."""
    cls = task_class(exp.task)
    if cls is not None and cls.longer_is_better:
        return 0.0
    task = exp.resolved_settings()["task"]
    caps = [c for c in (task.get("max_steps"), task.get("time_limit")) if c is not None]
    if not caps:
        raise ValueError(f"{exp.name} has no step cap, so a diverged run cannot be scored")
    return float(min(caps))


def smooth(curves: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis (the first points average what exists)."""
    window = min(window, curves.shape[-1])  # a window longer than the curve averages all of it
    if window <= 1:
        return curves
    cumulative = np.cumsum(curves, axis=-1)
    out = np.empty_like(curves, dtype=float)
    out[..., :window] = cumulative[..., :window] / np.arange(1, window + 1)
    out[..., window:] = (cumulative[..., window:] - cumulative[..., :-window]) / window
    return out


@dataclass
class Results:
    """An experiment and its records, each a (runs, episodes) array keyed by COLUMNS.

    ``score`` is the record a report ranks by (:meth:`per_run_mean`'s default): ``"steps"``,
    or ``"return"`` with ``failure_return``, what each missing episode of a diverged run counts
    as (the task's worst return, which only the suite that scores by return states)."""

    experiment: Experiment
    records: dict[str, np.ndarray]
    folder: Path
    meta: dict
    score: str = "steps"
    failure_return: float | None = None

    @property
    def steps(self) -> np.ndarray:
        """Steps per episode as recorded (``nan`` after a divergence)."""
        return self.records["steps"]

    def scored(self, key: str = "steps") -> np.ndarray:
        """The records as reports score them: a diverged run's missing episodes count as
        failures (:func:`failure_steps`); other keys as recorded."""
        if key == "return" and self.failure_return is not None:
            return impute_failures(self.records[key], self.failure_return)
        if key != "steps":
            return self.records[key]
        return impute_failures(self.records[key], self.failure_steps)

    @functools.cached_property
    def failure_steps(self) -> float:
        return failure_steps(self.experiment)

    def per_run_mean(
        self, key: str | None = None, first: int | None = None, last: int | None = None
    ) -> np.ndarray:
        """Each run's mean of ``key`` (default: the score) over its first (or last) episodes,
        as scored."""
        values = self.scored(key or self.score)
        if first is not None:
            values = values[:, :first]
        if last is not None:
            values = values[:, -last:]
        return values.mean(axis=1)

    @property
    def diverged_runs(self) -> int:
        """Runs whose TD error diverged (their remaining episodes are nan)."""
        return int(np.isnan(self.steps).any(axis=1).sum())

    @property
    def wall_seconds(self) -> float:
        """Learning time summed over runs (each run timed in its own process)."""
        return float(self.records["seconds"].sum())


def load_results(folder: str | Path) -> Results:
    folder = Path(folder)
    try:
        meta = read_json(folder / "config.json")
        experiment = Experiment.from_dict(meta["experiment"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{folder} is not an okbc experiment folder ({exc})") from exc
    return Results(experiment, collect(experiment, folder), folder, meta)
