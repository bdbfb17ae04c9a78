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
    MAKE_AGENT,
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
    detectable_difference,
    holm,
    iqm_interval,
    mean_interval,
    proportion_interval,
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


def task_ends(task: Task, blocks: dict, suite: Suite) -> dict[str, Any]:
    """The task's fixed references, from the report block: 0 is the uniform random policy's
    mean, 1 the best mean of the reference methods (every tuned one): the aggregate's
    normalisation and the collapse threshold, which no other method moves."""
    results = blocks["report"]
    random = results[task.key, suite.random_policy.key]
    references = [k for k in suite.references if (task.key, k) in results]
    means = {k: float(np.mean(results[task.key, k].per_run_mean())) for k in references}
    best = (max if task.higher_is_better else min)(means, key=means.get)
    random_mean, random_ci = mean_interval(random.per_run_mean())
    ahead = means[best] > random_mean if task.higher_is_better else means[best] < random_mean
    return {
        "random": random_mean,
        "random_ci": list(random_ci),
        "random_runs": int(random.steps.shape[0]),
        "best": means[best],
        "best_method": best,
        "ahead": bool(ahead),  # False: no tuned method beats random, the scale means nothing
    }


def normalised(value: float, ends: dict[str, Any]) -> float:
    """``value`` (a number or per-run array) on the task's fixed scale: 0 at the random
    policy, 1 at the best reference (the best no better than random: the offset from it)."""
    span = (ends["best"] - ends["random"]) or 1.0
    return (value - ends["random"]) / span


def _row(task: Task, key: str, result: Results, chosen: dict, suite: Suite) -> dict:
    exp = result.experiment
    m = suite.method(key)
    return {
        "task": task.key,
        "method": key,
        "title": m.title,
        "basis": exp.basis,
        "family": m.family,
        "learner": exp.learner,
        "defaults_of": m.defaults_of or None,
        "chosen": chosen["setting"],
        "on_grid_edge": grid_edges(m.grid, chosen["setting"]),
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
            "scores": chosen["scores"],
        },
        "steps_per_second": steps_per_second(result),
        "features_at_end": features_at_end(result),
    }


def task_rows(task: Task, blocks: dict, chosen: dict, suite: Suite) -> dict[str, Any]:
    """The task's rows: ``ranked``, one per ranked method, ranked on the report block, each
    compared with the best (Holm over the family of comparisons with the best), with a
    confirmation block the same comparisons with the same best on its runs, and whether the
    verdicts agree; ``defaults``, one per defaults row, each against its tuned method (Holm
    over that family); ``ends``, the fixed references (:func:`task_ends`); ``resolution``,
    per block, the smallest difference from the best it resolves (:func:`resolution`)."""
    ends = task_ends(task, blocks, suite)
    threshold = collapse_threshold(task, ends["best"])
    rows, defaults = [], []
    for t, key in (k for k in chosen if k[0] == task.key):
        row = _row(task, key, blocks["report"][t, key], chosen[t, key], suite)
        for block, results in blocks.items():
            numbers = block_numbers(results[t, key], task, threshold)
            numbers["normalised"] = normalised(numbers["auc_mean"], ends)
            row.update(numbers if block == "report" else {block: numbers})
        row["collapse_marked"] = collapse_marked(row)
        (rows if suite.method(key).ranked else defaults).append(row)
    sign = -1.0 if task.higher_is_better else 1.0
    rows.sort(key=lambda r: sign * r["auc_mean"])

    def results_of(block, keys):
        return [blocks[block][task.key, k] for k in keys]

    ranked_keys = [r["method"] for r in rows]
    verdicts = versus_best(task, results_of("report", ranked_keys))
    for rank, (row, (verdict, vs)) in enumerate(zip(rows, verdicts, strict=True), 1):
        row.update(rank=rank, tied_with_best=verdict != "worse", vs_best=vs)
    if "confirmation" in blocks:
        checked = versus_best(task, results_of("confirmation", ranked_keys))
        any_better = any(verdict == "better" for verdict, _ in checked)
        for row, (verdict, vs) in zip(rows, checked, strict=True):
            report_verdict = "best" if row["rank"] == 1 else (
                "tied" if row["tied_with_best"] else "worse"
            )  # fmt: skip
            agrees = not any_better if report_verdict == "best" else verdict == report_verdict
            row["confirmation"].update(verdict=verdict, vs_best=vs, agrees=bool(agrees))
    for block in blocks:
        pairs = [(blocks[block][task.key, d["defaults_of"]], blocks[block][task.key, d["method"]])
                 for d in defaults]  # fmt: skip
        for d, vs in zip(defaults, versus_tuned(task, pairs), strict=True):
            (d if block == "report" else d[block])["vs_tuned"] = vs
    best = ranked_keys[0]
    return {
        "ranked": rows,
        "defaults": defaults,
        "ends": ends,
        "resolution": {block: resolution(runs[task.key, best]) for block, runs in blocks.items()},
    }


def block_numbers(result: Results, task: Task, threshold: float) -> dict[str, Any]:
    """A block's runs, failures, AUC (mean and IQM) and final performance with their
    intervals, and its collapsed runs (beyond ``threshold``) with their exact interval."""
    values = result.per_run_mean()
    auc_mean, auc_ci = mean_interval(values)
    auc_iqm, auc_iqm_ci = iqm_interval(values)
    final_mean, final_ci = mean_interval(result.per_run_mean(last=FINAL_EPISODES))
    collapses = collapsed_count(values, task, threshold)
    return {
        "n_runs": int(result.steps.shape[0]),
        "n_diverged": result.diverged_runs,
        "auc_mean": auc_mean,
        "auc_ci": list(auc_ci),
        "auc_iqm": auc_iqm,
        "auc_iqm_ci": list(auc_iqm_ci),
        "final_mean": final_mean,
        "final_ci": list(final_ci),
        "collapses": collapses,
        "collapsed": collapses / values.size,
        "collapse_ci": list(proportion_interval(collapses, values.size)),
    }


def collapse_marked(row: dict) -> bool:
    """Whether the row collapses at a rate whose exact 95% interval excludes 0, over all its
    runs (report and confirmation: one setting, one rate)."""
    count = row["collapses"] + row.get("confirmation", {}).get("collapses", 0)
    n = row["n_runs"] + row.get("confirmation", {}).get("n_runs", 0)
    return proportion_interval(count, n)[0] > 0


def resolution(best: Results) -> float:
    """The smallest difference from the best this block resolves (at :data:`ALPHA`, with
    :data:`~okbc.experiments.statistics.POWER`), for a rival with the best's spread."""
    values = best.per_run_mean()
    return detectable_difference(values, values)


def versus_tuned(task: Task, pairs: list[tuple[Results, Results]]) -> list[dict]:
    """Each (tuned, defaults) pair: the defaults minus the tuned method's mean, with its
    interval, Holm-adjusted p over the pairs, and the verdict on the defaults."""
    comparisons = [compare(d.per_run_mean(), t.per_run_mean(), task.higher_is_better)
                   for t, d in pairs]  # fmt: skip
    adjusted = holm([c.p_value for c in comparisons])
    verdicts = {"supported": "better", "contradicted": "worse", "not shown": "tied"}
    return [
        {
            "difference": c.difference,
            "ci": list(c.ci),
            "p_holm": p,
            "verdict": verdicts[c.verdict] if p < ALPHA else "tied",
            "detectable": detectable_difference(d.per_run_mean(), t.per_run_mean()),
        }
        for c, p, (t, d) in zip(comparisons, adjusted, pairs, strict=True)
    ]


def versus_best(task: Task, ranked: list[Results]) -> list[tuple[str, dict | None]]:
    """Each result's verdict against the first's ("best" for itself, else "worse", "tied" or
    "better": the difference's interval excludes 0 and the Holm-adjusted p < 0.05 over the
    family) and the comparison."""
    best = ranked[0].per_run_mean()
    comparisons = [compare(best, r.per_run_mean(), task.higher_is_better) for r in ranked[1:]]
    adjusted = holm([c.p_value for c in comparisons])
    out: list[tuple[str, dict | None]] = [("best", None)]
    for c, p, r in zip(comparisons, adjusted, ranked[1:], strict=True):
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
                    "detectable": detectable_difference(best, r.per_run_mean()),
                },
            )
        )
    return out


def collapse_threshold(task: Task, best_mean: float) -> float:
    """The AUC beyond which a run counts as collapsed (:data:`COLLAPSE_FACTOR` times the best
    reference's mean, a fraction of it where longer is better)."""
    return best_mean / COLLAPSE_FACTOR if task.higher_is_better else best_mean * COLLAPSE_FACTOR


def collapsed_count(values: np.ndarray, task: Task, threshold: float) -> int:
    """The runs whose per-run mean is beyond ``threshold`` on the bad side."""
    values = np.asarray(values, dtype=float)
    return int(np.sum(values < threshold if task.higher_is_better else values > threshold))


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


BETTER = ("beats it, intervals apart", "better, but the intervals overlap")  # pair verdicts


def make_agent_verdicts(suite: Suite, blocks: dict, tables: dict) -> list[dict[str, Any]]:
    """Per task, okbc.make_agent (its one setting) against the best other ranked method and
    against every defaults row (what a user gets from each method untuned): the pair verdicts
    of :func:`pair_verdicts`, Holm over every pair of every task in each block. Its goal: better
    than every defaults row on every task, and first or tied with the best on
    :data:`GOAL_TASKS`, in both blocks."""
    pairs, kinds = [], []
    for task in suite.tasks:
        rows = tables[task.key]["ranked"]
        ours = next((r for r in rows if r["method"] == MAKE_AGENT.key), None)
        if ours is None:
            continue
        pairs.append((task, ours, next(r for r in rows if r is not ours)))
        kinds.append("best other")
        for d in tables[task.key]["defaults"]:
            pairs.append((task, ours, d))
            kinds.append("defaults")
    if not pairs:
        return []
    per_block = {block: pair_verdicts(pairs, results) for block, results in blocks.items()}
    summaries = []
    for key in dict.fromkeys(task.key for task, _, _ in pairs):
        mine = [i for i, (t, _, _) in enumerate(pairs) if t.key == key]
        task = pairs[mine[0]][0]
        ours = pairs[mine[0]][1]
        summary: dict[str, Any] = {
            "task": task.key,
            "rank": ours["rank"],
            "goal_task": task.key in GOAL_TASKS,
        }
        for block, verdicts in per_block.items():
            comparisons = [
                {"rival": pairs[i][2]["method"], "kind": kinds[i], **verdicts[i]} for i in mine
            ]
            best, defaults = comparisons[0], comparisons[1:]
            summary[block] = {
                "vs_best_other": best,
                "first_or_tied": best["verdict"] != "worse",
                "vs_defaults": defaults,
                "defaults_beaten": sum(d["verdict"] in BETTER for d in defaults),
            }
        summaries.append(summary)
    return summaries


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
