"""The benchmark's numbers: one ranked row per task and method, with its intervals and its
test against the task's best, and the verdicts on okbc's state clustering and the external
check."""

from __future__ import annotations

import json
import shlex
from typing import Any

import numpy as np

from okbc.experiments.benchmark.protocol import (
    COLLAPSE_FACTOR,
    CRITERION,
    DEVELOPED,
    NEW_BASIS,
    SUTTON_BARTO_FIRST_50,
    TUNING_SEED,
    Suite,
    Task,
)
from okbc.experiments.config import Experiment
from okbc.experiments.results import Results
from okbc.experiments.statistics import (
    ALPHA,
    compare,
    holm,
    mean_interval,
)

FINAL_EPISODES = 10


def steps_per_second(result: Results) -> float:
    """Learning speed over every episode but each run's first (whose time includes compiling
    the kernels in a fresh worker)."""
    steps = np.nansum(result.records["steps"][:, 1:])
    seconds = np.nansum(result.records["seconds"][:, 1:])
    return float(steps / seconds) if seconds > 0 else float("nan")


def features_at_end(result: Results) -> float:
    """Mean over runs of the features a run's basis had after its last episode (a diverged
    run's last recorded size)."""
    sizes = result.records["basis_size"]
    last = [run[np.isfinite(run)][-1] for run in sizes if np.isfinite(run).any()]
    return float(np.mean(last)) if last else float("nan")


def rerun_command(exp: Experiment) -> str:
    """The ``okbc run`` command that repeats these runs."""
    words = ["okbc", "run", "--task", exp.task, "--variant", exp.variant, "--basis", exp.basis]
    words += ["--learner", exp.learner, "--episodes", str(exp.episodes), "--runs", str(exp.runs)]
    words += ["--seed", str(exp.seed)]
    for name, value in exp.settings.items():
        words += ["--set", f"{name}={json.dumps(value)}"]
    return shlex.join(words)


def task_rows(task: Task, blocks: dict, chosen: dict, suite: Suite) -> list[dict]:
    """One row per method on ``task``, ranked on the report block, each compared with the
    best (Holm over the family of comparisons with the best); with a confirmation block, the
    same comparisons with the same best on its runs, and whether the verdicts agree."""
    results = blocks["report"]
    rows = []
    for t, key in (k for k in chosen if k[0] == task.key):
        result = results[t, key]
        exp = result.experiment
        m = suite.method(key)
        rows.append(
            {
                "task": task.key,
                "method": key,
                "title": m.title,
                "basis": exp.basis,
                "family": m.family,
                "learner": exp.learner,
                "chosen": chosen[t, key]["setting"],
                "on_grid_edge": grid_edges(m.grid, chosen[t, key]["setting"]),
                "development": DEVELOPED.get(key, DEVELOPED.get(m.family)),
                "settings": exp.resolved_settings(),
                "experiment": exp.to_dict(),
                "command": rerun_command(exp),
                "tuning": {
                    "task": task.tuned_on or task.key,  # whose tuning runs chose the setting
                    "seed": TUNING_SEED,
                    "runs": suite.protocol.tuning_runs,
                    "criterion": CRITERION,
                    "grid": m.grid,
                    "scores": chosen[t, key]["scores"],
                },
                **block_numbers(result),
                "steps_per_second": steps_per_second(result),
                "features_at_end": features_at_end(result),
            }
        )
    sign = -1.0 if task.higher_is_better else 1.0
    rows.sort(key=lambda r: sign * r["auc_mean"])
    verdicts = versus_best(task, [results[task.key, r["method"]] for r in rows])
    for rank, (row, (verdict, vs)) in enumerate(zip(rows, verdicts, strict=True), 1):
        row.update(rank=rank, tied_with_best=verdict != "worse", vs_best=vs)
    threshold = collapse_threshold(task, rows[0]["auc_mean"])
    for row in rows:
        row["collapsed"] = collapsed_fraction(results[task.key, row["method"]], task, threshold)
    confirmation = blocks.get("confirmation")
    if confirmation is not None:
        checked = versus_best(task, [confirmation[task.key, r["method"]] for r in rows])
        any_better = any(verdict == "better" for verdict, _ in checked)
        for row, (verdict, vs) in zip(rows, checked, strict=True):
            result = confirmation[task.key, row["method"]]
            report_verdict = "best" if row["rank"] == 1 else (
                "tied" if row["tied_with_best"] else "worse"
            )  # fmt: skip
            agrees = not any_better if report_verdict == "best" else verdict == report_verdict
            row["confirmation"] = {
                **block_numbers(result),
                "collapsed": collapsed_fraction(result, task, threshold),
                "verdict": verdict,  # against the report block's best, on these runs
                "vs_best": vs,
                "agrees": bool(agrees),
            }
    return rows


def block_numbers(result: Results) -> dict[str, Any]:
    """A block's runs, failures, AUC and final performance with their intervals."""
    auc_mean, auc_ci = mean_interval(result.per_run_mean())
    final_mean, final_ci = mean_interval(result.per_run_mean(last=FINAL_EPISODES))
    return {
        "n_runs": int(result.steps.shape[0]),
        "n_diverged": result.diverged_runs,
        "auc_mean": auc_mean,
        "auc_ci": list(auc_ci),
        "final_mean": final_mean,
        "final_ci": list(final_ci),
    }


def versus_best(task: Task, ranked: list[Results]) -> list[tuple[str, dict | None]]:
    """Each result's verdict against the first's ("best" for itself, else "worse", "tied" or
    "better": the difference's interval excludes 0 and the Holm-adjusted p < 0.05 over the
    family) and the comparison."""
    best = ranked[0].per_run_mean()
    comparisons = [compare(best, r.per_run_mean(), task.higher_is_better) for r in ranked[1:]]
    adjusted = holm([c.p_value for c in comparisons])
    out: list[tuple[str, dict | None]] = [("best", None)]
    for c, p in zip(comparisons, adjusted, strict=True):
        low, high = c.ci  # the best minus this one
        best_side = high < 0 if not task.higher_is_better else low > 0
        other_side = low > 0 if not task.higher_is_better else high < 0
        verdict = (
            "tied" if p >= ALPHA else "worse" if best_side else "better" if other_side else "tied"
        )
        out.append(
            (
                verdict,
                {
                    "difference": -c.difference,  # this method minus the best
                    "ci": [-high, -low],
                    "p_value": c.p_value,
                    "p_holm": p,
                    "cliffs_delta": -c.cliffs_delta,
                },
            )
        )
    return out


def collapse_threshold(task: Task, best_mean: float) -> float:
    """The AUC beyond which a run counts as collapsed (:data:`COLLAPSE_FACTOR`)."""
    return best_mean / COLLAPSE_FACTOR if task.higher_is_better else best_mean * COLLAPSE_FACTOR


def collapsed_fraction(result: Results, task: Task, threshold: float) -> float:
    values = result.per_run_mean()
    bad = values < threshold if task.higher_is_better else values > threshold
    return float(np.mean(bad))


def grid_edges(grid: dict, setting: dict) -> list[str]:
    """The settings chosen at an end of a grid axis of three or more values: the best may lie
    beyond it (an axis of two values has only ends)."""
    return [
        k
        for k, values in grid.items()
        if len(values) >= 3 and k in setting and setting[k] in (values[0], values[-1])
    ]


# The goal for okbc's newest basis: beat the best method of every other family on these
GOAL_TASKS = ("mountain_car", "acrobot", "cartpole_rlglue_reward")


def new_basis_verdicts(suite: Suite, blocks: dict, rows_by_task: dict) -> dict[str, Any]:
    """Each method of okbc's newest basis against the best method of every other family, on
    the goal's tasks: the difference of per-run means with its interval and permutation p
    (Holm over the whole family), and whether the two methods' own 95% intervals are apart,
    in each block; and its first-50 mean on Sutton & Barto's protocol against 178."""
    tasks = [t for t in suite.tasks if t.key in GOAL_TASKS]
    pairs = []
    for task in tasks:
        rows = rows_by_task[task.key]  # best first: a family's first row is its best
        best = {}
        for row in rows:
            if row["family"] != NEW_BASIS:
                best.setdefault(row["family"], row)
        for ours in (r for r in rows if r["family"] == NEW_BASIS):
            pairs.extend((task, ours, rival) for rival in best.values())
    records = [
        {
            "task": task.key,
            "method": ours["method"],
            "rival": rival["method"],
            "rival_family": rival["family"],
            **verdict,
        }
        for (task, ours, rival), verdict in zip(
            pairs, pair_verdicts(pairs, blocks["report"]), strict=True
        )
    ]
    if "confirmation" in blocks:
        confirmed = pair_verdicts(pairs, blocks["confirmation"])
        for record, verdict in zip(records, confirmed, strict=True):
            record["confirmation"] = verdict
            record["agrees"] = verdict["verdict"] == record["verdict"]
    sutton_barto = []  # every learner of the basis: which one to believe is not chosen here
    for row in rows_by_task.get("mountain_car_sb", []):
        if row["family"] != NEW_BASIS:
            continue
        sutton_barto.append(
            {
                "method": row["method"],
                **{
                    block: first_50(results["mountain_car_sb", row["method"]])
                    for block, results in blocks.items()
                },
            }
        )
    return {"comparisons": records, "sutton_barto": sutton_barto}


def pair_verdicts(pairs: list, results: dict) -> list[dict[str, Any]]:
    """For each (task, ours, rival), on ``results``' runs: both AUCs, the difference with its
    interval, the Holm-adjusted p over the pairs, and the verdict."""
    out = []
    comparisons = []
    for task, ours, rival in pairs:
        mine = results[task.key, ours["method"]]
        theirs = results[task.key, rival["method"]]
        comparisons.append(
            compare(mine.per_run_mean(), theirs.per_run_mean(), task.higher_is_better)
        )
        out.append((task, mean_interval(mine.per_run_mean()), mean_interval(theirs.per_run_mean())))
    adjusted = holm([c.p_value for c in comparisons])
    records = []
    for (task, (mean, (low, high)), (rival_mean, (rival_low, rival_high))), c, p in zip(
        out, comparisons, adjusted, strict=True
    ):
        apart_better = low > rival_high if task.higher_is_better else high < rival_low
        apart_worse = high < rival_low if task.higher_is_better else low > rival_high
        # c.difference is ours minus the rival, in steps
        ours_side, rival_side = (c.ci[0] > 0, c.ci[1] < 0)
        if not task.higher_is_better:
            ours_side, rival_side = rival_side, ours_side
        better, worse = ours_side and p < ALPHA, rival_side and p < ALPHA
        records.append(
            {
                "auc": [mean, low, high],
                "rival_auc": [rival_mean, rival_low, rival_high],
                "difference": c.difference,  # ours minus the rival, in steps
                "difference_ci": list(c.ci),
                "p_holm": p,
                "intervals_apart": bool(apart_better or apart_worse),
                "verdict": (
                    "beats it, intervals apart"
                    if better and apart_better
                    else "better, but the intervals overlap"
                    if better
                    else "worse"
                    if worse
                    else "not shown different"
                ),
            }
        )
    return records


def first_50(result: Results) -> dict[str, Any]:
    """The mean over the first 50 episodes (Sutton & Barto's measure) and its interval, against
    their Fig. 12.10's best."""
    first = min(50, result.steps.shape[1])
    mean, ci = mean_interval(result.per_run_mean(first=first))
    return {
        "episodes": first,
        "n_runs": int(result.steps.shape[0]),
        "n_diverged": result.diverged_runs,
        "mean": mean,
        "ci": list(ci),
        "published": SUTTON_BARTO_FIRST_50,
        "below_published": bool(ci[1] < SUTTON_BARTO_FIRST_50),
        "published_within_ci": bool(ci[0] <= SUTTON_BARTO_FIRST_50 <= ci[1]),
        "relative_difference": (mean - SUTTON_BARTO_FIRST_50) / SUTTON_BARTO_FIRST_50,
    }


def sutton_barto_record(suite: Suite, blocks: dict) -> dict | None:
    if suite.check is None:
        return None
    found = {
        block: next((r for (_, m), r in results.items() if m == suite.check.key), None)
        for block, results in blocks.items()
    }
    if found["report"] is None:
        return None
    return {
        "method": suite.check.title,
        "settings": found["report"].experiment.resolved_settings(),
        "published_source": "Sutton & Barto (2018), Fig. 12.10, read from the figure",
        **{block: first_50(result) for block, result in found.items()},
    }
