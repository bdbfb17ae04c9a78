"""One answer across tasks, by rliable (Agarwal, Schwarzer, Castro, Courville & Bellemare,
NeurIPS 2021): each run's AUC normalised per task between fixed references (a uniform random
policy and the best tuned method), then over runs and tasks the interquartile
mean (IQM) and the mean with stratified bootstrap 95% intervals, performance profiles, and the
probability that a method improves on another."""

from __future__ import annotations

from typing import Any

import numpy as np
from rliable import library as rly
from rliable import metrics

from okbc.experiments import statistics
from okbc.experiments.benchmark.rows import normalised

# The distinct protocols: Cart-Pole's +1 reward repeats the RL-Library one's runs with
# another reward and its settings, so it is left out rather than counted twice.
AGGREGATE_TASKS = ("mountain_car", "mountain_car_sb", "acrobot", "cartpole_rlglue_reward")
NORMALISATION = (
    "each run's AUC, per task, as (AUC - random) / (best - random): 0 at a uniform random "
    "policy's mean on the task, 1 at the best mean of the tuned methods (every family x learner "
    "with the benchmark's grid; the report block's means, for both blocks), so that no method "
    "added to the table, untuned or failing, moves another's score; a run may fall outside "
    "[0, 1]"
)
PROFILE_TAUS = np.linspace(-0.5, 1.5, 81)  # normalised score thresholds of the profiles
SEED = 0  # the bootstraps' generator: the same numbers from the same runs


def normalised_scores(per_run: dict[str, dict[str, np.ndarray]], ends: dict):
    """``{method: (runs, tasks)}`` of normalised scores, from ``per_run[task][method]`` (the
    per-run means, the same number for every method on a task) and each task's ``ends``
    ({"random": its 0, "best": its 1})."""
    columns = [{m: normalised(v, ends[task]) for m, v in runs.items()}
               for task, runs in per_run.items()]  # fmt: skip
    return {m: np.stack([c[m] for c in columns], axis=1) for m in columns[0]}


def _estimates(score_dict, func, reps):
    # rliable's stratified bootstraps draw their indices from numpy's global generator (its
    # random_state reaches only arch's, which they do not use)
    np.random.seed(SEED)  # noqa: NPY002
    return rly.get_interval_estimates(score_dict, func, reps=reps)


# rliable's statistics, as its bootstraps evaluate them thousands of times per method: the same
# numbers without scipy's checks on every call (over 90% of a report's time; tested equal).
def iqm(x: np.ndarray) -> float:
    """``metrics.aggregate_iqm``: the interquartile mean over every run and task."""
    return float(statistics.iqm(x, axis=None))


def score_distribution(x: np.ndarray) -> np.ndarray:
    """``library.score_distributions(x, PROFILE_TAUS)``: the fraction of every run and task
    scoring above each threshold."""
    return np.mean(x.reshape(-1, 1) > PROFILE_TAUS, axis=0)


def _iqm_and_mean(scores: dict, reps: int) -> dict:
    point, intervals = _estimates(
        scores, lambda x: np.array([iqm(x), metrics.aggregate_mean(x)]), reps
    )
    return {
        m: {
            "iqm": float(point[m][0]),
            "iqm_ci": [float(v) for v in intervals[m][:, 0]],
            "mean": float(point[m][1]),
            "mean_ci": [float(v) for v in intervals[m][:, 1]],
        }
        for m in scores
    }


def aggregate(
    per_run: dict[str, dict[str, np.ndarray]],
    ends: dict[str, dict],
    confirmation: dict[str, dict[str, np.ndarray]] | None = None,
    reps: int = 2000,
    improvement_reps: int = 500,
    unranked: dict[str, dict[str, np.ndarray]] | None = None,
    unranked_confirmation: dict[str, dict[str, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """IQM and mean with intervals, performance profiles and probabilities of improvement of
    the methods that ran on every task of ``per_run`` (``per_run[task][method]``: per-run
    means), each task normalised by its fixed ``ends`` (so that both blocks share one scale);
    with ``confirmation`` (the same for the confirmation block), its IQM and mean too;
    ``unranked`` (and ``unranked_confirmation``): methods given only their IQM and mean (the
    defaults rows: every pair's probability of improvement would cost 4x)."""
    scores = normalised_scores(per_run, ends)
    methods = _iqm_and_mean(scores, reps)
    if confirmation is not None:
        for m, numbers in _iqm_and_mean(normalised_scores(confirmation, ends), reps).items():
            methods[m]["confirmation"] = numbers
    others = {}
    if unranked:
        others = _iqm_and_mean(normalised_scores(unranked, ends), reps)
        if unranked_confirmation is not None:
            again = _iqm_and_mean(normalised_scores(unranked_confirmation, ends), reps)
            for m, numbers in again.items():
                others[m]["confirmation"] = numbers
    # rliable's create_performance_profile, whose bootstrap takes no generator
    profiles, profile_cis = _estimates(scores, score_distribution, reps)
    improvement = _improvement(scores, improvement_reps)
    return {
        "tasks": list(per_run),
        "normalisation": NORMALISATION,
        "reps": reps,
        "improvement_reps": improvement_reps,
        "ends": ends,
        "methods": methods,
        "unranked": others,
        "performance_profiles": {
            "taus": PROFILE_TAUS.tolist(),
            **{
                m: {"fraction": profiles[m].tolist(), "ci": profile_cis[m].tolist()} for m in scores
            },
        },
        "probability_of_improvement": improvement,
    }


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement`` of runs ``x`` over runs ``y`` (each
    (runs, tasks)): per task P(X > Y) + P(X = Y) / 2, Mann-Whitney's U / (n m), averaged over
    tasks. Every pair of runs compared at once: the same number, without a call of scipy's
    ``mannwhitneyu`` per task and resample (about 20 times the time)."""
    above = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    level = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(above + 0.5 * level))


def _improvement(scores: dict, reps: int) -> dict[str, dict[str, list]]:
    """``{a: {b: [P(a > b), [low, high]]}}`` for every ordered pair. Each unordered pair is
    bootstrapped once: P(b > a) is 1 - P(a > b) in every resample (Mann-Whitney's U of the
    two add up to n m), so its percentile interval is the mirror, [1 - high, 1 - low]. The
    resamples were a report's slowest part (30 methods: 870 ordered pairs x 500 resamples x 4
    tasks of scipy's mannwhitneyu, 20 minutes and more)."""
    names = list(scores)
    pairs = {(a, b): (scores[a], scores[b]) for i, a in enumerate(names) for b in names[i + 1 :]}
    points, cis = _estimates(pairs, probability_of_improvement, reps)
    table: dict[str, dict[str, list]] = {a: {} for a in names}
    for a, b in pairs:
        p, (low, high) = float(points[a, b]), (float(v) for v in cis[a, b][:, 0])
        table[a][b] = [p, [low, high]]
        table[b][a] = [1.0 - p, [1.0 - high, 1.0 - low]]
    return {a: {b: table[a][b] for b in names if b != a} for a in names}
