"""Reading an experiment folder back, and the statistics the figures and reports use."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from okbc.experiments.config import Experiment
from okbc.experiments.runner import collect

# Two-sided 95% Student-t critical values by degrees of freedom (beyond 30: the normal's 1.96
# is within 4%); numpy has no t quantile and scipy is not a dependency.
_T95 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t95(df: int) -> float:
    if df < 1:
        return float("nan")
    return _T95[df - 1] if df <= len(_T95) else 1.96


def mean_ci(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean over ``axis`` and the half-width of its 95% confidence interval (Student t).

    Non-finite values (a diverged run's missing episodes) are left out, so n may vary along
    the other axis; with fewer than two values the half-width is nan.
    """
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    n = finite.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(finite, values, 0.0).sum(axis=axis) / n
        deviations = np.where(finite, values - np.expand_dims(mean, axis), 0.0)
        variance = (deviations**2).sum(axis=axis) / (n - 1)
        half = np.vectorize(t95, otypes=[float])(n - 1) * np.sqrt(variance / n)
    return mean, half


def difference_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """mean(a) - mean(b) and the half-width of its 95% interval (Welch); non-finite values
    (diverged runs) are left out."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = np.sqrt(va + vb)
    if se == 0:
        return float(a.mean() - b.mean()), 0.0
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return float(a.mean() - b.mean()), float(t95(int(df)) * se)


def smooth(curves: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis (the first points average what exists)."""
    if window <= 1:
        return curves
    cumulative = np.cumsum(curves, axis=-1)
    out = np.empty_like(curves, dtype=float)
    out[..., :window] = cumulative[..., :window] / np.arange(1, window + 1)
    out[..., window:] = (cumulative[..., window:] - cumulative[..., :-window]) / window
    return out


@dataclass
class Results:
    """An experiment and its records, each a (runs, episodes) array keyed by COLUMNS."""

    experiment: Experiment
    records: dict[str, np.ndarray]
    folder: Path
    meta: dict

    @property
    def steps(self) -> np.ndarray:
        return self.records["steps"]

    def per_run_mean(
        self, key: str = "steps", first: int | None = None, last: int | None = None
    ) -> np.ndarray:
        """Each run's mean of ``key`` over its first (or last) episodes."""
        values = self.records[key]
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
        meta = json.loads((folder / "config.json").read_text())
        experiment = Experiment.from_dict(meta["experiment"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{folder} is not an okbc experiment folder ({exc})") from exc
    return Results(experiment, collect(experiment, folder), folder, meta)
