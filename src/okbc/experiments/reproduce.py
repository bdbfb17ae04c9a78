"""``okbc reproduce``: the paper's experiment (Section 4, Figure 1), measured and reported.

The paper's setting: its three tasks in their RL-Glue variants, ``KernelClustering`` against
``Fourier(order=3)``, 10 runs each, gamma = 1, lambda = 0.9, k_min = 0.5, eta = 0.05,
alpha = 0.05 for the clustering (the paper's "about 0.05") and RL-Library's 0.01 for its Fourier
agent. Cart-Pole runs twice: with +1 per step as the paper states, and with RL-Library's 0/-1.

``--full`` adds, on tuning seeds that are never reported: a sensitivity study of the clustering
(sigma0, alpha, eta, k_min, the covariance rule, one at a time around the defaults) and of the
Fourier step size; then the best setting found for each method runs on the report seeds.
"""

from __future__ import annotations

import dataclasses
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
from okbc.experiments.results import Results, difference_ci, load_results, mean_ci
from okbc.experiments.runner import run_experiments, source_revision

REPORT_SEED = 0
TUNING_SEED = 1000
RUNS = 10
TUNING_RUNS = 5
PAPER_FOURIER_ALPHA = 0.01  # RL-Library's "Sarsa Lambda Fourier Basis" agent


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
SWEEPS = {
    "sigma0": [0.02, 0.03, 0.05, 0.07, 0.1],
    "alpha": [0.02, 0.05, 0.1, 0.2],
    "eta": [0.01, 0.05, 0.1, 0.2],
    "k_min": [0.3, 0.4, 0.5, 0.6, 0.7],
    "covariance": ["paper", "average"],
}
FOURIER_ALPHAS = [0.001, 0.002, 0.005, 0.01, 0.02]
METHODS = {"kernel_clustering": "kernel clustering", "fourier": "O(3) Fourier"}


def experiment(
    task: Task, basis: str, settings: dict, runs: int, seed: int, label: str
) -> Experiment:
    return Experiment(
        task=task.task,
        basis=basis,
        variant="rlglue",
        settings={**task.settings, **settings},
        episodes=task.episodes,
        runs=runs,
        seed=seed,
        label=label,
    )


def paper_jobs(out: Path, tasks=TASKS, runs: int = RUNS) -> dict[tuple[str, str], tuple]:
    return {
        (t.key, basis): (
            experiment(t, basis, settings, runs, REPORT_SEED, METHODS[basis]),
            out / "paper" / t.key / basis,
        )
        for t in tasks
        for basis, settings in (
            ("kernel_clustering", {}),
            ("fourier", {"alpha": PAPER_FOURIER_ALPHA}),
        )
    }


def tuning_jobs(out: Path, tasks=TASKS, runs: int = TUNING_RUNS) -> dict[tuple, tuple]:
    jobs = {}
    for t in (t for t in tasks if t.tuned):
        for setting, values in SWEEPS.items():
            for value in values:
                label = f"{setting}={value}"
                jobs[t.key, "kernel_clustering", setting, value] = (
                    experiment(t, "kernel_clustering", {setting: value}, runs, TUNING_SEED, label),
                    out / "tuning" / t.key / "kernel_clustering" / label,
                )
        for alpha in FOURIER_ALPHAS:
            jobs[t.key, "fourier", "alpha", alpha] = (
                experiment(t, "fourier", {"alpha": alpha}, runs, TUNING_SEED, f"alpha={alpha}"),
                out / "tuning" / t.key / "fourier" / f"alpha={alpha}",
            )
    return jobs


def score(result: Results, task: Task) -> float:
    """Mean steps per episode over all episodes, signed so that lower is always better."""
    value = float(result.steps.mean())
    return -value if task.higher_is_better else value


def best_settings(task: Task, tuning: dict[tuple, Results]) -> dict[str, dict]:
    """Per method, the tuning configuration with the best score (the default is one of them)."""
    best = {}
    for basis in METHODS:
        candidates = {k: r for k, r in tuning.items() if k[0] == task.key and k[1] == basis}
        key = min(candidates, key=lambda k: score(candidates[k], task))
        best[basis] = {key[2]: key[3]}
    return best


def reproduce(
    out: Path,
    report_dir: Path | None = None,
    full: bool = False,
    workers: int | None = None,
    stream=sys.stderr,
) -> Path:
    """Run everything (resuming what exists under ``out``); write REPORT.md and the figures."""
    start = time.monotonic()
    report_dir = report_dir or out
    paper = paper_jobs(out)
    results = dict(zip(paper, _run(paper, workers, stream, "paper's experiment"), strict=True))
    tuning, tuned = {}, {}
    if full:
        jobs = tuning_jobs(out)
        tuning = dict(zip(jobs, _run(jobs, workers, stream, "sensitivity study"), strict=True))
        best_jobs = {}
        for t in (t for t in TASKS if t.tuned):
            for basis, settings in best_settings(t, tuning).items():
                label = f"{METHODS[basis]}, tuned ({_describe(settings)})"
                best_jobs[t.key, basis] = (
                    experiment(t, basis, settings, RUNS, REPORT_SEED, label),
                    out / "tuned" / t.key / basis,
                )
        tuned = dict(
            zip(best_jobs, _run(best_jobs, workers, stream, "tuned settings"), strict=True)
        )
    report = write_report(report_dir, results, tuning, tuned, time.monotonic() - start, full)
    print(f"report: {report}\nfigures: {report_dir / 'figures'}", file=stream)
    return report


def _run(jobs: dict, workers, stream, name) -> list[Results]:
    run_experiments(list(jobs.values()), workers, stream, name)
    return [load_results(folder) for _, folder in jobs.values()]


def _describe(settings: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in settings.items()) or "defaults"


# ---- the report -------------------------------------------------------------------------------


def _fmt(mean: float, ci: float) -> str:
    return f"{mean:,.0f} ± {ci:,.0f}" if np.isfinite(ci) else f"{mean:,.0f}"


def _row(result: Results) -> str:
    all_mean, all_ci = mean_ci(result.per_run_mean())
    last_mean, last_ci = mean_ci(result.per_run_mean(last=10))
    size, _ = mean_ci(result.records["basis_size"][:, -1])
    label = result.experiment.label
    if result.diverged_runs:
        label += (
            f" — {result.diverged_runs} of {result.steps.shape[0]} runs diverged, "
            "left out of the means"
        )
    return (
        f"| {label} | {_fmt(all_mean, all_ci)} | {_fmt(last_mean, last_ci)} "
        f"| {size:,.0f} | {result.wall_seconds:,.0f} |"
    )


def _verdict(
    task: Task, clustering: Results, fourier: Results, last: int | None
) -> tuple[str, str]:
    """(verdict, sentence) for 'clustering is better than Fourier' on this task."""
    a, b = clustering.per_run_mean(last=last), fourier.per_run_mean(last=last)
    diff, ci = difference_ci(a, b)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]  # diverged runs are left out
    sign = -1.0 if task.higher_is_better else 1.0  # negative signed difference: clustering better
    lo, hi = sorted((sign * (diff - ci), sign * (diff + ci)))
    if hi < 0:
        verdict = "supported"
    elif lo > 0:
        verdict = "contradicted"
    else:
        verdict = "not shown"
    what = f"last {last} episodes" if last else "all episodes"
    sentence = (
        f"{task.title}: mean steps per episode over {what}, kernel clustering "
        f"{a.mean():,.0f} vs O(3) Fourier {b.mean():,.0f} ({task.better} is better); "
        f"difference {diff:+,.0f} ± {ci:,.0f} (95% CI) → **{verdict}**"
    )
    return verdict, sentence


def _claim(claim: str, results: dict, tasks, last: int | None) -> list[str]:
    """The claim's overall verdict (supported only where every task supports it), then a line
    per task."""
    verdicts = [
        _verdict(t, results[t.key, "kernel_clustering"], results[t.key, "fourier"], last)
        for t in tasks
    ]
    overall = "supported" if all(v == "supported" for v, _ in verdicts) else "not supported"
    return [f"{claim}: **{overall}** by these runs.\n", *(f"- {line}" for _, line in verdicts), ""]


def _claims(results: dict, tasks=TASKS) -> list[str]:
    final_tasks = [t for t in tasks if t.task in ("mountain_car", "acrobot")]
    return [
        *_claim(
            "**Claim 1** — kernel clustering converges faster than O(3) Fourier on all three "
            "tasks (area under the learning curve)",
            results,
            tasks,
            None,
        ),
        *_claim(
            "**Claim 2** — it finds better final policies on Mountain Car and Acrobot (mean "
            "of the last 10 episodes)",
            results,
            final_tasks,
            10,
        ),
    ]


def _results_section(results: dict, figure: str, title: str) -> list[str]:
    lines = [f"## {title}\n", f"![learning curves](figures/{figure}.png)\n"]
    for t in TASKS:
        rows = [results[k] for k in results if k[0] == t.key]
        if not rows:
            continue
        lines += [
            f"**{t.title}** — {t.episodes} episodes, {rows[0].steps.shape[0]} runs, "
            f"steps per episode ({t.better} is better)\n",
            "| method | all episodes | last 10 episodes | basis functions at the end | "
            "learning time (s, all runs) |",
            "|---|---|---|---|---|",
            *(_row(r) for r in rows),
            "",
        ]
    return lines


def _sensitivity_section(tuning: dict, report_dir: Path) -> list[str]:
    table: dict[str, dict[str, list]] = {}
    for (task_key, basis, setting, value), result in tuning.items():
        if basis != "kernel_clustering":
            continue
        mean, ci = mean_ci(result.per_run_mean())
        task = next(t for t in TASKS if t.key == task_key)
        line = f"{figures.TASK_TITLES[task.task]} ({task.better} is better)"
        table.setdefault(setting, {}).setdefault(line, []).append((value, mean, ci))
    figures.sensitivity(
        table,
        report_dir / "figures" / "sensitivity",
        title="Kernel clustering, one setting at a time (tuning seeds): mean "
        "over runs, 95% confidence intervals",
    )
    lines = [
        "## Sensitivity (tuning seeds)\n",
        f"Each point: {TUNING_RUNS} runs on seed {TUNING_SEED} (never reported), one setting "
        "changed from the defaults; y = mean steps per episode over all episodes (Cart-Pole "
        "with RL-Library's reward: higher is better). covariance: paper = Eq. 14 as printed, "
        "average = the running-average form.\n",
        "![sensitivity](figures/sensitivity.png)\n",
        "| task | method | setting | value | mean steps, all episodes (± 95% CI) |",
        "|---|---|---|---|---|",
    ]
    for (task_key, basis, setting, value), result in tuning.items():
        mean, ci = mean_ci(result.per_run_mean())
        lines.append(f"| {task_key} | {METHODS[basis]} | {setting} | {value} | {_fmt(mean, ci)} |")
    return [*lines, ""]


def _learning_minutes(*groups: dict) -> float:
    return sum(r.wall_seconds for group in groups for r in group.values()) / 60


def write_report(
    report_dir: Path, results: dict, tuning: dict, tuned: dict, seconds: float, full: bool
) -> Path:
    report_dir.mkdir(parents=True, exist_ok=True)
    fig_dir = report_dir / "figures"
    paper_results = list(results.values())
    figures.learning_curves(
        paper_results, fig_dir / "figure1", window=5, title="Figure 1, reproduced: paper settings"
    )
    figures.basis_sizes(paper_results, fig_dir / "basis_size")
    mc_agent = results["mountain_car", "kernel_clustering"].folder / "runs" / "run-0000.agent.npz"
    figures.mountain_car_clusters(mc_agent, fig_dir / "mountain_car_clusters")
    lines = [
        "# Reproducing Tziortziotis & Blekas (2012), Figure 1\n",
        f"Written by `okbc reproduce{' --full' if full else ''}` on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC: okbc {okbc.__version__}, revision "
        f"`{source_revision()}`, Python {platform.python_version()}, {os.cpu_count()} cores. "
        f"Learning time summed over all runs: {_learning_minutes(results, tuning, tuned):.0f} "
        f"minutes (runs in parallel over the cores; this invocation: {seconds / 60:.1f} "
        "minutes, runs finished by an earlier, interrupted invocation are kept).\n",
        "## Setup\n",
        "The paper's Section 4: the RL-Glue (RL-Library) variants of its three tasks, fixed "
        "starts, no time limit but okbc's cap of 10,000 steps per episode; SARSA(λ) with "
        "γ = 1, λ = 0.9, greedy actions with random tie-breaking (Algorithm 1), accumulating "
        f"traces; {RUNS} runs per task and method on seeds spawned from seed {REPORT_SEED}.\n",
        "- **Kernel clustering**, the paper's values: k_min = 0.5, η = 0.05, p = 0.8 for the "
        "creating action, α = 0.05. okbc's choices where the paper is silent (see the README): "
        "states scaled to [0, 1] by the task's bounds (Cart-Pole: RL-Library's task-spec ranges), "
        "σ0 = 0.03 of each range, pseudo-count 1/0.8 (the creating visit counts once), Eq. 14 as "
        "printed, new weights U(-0.01, 0.01), cluster update before the TD update (Algorithm "
        "1's order).",
        f"- **O(3) Fourier**: 4^d features per action, α = {PAPER_FOURIER_ALPHA} (RL-Library's "
        "Fourier agent) scaled by 1/‖c‖.\n",
        "Figure: steps per episode, mean over runs with a 95% confidence band, 5-episode moving "
        "average, log scale. Tables: mean steps per episode, ± the 95% confidence interval over "
        "runs.\n",
        *_results_section(results, "figure1", "Results with the paper's settings"),
        "![basis size](figures/basis_size.png)\n",
        "![Mountain Car clusters](figures/mountain_car_clusters.png)\n",
        "## The paper's claims, as measured (paper settings)\n",
        *_claims(results),
        "",
    ]
    if full:
        figures.learning_curves(
            list(tuned.values()),
            fig_dir / "figure1_tuned",
            window=5,
            title="Each method at its best setting (tuned on other seeds)",
        )
        lines += _sensitivity_section(tuning, report_dir)
        lines += _results_section(
            tuned,
            "figure1_tuned",
            "Each method at its best setting (chosen on tuning seeds, "
            "reported on the report seeds)",
        )
        lines += [
            "## The paper's claims, as measured (best settings)\n",
            *_claims(tuned, [t for t in TASKS if t.tuned]),
            "",
        ]
    report = report_dir / "REPORT.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report
