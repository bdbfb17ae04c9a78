"""``okbc reproduce``: the paper's experiment (Section 4, Figure 1), measured and reported.

The paper's setting: its three tasks in their RL-Glue variants, ``KernelClustering`` against an
O(3) Fourier basis, 10 runs each, gamma = 1, lambda = 0.9, k_min = 0.5, eta = 0.05,
alpha = 0.05 for the clustering (the paper's "about 0.05"). The Fourier baseline runs in two
forms, side by side: RL-Library's agent as it stood before the paper (2009-2010: alpha = 0.01,
epsilon = 0.01, no 1/||c|| scaling), the paper's baseline; and Konidaris et al.'s alpha/||c||
form with the same alpha and greedy actions. Cart-Pole runs twice: with +1 per step as the paper
states, and with RL-Library's 0/-1.

``--full`` adds, on tuning seeds that are never reported: the same tuning budget for each
method (alpha on a 6-point log grid around its default), a sensitivity study of the
clustering's other settings (sigma0, eta, k_min, the covariance rule, one at a time), and each
method at the alpha chosen by a conservative criterion, run on the report seeds.

Scoring (:mod:`okbc.experiments.statistics`): a diverged run counts as failed (its missing
episodes at the task's step cap; 0 steps where longer is better), intervals are bootstrap 95%
intervals of the mean over runs, and every verdict names its test.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import okbc
from okbc import figures
from okbc._io import atomic_write_text
from okbc.experiments.config import Experiment
from okbc.experiments.progress import say
from okbc.experiments.results import Results, load_results
from okbc.experiments.runner import agent_file, run_experiments, source_revision
from okbc.experiments.statistics import (
    TEST_NAME,
    compare,
    conservative_bound,
    interval_text,
    mean_interval,
)

REPORT_SEED = 0
TUNING_SEED = 1000
RUNS = 10
TUNING_RUNS = 5
FINAL_EPISODES = 10


@dataclasses.dataclass(frozen=True)
class Method:
    key: str
    basis: str
    settings: dict
    label: str  # in the paper-settings tables
    short: str  # in the tuning figure and the tuned tables


# The paper's method and the two forms of its baseline, with the settings of the paper table.
METHODS = (
    Method(
        "kernel_clustering",
        "kernel_clustering",
        {},
        "kernel clustering (paper)",
        "kernel clustering",
    ),
    Method(
        "fourier_2009",
        "fourier",
        {"alpha": 0.01, "epsilon": 0.01, "step_scaling": "none"},
        "O(3) Fourier, RL-Library's 2009 agent (α = 0.01 unscaled, ε = 0.01)",
        "O(3) Fourier, 2009 agent (unscaled, ε = 0.01)",
    ),
    Method(
        "fourier_norm",
        "fourier",
        {"alpha": 0.01},
        "O(3) Fourier, α ÷ ‖c‖ (Konidaris et al.), α = 0.01, ε = 0",
        "O(3) Fourier, α ÷ ‖c‖",
    ),
)
BASELINES = ("fourier_2009", "fourier_norm")  # what the clustering's claims are measured against
# The same budget for every method: alpha on a 6-point log grid around its default (the
# unscaled Fourier agent's steps are larger, so its grid sits lower).
TUNING_GRIDS = {
    "kernel_clustering": [0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
    "fourier_2009": [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02],
    "fourier_norm": [0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
}
# The clustering's other settings, one at a time around the defaults (descriptive only: the
# tuned comparison changes alpha alone, for every method alike).
SENSITIVITY = {
    "sigma0": [0.02, 0.03, 0.05, 0.07, 0.1],
    "eta": [0.01, 0.05, 0.1, 0.2],
    "k_min": [0.3, 0.4, 0.5, 0.6, 0.7],
    "covariance": ["paper", "average"],
}


def method(key: str) -> Method:
    return next(m for m in METHODS if m.key == key)


@dataclasses.dataclass(frozen=True)
class Task:
    key: str
    task: str
    episodes: int
    settings: dict
    title: str
    higher_is_better: bool = False
    tuned: bool = True  # part of the --full sensitivity study

    @property
    def better(self) -> str:
        return "higher" if self.higher_is_better else "lower"


# Episodes: where the curves of both methods have flattened (Mountain Car by ~50, Acrobot's
# clustering still creeps down at 100).
TASKS = (
    Task("mountain_car", "mountain_car", 100, {}, "Mountain Car"),
    Task("acrobot", "acrobot", 150, {}, "Acrobot"),
    Task(
        "cartpole",
        "cartpole",
        100,
        {},
        "Cart-Pole, +1 per step (as the paper states)",
        True,
        tuned=False,
    ),
    Task(
        "cartpole_rlglue_reward",
        "cartpole",
        100,
        {"reward": "rlglue"},
        "Cart-Pole, RL-Library's reward (0 per step, -1 on failure)",
        True,
    ),
)


def experiment(
    task: Task, m: Method, settings: dict, runs: int, seed: int, label: str
) -> Experiment:
    return Experiment(
        task=task.task,
        basis=m.basis,
        variant="rlglue",
        settings={**task.settings, **m.settings, **settings},
        episodes=task.episodes,
        runs=runs,
        seed=seed,
        label=label,
    )


def paper_jobs(out: Path, tasks=TASKS, runs: int = RUNS) -> dict[tuple[str, str], tuple]:
    return {
        (t.key, m.key): (
            experiment(t, m, {}, runs, REPORT_SEED, m.label),
            out / "paper" / t.key / m.key,
        )
        for t in tasks
        for m in METHODS
    }


def tuning_jobs(out: Path, tasks=TASKS, runs: int = TUNING_RUNS) -> dict[tuple, tuple]:
    """(task, method, setting, value) -> job: every method's alpha grid, then the clustering's
    sensitivity to its other settings."""
    grid = [(m, "alpha", v) for m in METHODS for v in TUNING_GRIDS[m.key]]
    grid += [(method("kernel_clustering"), k, v) for k, vs in SENSITIVITY.items() for v in vs]
    jobs = {}
    for t in (t for t in tasks if t.tuned):
        for m, setting, value in grid:
            label = f"{setting}={value}"
            jobs[t.key, m.key, setting, value] = (
                experiment(t, m, {setting: value}, runs, TUNING_SEED, label),
                out / "tuning" / t.key / m.key / label,
            )
    return jobs


def best_settings(task: Task, tuning: dict[tuple, Results]) -> dict[str, dict]:
    """Per method, the alpha of its tuning grid with the best conservative score."""
    best = {}
    for m in METHODS:
        candidates = {k: r for k, r in tuning.items() if k[:3] == (task.key, m.key, "alpha")}
        key = min(
            candidates,
            key=lambda k: conservative_bound(candidates[k].per_run_mean(), task.higher_is_better),
        )
        best[m.key] = {"alpha": key[3]}
    return best


def reproduce(
    out: Path,
    report_dir: Path | None = None,
    full: bool = False,
    workers: int | None = None,
    stream=sys.stderr,
) -> Path:
    """Run everything (resuming what exists under ``out``); write REPORT.md, REPORT.json and
    the figures."""
    start = time.monotonic()
    report_dir = report_dir or out
    paper = paper_jobs(out)
    kept: list[int] = []
    results = dict(
        zip(paper, _run(paper, workers, stream, "paper's experiment", kept), strict=True)
    )
    tuning, tuned = {}, {}
    if full:
        jobs = tuning_jobs(out)
        tuning = dict(zip(jobs, _run(jobs, workers, stream, "tuning", kept), strict=True))
        best_jobs = {}
        for t in (t for t in TASKS if t.tuned):
            for key, settings in best_settings(t, tuning).items():
                m = method(key)
                label = f"{m.short}, tuned α = {settings['alpha']}"
                best_jobs[t.key, key] = (
                    experiment(t, m, settings, RUNS, REPORT_SEED, label),
                    out / "tuned" / t.key / key,
                )
        tuned = dict(zip(best_jobs, _run(best_jobs, workers, stream, "tuned", kept), strict=True))
    say(stream, "reproduce: statistics (bootstrap intervals, permutation tests) and figures")
    seconds = time.monotonic() - start
    report = write_report(report_dir, results, tuning, tuned, seconds, full, sum(kept))
    say(stream, f"report: {report}\nfigures: {report_dir / 'figures'}")
    return report


def _run(jobs: dict, workers, stream, name, kept: list[int]) -> list[Results]:
    """Run ``jobs``; ``kept`` gains the number of runs an earlier invocation had finished."""
    run_experiments(list(jobs.values()), workers, stream, name, kept.append)
    return [load_results(folder) for _, folder in jobs.values()]


# ---- the report -------------------------------------------------------------------------------


def row_record(task: Task, key: str, result: Results) -> dict:
    """One table row, as REPORT.json holds it."""
    mean_all, ci_all = mean_interval(result.per_run_mean())
    mean_last, ci_last = mean_interval(result.per_run_mean(last=FINAL_EPISODES))
    return {
        "task": task.key,
        "method": key,
        "label": result.experiment.label,
        "settings": result.meta["resolved_settings"],
        "n_runs": int(result.steps.shape[0]),
        "n_diverged": result.diverged_runs,
        "mean_all": mean_all,
        "ci_all": list(ci_all),
        "mean_last10": mean_last,
        "ci_last10": list(ci_last),
        "basis_size": _final_basis_size(result),
        "learning_seconds": result.wall_seconds,
    }


def _final_basis_size(result: Results) -> float | None:
    """Mean basis size at the end over the runs that reached it (None: every run diverged)."""
    final = result.records["basis_size"][:, -1]
    final = final[np.isfinite(final)]
    return float(final.mean()) if final.size else None


def _row(record: dict) -> str:
    size = "—" if record["basis_size"] is None else f"{record['basis_size']:,.0f}"
    return (
        f"| {record['label']} | {interval_text(record['mean_all'], record['ci_all'])} "
        f"| {interval_text(record['mean_last10'], record['ci_last10'])} "
        f"| diverged {record['n_diverged']}/{record['n_runs']} "
        f"| {size} | {record['learning_seconds']:,.0f} |"
    )


def claim_record(claim: str, task: Task, results: dict, baseline: str, last: int | None) -> dict:
    """The claim "the clustering is better than ``baseline``" on one task and metric."""
    a = results[task.key, "kernel_clustering"].per_run_mean(last=last)
    b = results[task.key, baseline].per_run_mean(last=last)
    comparison = compare(a, b, task.higher_is_better)
    metric = f"mean steps per episode, last {last} episodes" if last else "mean steps per episode"
    return {
        "claim": claim,
        "task": task.key,
        "baseline": baseline,
        "baseline_label": results[task.key, baseline].experiment.label,
        "metric": metric,
        "clustering_mean": float(a.mean()),
        "baseline_mean": float(b.mean()),
        "difference": comparison.difference,
        "ci": list(comparison.ci),
        "p_value": comparison.p_value,
        "cliffs_delta": comparison.cliffs_delta,
        "test": comparison.test,
        "verdict": comparison.verdict,
    }


def _claim_line(task: Task, record: dict) -> str:
    low, high = record["ci"]
    power = (
        f"; the interval is {high - low:,.0f} steps wide, so a difference smaller than that "
        "could not be shown with these runs"
        if record["verdict"] == "not shown"
        else ""
    )
    return (
        f"{task.title}, {record['metric']} ({task.better} is better): kernel clustering "
        f"{record['clustering_mean']:,.0f} vs {record['baseline_label']} "
        f"{record['baseline_mean']:,.0f}; difference {record['difference']:+,.0f}, 95% CI "
        f"[{low:+,.0f}, {high:+,.0f}], permutation p = {record['p_value']:.3g}, Cliff's δ = "
        f"{record['cliffs_delta']:+.2f} → **{record['verdict']}**{power}"
    )


CLAIMS = (
    (
        "Claim 1",
        "kernel clustering converges faster than O(3) Fourier on all three tasks (mean steps "
        "per episode over all episodes: the area under the learning curve)",
        None,
        ("mountain_car", "acrobot", "cartpole", "cartpole_rlglue_reward"),
    ),
    (
        "Claim 2",
        "it finds better final policies on Mountain Car and Acrobot (mean of the last 10 episodes)",
        FINAL_EPISODES,
        ("mountain_car", "acrobot"),
    ),
)


def claim_records(results: dict, tasks=TASKS) -> list[dict]:
    records = []
    present = {key[0] for key in results}
    for name, _, last, task_keys in CLAIMS:
        for baseline in BASELINES:
            for t in tasks:
                if t.key in task_keys and t.key in present:
                    records.append(claim_record(name, t, results, baseline, last))
    return records


def _claims_section(records: list[dict], tasks=TASKS) -> list[str]:
    """Per claim and baseline, the overall verdict (supported only where every task supports
    it), then a line per task."""
    lines = [
        f"Test for every line: {TEST_NAME}; a claim is supported where the interval lies "
        "entirely on the clustering's better side and p < 0.05, contradicted where both say the "
        "opposite, and not shown otherwise.\n"
    ]
    by_key = {t.key: t for t in tasks}
    for name, text, _, _ in CLAIMS:
        for baseline in BASELINES:
            rows = [r for r in records if r["claim"] == name and r["baseline"] == baseline]
            if not rows:
                continue
            supported = all(r["verdict"] == "supported" for r in rows)
            overall = "supported" if supported else "not supported"
            against = method(baseline).short
            lines.append(f"**{name}** — {text}; against {against}: **{overall}**.\n")
            lines += [f"- {_claim_line(by_key[r['task']], r)}" for r in rows]
            lines.append("")
    return lines


def _table(rows: list[dict], task: Task, episodes: int) -> list[str]:
    return [
        f"**{task.title}** — {episodes} episodes, {rows[0]['n_runs']} runs, steps per episode "
        f"({task.better} is better)\n",
        "| method | all episodes | last 10 episodes | diverged | basis functions at the end "
        "| learning time (s, all runs) |",
        "|---|---|---|---|---|---|",
        *(_row(r) for r in rows),
        "",
    ]


def _results_section(rows: list[dict], figure: str, title: str) -> list[str]:
    lines = [f"## {title}\n", f"![learning curves](figures/{figure}.png)\n"]
    for t in TASKS:
        task_rows = [r for r in rows if r["task"] == t.key]
        if task_rows:
            lines += _table(task_rows, t, t.episodes)
    return lines


def _tuning_section(tuning: dict, chosen: dict, report_dir: Path) -> list[str]:
    table: dict[str, dict[str, list]] = {}
    for (task_key, key, setting, value), result in tuning.items():
        task = next(t for t in TASKS if t.key == task_key)
        line = f"{figures.TASK_TITLES[task.task]}, {method(key).short}"
        name = setting if key == "kernel_clustering" else f"{setting} (Fourier)"
        table.setdefault(name, {}).setdefault(line, []).append(
            (value, *mean_interval(result.per_run_mean()))
        )
    figures.sensitivity(
        table,
        report_dir / "figures" / "sensitivity",
        title="Tuning seeds: one setting at a time; mean over runs, 95% bootstrap intervals",
    )
    lines = [
        "## Tuning and sensitivity (tuning seeds)\n",
        f"Each point: {TUNING_RUNS} runs on seeds spawned from seed {TUNING_SEED} (never "
        "reported), one setting changed from the method's paper settings; y = mean steps per "
        "episode over all episodes, diverged runs counted as failures (Cart-Pole with "
        "RL-Library's reward: higher is better). **The same budget for every method**: α on a "
        "6-point log grid around its default, the same tuning seeds; the clustering's other "
        "settings (σ0, η, k_min, covariance rule) are shown for sensitivity only and are not "
        "used to choose. **Criterion**: the α whose 95% interval has the best bound on the bad "
        "side (the upper bound where lower is better), which favours settings that are good on "
        "every seed over settings on the edge of stability.\n",
        "![sensitivity](figures/sensitivity.png)\n",
        "| task | method | setting | value | mean steps, all episodes [95% CI] | diverged | "
        "chosen |",
        "|---|---|---|---|---|---|---|",
    ]
    for (task_key, key, setting, value), result in tuning.items():
        mean, interval = mean_interval(result.per_run_mean())
        pick = "✓" if setting == "alpha" and chosen[task_key][key]["alpha"] == value else ""
        lines.append(
            f"| {task_key} | {key} | {setting} | {value} | {interval_text(mean, interval)} "
            f"| {result.diverged_runs}/{result.steps.shape[0]} | {pick} |"
        )
    return [*lines, ""]


def _learning_minutes(*groups: dict) -> float:
    return sum(r.wall_seconds for group in groups for r in group.values()) / 60


def _rows(results: dict) -> list[dict]:
    by_key = {t.key: t for t in TASKS}
    return [row_record(by_key[t], m, r) for (t, m), r in results.items()]


def write_report(
    report_dir: Path,
    results: dict,
    tuning: dict,
    tuned: dict,
    seconds: float,
    full: bool,
    kept: int = 0,
) -> Path:
    """REPORT.md, REPORT.json and the figures; ``kept``: runs that an earlier, interrupted
    invocation finished (the report says so only if there were any)."""
    report_dir.mkdir(parents=True, exist_ok=True)
    fig_dir = report_dir / "figures"
    paper_results = list(results.values())
    figures.learning_curves(
        paper_results, fig_dir / "figure1", window=5, title="Figure 1, reproduced: paper settings"
    )
    figures.basis_sizes(paper_results, fig_dir / "basis_size")
    mc_agent = agent_file(results["mountain_car", "kernel_clustering"].folder, 0)
    figures.mountain_car_clusters(mc_agent, fig_dir / "mountain_car_clusters")
    paper_rows, paper_claims = _rows(results), claim_records(results)
    lines = [
        "# Reproducing Tziortziotis & Blekas (2012), Figure 1\n",
        f"Written by `okbc reproduce{' --full' if full else ''}` on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC: okbc {okbc.__version__}, revision "
        f"`{source_revision()}`, Python {platform.python_version()}, {os.cpu_count()} cores. "
        f"Learning time summed over all runs: {_learning_minutes(results, tuning, tuned):.0f} "
        f"minutes (runs in parallel over the cores; this invocation: {seconds / 60:.1f} "
        "minutes"
        + (f"; it kept {kept} runs that an earlier, interrupted one had finished" if kept else "")
        + "). "
        "The same numbers, machine-readable: `REPORT.json`.\n",
        "## Setup\n",
        "The paper's Section 4: the RL-Glue (RL-Library) variants of its three tasks, fixed "
        "starts, no time limit but okbc's cap of 10,000 steps per episode; SARSA(λ) with "
        "γ = 1, λ = 0.9, accumulating traces; "
        f"{RUNS} runs per task and method on seeds spawned from seed {REPORT_SEED}.\n",
        "- **Kernel clustering**, the paper's values: k_min = 0.5, η = 0.05, p = 0.8 for the "
        "creating action, α = 0.05, greedy actions with random tie-breaking (Algorithm 1). "
        "okbc's choices where the paper is silent (see the README): states scaled to [0, 1] by "
        "the task's bounds (Cart-Pole: RL-Library's task-spec ranges), σ0 = 0.03 of each range, "
        "pseudo-count 1/0.8 (the creating visit counts once), Eq. 14 as printed, new weights "
        "U(-0.01, 0.01), cluster update before the TD update (Algorithm 1's order).",
        "- **O(3) Fourier, RL-Library's 2009 agent** — the paper's baseline: 4^d features per "
        "action, α = 0.01 on every feature (no 1/‖c‖ scaling), ε = 0.01, as the 'Sarsa Lambda "
        "Fourier Basis' agent stood in 2009-2010, before the paper.",
        "- **O(3) Fourier, α/‖c‖**: Konidaris et al.'s per-feature step sizes (which entered "
        "RL-Library's agent only in October 2012), α = 0.01, greedy actions.\n",
        "**Scoring.** A run whose TD error diverged counts as failed: its remaining episodes "
        "take the step cap (10,000), or 0 steps on Cart-Pole where longer is better, and every "
        "table says how many runs diverged (the raw records keep `nan`). Means are over runs; "
        "intervals are bootstrap 95% intervals (BCa, 10,000 resamples) of the mean of per-run "
        "means. Figures: steps per episode, mean over runs with a 95% bootstrap band, 5-episode "
        "moving average, log scale.\n",
        *_results_section(paper_rows, "figure1", "Results with the paper's settings"),
        "![basis size](figures/basis_size.png)\n",
        "![Mountain Car clusters](figures/mountain_car_clusters.png)\n",
        "## The paper's claims, as measured (paper settings)\n",
        *_claims_section(paper_claims),
        "",
    ]
    data = {
        "generated": f"{datetime.now(UTC):%Y-%m-%dT%H:%M:%SZ}",
        "okbc_version": okbc.__version__,
        "source_revision": source_revision(),
        "test": TEST_NAME,
        "paper": {"rows": paper_rows, "claims": paper_claims},
    }
    if full:
        chosen = {t.key: best_settings(t, tuning) for t in TASKS if t.tuned}
        figures.learning_curves(
            list(tuned.values()),
            fig_dir / "figure1_tuned",
            window=5,
            title="Each method at its tuned α (chosen on tuning seeds)",
        )
        lines += _tuning_section(tuning, chosen, report_dir)
        tuned_rows, tuned_claims = _rows(tuned), claim_records(tuned)
        lines += _results_section(
            tuned_rows,
            "figure1_tuned",
            "Each method at its tuned α (chosen on tuning seeds, reported on the report seeds)",
        )
        lines += [
            "## The paper's claims, as measured (tuned α)\n",
            *_claims_section(tuned_claims, [t for t in TASKS if t.tuned]),
            "",
        ]
        data["tuning"] = {
            "seed": TUNING_SEED,
            "runs": TUNING_RUNS,
            "criterion": "best bound of the tuning mean's bootstrap 95% interval on the bad side",
            "grids": {k: {"alpha": v} for k, v in TUNING_GRIDS.items()},
            "chosen": chosen,
        }
        data["tuned"] = {"rows": tuned_rows, "claims": tuned_claims}
    atomic_write_text(report_dir / "REPORT.json", json.dumps(data, indent=2) + "\n")
    report = report_dir / "REPORT.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report
