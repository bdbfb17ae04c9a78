"""BENCHMARK.md, BENCHMARK.json and the figures, from the rows."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from datetime import UTC, datetime
from pathlib import Path

import okbc
from okbc import figures
from okbc._io import atomic_write_text
from okbc.agents import LEARNERS
from okbc.experiments.benchmark.aggregate import AGGREGATE_TASKS, aggregate
from okbc.experiments.benchmark.protocol import (
    CARTPOLE_CAP,
    COLLAPSE_FACTOR,
    CONFIRMATION_SEED,
    DEVELOPMENT,
    FULL,
    NEW_BASIS,
    NOT_RUN,
    ONLINE_BASES,
    PAPER_METHOD,
    REPORT_SEED,
    TUNING_SEED,
    Suite,
    Task,
)
from okbc.experiments.benchmark.rows import (
    new_basis_verdicts,
    sutton_barto_record,
    task_rows,
)
from okbc.experiments.runner import source_revision
from okbc.experiments.statistics import (
    TEST_NAME,
    interval_text,
)

TOP_CURVES = 4  # methods per task in the learning-curve figure
TOP_COSTS = 3  # methods named for their learning time
BLOCKS = ("report", "confirmation")


def _learning_text(suite: Suite, learning_seconds: dict[str, dict[str, float]]) -> str:
    """Each phase's learning time and the methods that took the most, summed over units."""
    phases = {phase: sum(s.values()) for phase, s in learning_seconds.items()}
    methods: dict[str, float] = {}
    for seconds in learning_seconds.values():
        for method, s in seconds.items():
            methods[method] = methods.get(method, 0.0) + s
    total = sum(phases.values()) or 1.0
    most = sorted(methods.items(), key=lambda kv: -kv[1])[:TOP_COSTS]
    return (
        "Learning time, summed over units (minutes): "
        + ", ".join(f"{phase} {s / 60:,.0f}" for phase, s in phases.items())
        + "; the most: "
        + ", ".join(f"{suite.method(m).title} {s / 60:,.0f} ({s / total:.0%})" for m, s in most)
        + "."
    )


def _wall_time_text(invocations: list[dict]) -> str:
    """The wall time of every invocation that ran on the results folder (each resumes the units
    the earlier ones finished), this one included."""
    timed = [i["seconds"] for i in invocations if i["seconds"] is not None]
    text = f"Wall time: {sum(timed) / 60:,.1f} minutes" + (
        f" over {len(invocations)} invocations (" + ", ".join(f"{s / 60:,.1f}" for s in timed) + ")"
        if len(invocations) > 1
        else ""
    )
    untimed = len(invocations) - len(timed)
    if untimed:
        text += f", and {untimed} killed before recording its time (not counted)"
    return text + "."


def setting_text(setting: dict) -> str:
    """``key = value, ...``; an empty setting (an untuned method's grid and choice) is the
    method's defaults."""

    def text(value):
        if isinstance(value, dict):
            return "(" + setting_text(value) + ")"
        if isinstance(value, list):
            return "[" + ", ".join(text(v) for v in value) + "]"
        return str(value)

    return ", ".join(f"{k} = {text(v)}" for k, v in setting.items()) or "its defaults"


def _table(task: Task, rows: list[dict]) -> list[str]:
    better = "higher" if task.higher_is_better else "lower"
    confirmed = "confirmation" in rows[0]
    lines = [
        f"### {task.title}\n",
        f"{rows[0]['experiment']['episodes']} episodes, {rows[0]['n_runs']} report runs"
        + (f", {rows[0]['confirmation']['n_runs']} confirmation runs" if confirmed else "")
        + f"; mean steps per episode ({better} is better). Tied: not shown worse than the "
        "best. Collapsed: runs whose AUC is beyond "
        f"{COLLAPSE_FACTOR:g}× the best's mean. (edge: a setting chosen at an end of its grid, "
        "beyond which the best may lie.)\n",
        "| rank | method | all episodes (AUC) | last 10 | diverged | collapsed | vs best: "
        "difference [95% CI], Holm p | tied with best |"
        + (" confirmation AUC | confirmation: vs the best, Holm p |" if confirmed else "")
        + " steps/s | chosen |",
        "|---|---|---|---|---|---|---|---|" + ("---|---|" if confirmed else "") + "---|---|",
    ]
    for r in rows:
        tied = _tied_text(r)
        confirmation = ""
        if confirmed:
            c = r["confirmation"]
            verdict = _versus_text(c["vs_best"]) + f" ({c['verdict']})"
            confirmation = f" {interval_text(c['auc_mean'], c['auc_ci'])} | {verdict} |"
        lines.append(
            f"| {r['rank']} | {r['title']} | {interval_text(r['auc_mean'], r['auc_ci'])} | "
            f"{interval_text(r['final_mean'], r['final_ci'])} | {r['n_diverged']}/{r['n_runs']} | "
            f"{r['collapsed']:.0%} | {_versus_text(r['vs_best'])} | {tied} |{confirmation} "
            f"{r['steps_per_second']:,.0f} | {setting_text(r['chosen'])}"
            + "".join(f" (edge: {k})" for k in r["on_grid_edge"])
            + (f" (developed beyond the grid: {r['development']})" if r["development"] else "")
            + " |"
        )
    return [*lines, ""]


def _confirmed(row: dict) -> bool:
    """The row's verdict against the best holds in the confirmation block (or there is none)."""
    return "confirmation" not in row or row["confirmation"]["agrees"]


def _tied_text(row: dict) -> str:
    tied = "yes" if row["tied_with_best"] else "no"
    return tied if _confirmed(row) else f"{tied} (not confirmed)"


def _versus_text(vs: dict | None) -> str:
    if vs is None:
        return "—"
    return (
        f"{vs['difference']:+,.0f} [{vs['ci'][0]:+,.0f}, {vs['ci'][1]:+,.0f}], {vs['p_holm']:.2g}"
    )


def online_bases_section(suite: Suite, rows_by_task: dict[str, list[dict]]) -> list[str]:
    """Per task, each online basis's best learner (by AUC): the paper's clustering, okbc's
    state clustering and the field's (iFDD+, adaptive tile coding, rlpy's local Gaussians)."""
    lines = [
        "## Online bases side by side\n",
        "Each online basis with its best learner on the task (by the report runs' AUC, among "
        "those its row ran), from the tables above: the same tuning budget, seeds and "
        "statistics. Features: the weights a run's basis had at its end (mean over runs); "
        "µs per step: the learning time, agent and task, per transition.\n",
    ]
    for task in suite.tasks:
        rows = rows_by_task[task.key]
        best = [next((r for r in rows if r["family"] == f), None) for f in ONLINE_BASES]
        lines += [
            f"### {task.title}\n",
            "| online basis | best learner | rank of all | AUC | last 10 | tied with best | "
            "features at the end | µs per step |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for family, r in zip(ONLINE_BASES, best, strict=True):
            if r is None:
                continue
            lines.append(
                f"| {ONLINE_BASES[family]} | {LEARNERS[r['learner']].title} | "
                f"{r['rank']} of {len(rows)} | "
                f"{interval_text(r['auc_mean'], r['auc_ci'])} | "
                f"{interval_text(r['final_mean'], r['final_ci'])} | "
                f"{_tied_text(r)} | {r['features_at_end']:,.0f} | "
                f"{1e6 / r['steps_per_second']:.1f} |"
            )
        lines.append("")
    return lines


def clustering_standing(suite: Suite, rows_by_task: dict[str, list[dict]]) -> list[str]:
    """Where the paper's method (kernel clustering with SARSA(lambda)) and the clustering with
    any learner stand on each task."""
    lines = []
    for task in suite.tasks:
        rows = rows_by_task[task.key]
        paper = next((r for r in rows if r["method"] == PAPER_METHOD), None)
        if paper is None:
            continue
        best_kc = next(r for r in rows if r["family"] == "kernel_clustering")
        tied = "tied with the best" if paper["tied_with_best"] else "worse than the best"
        if not _confirmed(paper):
            tied += ", not confirmed by the confirmation block"
        line = (
            f"- {task.title}: the paper's method ranks {paper['rank']} of {len(rows)} "
            f"({interval_text(paper['auc_mean'], paper['auc_ci'])} against "
            f"{rows[0]['title']}'s {interval_text(rows[0]['auc_mean'], rows[0]['auc_ci'])}; {tied})"
        )
        if best_kc is not paper:
            line += (
                f"; the clustering's best learner here: {best_kc['title']}, rank {best_kc['rank']}"
            )
        lines.append(line + ".")
    return lines


def new_basis_section(suite: Suite, verdicts: dict) -> list[str]:
    if not verdicts["comparisons"]:
        return []
    titles = {t.key: t.title for t in suite.tasks}
    confirmed = "confirmation" in verdicts["comparisons"][0]
    lines = [
        f"## Where {ONLINE_BASES[NEW_BASIS]} stands\n",
        "Each of its methods against the best method of every other family "
        f"(AUC; {TEST_NAME}, Holm over these {len(verdicts['comparisons'])} comparisons in "
        "each block). *Beats it* needs the difference's interval to exclude 0, the adjusted "
        "p < 0.05, and the two methods' own intervals apart"
        + (
            "; a verdict is a finding only where the confirmation block gives the same one."
            if confirmed
            else "."
        )
        + "\n",
        "| task | method | AUC | rival | rival's AUC | difference [95% CI] | Holm p "
        "| verdict |"
        + (" confirmation: difference, Holm p, verdict | finding |" if confirmed else ""),
        "|---|---|---|---|---|---|---|---|" + ("---|---|" if confirmed else ""),
    ]
    for r in verdicts["comparisons"]:
        line = (
            f"| {titles[r['task']]} | {suite.method(r['method']).title} | "
            f"{interval_text(r['auc'][0], r['auc'][1:])} | "
            f"{suite.method(r['rival']).title} | "
            f"{interval_text(r['rival_auc'][0], r['rival_auc'][1:])} | "
            f"{_difference_text(r)} | {r['p_holm']:.2g} | {r['verdict']} |"
        )
        if confirmed:
            c = r["confirmation"]
            finding = r["verdict"] if r["agrees"] else "none: the blocks disagree"
            line += f" {_difference_text(c)}, {c['p_holm']:.2g}, {c['verdict']} | {finding} |"
        lines.append(line)
    for sb in verdicts["sutton_barto"]:
        title = suite.method(sb["method"]).title
        lines.append(
            f"\n{title[0].upper() + title[1:]}, on Sutton & Barto's protocol, mean over the first "
            f"{sb['report']['episodes']} episodes against their Fig. 12.10's best of about "
            f"{sb['report']['published']:.0f} (the interval's upper end decides): "
            + "; ".join(
                f"{block} block {interval_text(sb[block]['mean'], sb[block]['ci'])}, "
                + ("below it" if sb[block]["below_published"] else "not below it")
                for block in BLOCKS
                if block in sb
            )
            + "."
        )
    return [*lines, ""]


def _difference_text(r: dict) -> str:
    low, high = r["difference_ci"]
    return f"{r['difference']:+,.0f} [{low:+,.0f}, {high:+,.0f}]"


def _sutton_barto_section(record: dict | None) -> list[str]:
    if record is None:
        return []
    parts = []
    for block in BLOCKS:
        if block not in record:
            continue
        b = record[block]
        where = (
            "inside the interval"
            if b["published_within_ci"]
            else f"outside the interval (our mean {b['relative_difference']:+.1%} from theirs)"
        )
        parts.append(
            f"{block} block: {interval_text(b['mean'], b['ci'])} over {b['n_runs']} runs "
            f"(diverged {b['n_diverged']}), {where}"
        )
    first = record["report"]
    return [
        "## External check: Sutton & Barto's Fig. 12.10\n",
        f"{record['method']}, on Sutton & Barto's protocol (tiles over their position range "
        "[-1.2, 0.5] and velocity range [-0.07, 0.07]): mean steps per episode over the first "
        f"{first['episodes']} episodes, against their about {first['published']:.0f} (read "
        f"from their figure, 100 runs). " + "; ".join(parts) + ".\n",
    ]


def aggregate_section(numbers: dict | None, suite: Suite) -> list[str]:
    if numbers is None:
        return []
    titles = {t.key: t.title for t in suite.tasks}
    ranked = sorted(numbers["methods"].items(), key=lambda kv: -kv[1]["iqm"])
    confirmed = "confirmation" in ranked[0][1]

    def estimate(m, name):
        low, high = m[f"{name}_ci"]
        return f"{m[name]:.2f} [{low:.2f}, {high:.2f}]"

    lines = [
        "## One answer across tasks (rliable)\n",
        f"The methods that ran on every one of {', '.join(titles[t] for t in numbers['tasks'])}. "
        f"Normalised score: {numbers['normalisation']}. IQM (the mean of the "
        "middle half of all runs' scores) and mean over runs and tasks with stratified "
        f"bootstrap 95% intervals ({numbers['reps']:,} resamples), computed by rliable "
        "(Agarwal et al., NeurIPS 2021); higher is better. P(improves on the next): the "
        "probability that a report run of the method scores above a report run of the one "
        f"below it, averaged over tasks ({numbers['improvement_reps']} resamples for its "
        "interval; every pair is in BENCHMARK.json). The figures show the report block.\n",
        "![aggregate](figures/benchmark_aggregate.png)\n",
        "![performance profiles](figures/benchmark_profiles.png)\n",
        "![probability of improvement](figures/benchmark_improvement.png)\n",
        "| rank | method | IQM [95% CI] | mean [95% CI] | P(improves on the next) [95% CI] |"
        + (" confirmation IQM [95% CI] | confirmation mean [95% CI] |" if confirmed else ""),
        "|---|---|---|---|---|" + ("---|---|" if confirmed else ""),
    ]
    for rank, (method, m) in enumerate(ranked, 1):
        after = ranked[rank][0] if rank < len(ranked) else None
        improvement = "—"
        if after is not None:
            p, (low, high) = numbers["probability_of_improvement"][method][after]
            improvement = f"{p:.2f} [{low:.2f}, {high:.2f}]"
        lines.append(
            f"| {rank} | {suite.method(method).title} | {estimate(m, 'iqm')} | "
            f"{estimate(m, 'mean')} | {improvement} |"
            + (
                f" {estimate(m['confirmation'], 'iqm')} | {estimate(m['confirmation'], 'mean')} |"
                if confirmed
                else ""
            )
        )
    if confirmed:
        first = ranked[0][0]
        again = max(numbers["methods"], key=lambda k: numbers["methods"][k]["confirmation"]["iqm"])
        lines.append(
            f"\nFirst by IQM: {suite.method(first).title} in the report block; "
            + (
                "in the confirmation block too."
                if again == first
                else f"{suite.method(again).title} in the confirmation block: the blocks disagree."
            )
        )
    return [*lines, ""]


def write_report(
    report_dir: Path,
    suite: Suite,
    blocks: dict,
    chosen: dict,
    invocations: list[dict],
    learning_seconds: dict[str, float],
) -> Path:
    """``blocks``: the report block's results and the confirmation block's, by (task, method);
    ``invocations``: every invocation that ran on the folder, with its wall time (None: killed
    before it could say); ``learning_seconds``: each phase's learning time per method, summed
    over its units (whenever they ran)."""
    report_dir.mkdir(parents=True, exist_ok=True)
    protocol = suite.protocol
    results = blocks["report"]
    rows_by_task = {t.key: task_rows(t, blocks, chosen, suite) for t in suite.tasks}
    titles = {t.key: t.title for t in suite.tasks}
    fig_dir = report_dir / "figures"
    figures.ranking(rows_by_task, titles, fig_dir / "benchmark_ranking")
    top = [results[t, r["method"]] for t, rows in rows_by_task.items() for r in rows[:TOP_CURVES]]
    figures.learning_curves(
        top,
        fig_dir / "benchmark_curves",
        window=5,
        title=f"The {TOP_CURVES} best methods per task (report seeds)",
    )
    numbers = across_tasks(suite, blocks)
    if numbers is not None:
        labels = {m: suite.method(m).title for m in numbers["methods"]}
        figures.aggregate_intervals(numbers, labels, fig_dir / "benchmark_aggregate")
        figures.performance_profiles(numbers, labels, fig_dir / "benchmark_profiles")
        figures.improvement_matrix(numbers, labels, fig_dir / "benchmark_improvement")
    check = sutton_barto_record(suite, blocks)
    spent = _learning_text(suite, learning_seconds)
    short = (
        [
            f"**This is the short benchmark** ({suite.budget} settings per method, "
            f"{protocol.tuning_runs} tuning runs each, {protocol.report_runs} report runs, "
            f"{protocol.confirmation_runs} confirmation runs"
            + (f", at most {protocol.max_episodes} episodes" if protocol.max_episodes else "")
            + "): it checks that everything runs; its rankings are not evidence. `okbc "
            "benchmark --full` is the study.\n"
        ]
        if protocol != FULL
        else []
    )
    confirmation = (
        [
            f"- **Confirmation**: the same chosen settings, {protocol.confirmation_runs} runs on "
            f"seeds spawned from seed {CONFIRMATION_SEED}, after the report block. Each row's "
            "verdict against the best (tied or worse) is tested again on them, against the same "
            "best method; a verdict is a finding only where the two blocks agree, and the "
            "tables mark those that do not (*not confirmed*).",
        ]
        if protocol.confirmation_runs
        else []
    )
    lines = [
        "# okbc benchmark: every basis × learner, tuned alike\n",
        f"Written by `okbc benchmark{' --full' if protocol == FULL else ''}` on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC: okbc {okbc.__version__}, revision "
        f"`{source_revision()}`, Python {platform.python_version()}, {os.cpu_count()} cores. "
        f"{spent} {_wall_time_text(invocations)} "
        "Machine-readable: `BENCHMARK.json`.\n",
        *short,
        "## Protocol\n",
        f"- **The same budget for every method**: {suite.budget} settings (step sizes α, or "
        "online LSPI's regularisation, × values of the basis's main knob), "
        f"{protocol.tuning_runs} runs "
        f"each on seeds spawned from seed {TUNING_SEED}, never reported. **Choice**: the "
        "setting whose tuning mean (steps per episode over all episodes) has the best bound of "
        "its 95% interval on the bad side, which favours settings good on every seed over "
        "settings on the edge of stability.",
        f"- **Report**: the chosen setting, {protocol.report_runs} runs on seeds spawned from "
        f"seed {REPORT_SEED}. A diverged run counts as failed: its missing episodes at the "
        "task's step cap (0 steps on Cart-Pole, where longer is better). *Collapsed*: the "
        f"fraction of runs whose AUC is beyond {COLLAPSE_FACTOR:g}× the task's best mean (a "
        "third of it on Cart-Pole), the tail a mean hides.",
        *confirmation,
        f"- **Statistics**: {TEST_NAME}. Each method against the task's best; p-values "
        "Holm-adjusted over that family. A method is *tied with the best* unless the interval "
        "excludes 0 and the adjusted p < 0.05.",
        "- **Shared settings**: γ = 1, λ = 0.9 (every SARSA), greedy actions unless stated "
        "(online LSPI: ε = 0.1 decaying by 0.9999 per step), new weights 0 on fixed bases. "
        "Tile coding: 8 tilings; Acrobot and Cart-Pole hash them into 4,096 features; on "
        "Sutton & Barto's protocol they span their position range [-1.2, 0.5] (to the goal, "
        "not the bound 0.6) and velocity [-0.07, 0.07]. "
        f"Cart-Pole episodes stop at {CARTPOLE_CAP:,} steps; the other tasks at 10,000.",
        "- **Grids** (every combination; online LSPI keeps at most 128 features):",
        *(f"    - {m.title}: {setting_text(m.grid)}" for m in suite.methods),
        f"- **Development beyond the grid**: {DEVELOPMENT}.",
        f"- **Not run**: {NOT_RUN}.\n",
        "## Ranking (area under the learning curve)\n",
        "![ranking](figures/benchmark_ranking.png)\n",
        "![learning curves](figures/benchmark_curves.png)\n",
    ]
    for task in suite.tasks:
        lines += _table(task, rows_by_task[task.key])
    verdicts = new_basis_verdicts(suite, blocks, rows_by_task)
    lines += [
        *aggregate_section(numbers, suite),
        *online_bases_section(suite, rows_by_task),
        *new_basis_section(suite, verdicts),
        "## Where kernel clustering stands\n",
        *clustering_standing(suite, rows_by_task),
        "",
        *_sutton_barto_section(check),
    ]
    data = {
        "generated": f"{datetime.now(UTC):%Y-%m-%dT%H:%M:%SZ}",
        "okbc_version": okbc.__version__,
        "source_revision": source_revision(),
        "protocol": dataclasses.asdict(protocol),
        "seeds": {"tuning": TUNING_SEED, "report": REPORT_SEED, "confirmation": CONFIRMATION_SEED},
        "learning_seconds": learning_seconds,
        "invocations": invocations,
        "test": TEST_NAME,
        "rows": [r for rows in rows_by_task.values() for r in rows],
        "sutton_barto_check": check,
        "new_basis": verdicts,
        "not_run": NOT_RUN,
    }
    if numbers is not None:
        data["aggregate"] = numbers.pop("methods")
        data["probability_of_improvement"] = numbers.pop("probability_of_improvement")
        data["aggregate_details"] = numbers
    atomic_write_text(report_dir / "BENCHMARK.json", json.dumps(data, indent=2) + "\n")
    path = report_dir / "BENCHMARK.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def across_tasks(suite: Suite, blocks: dict) -> dict | None:
    """rliable's aggregates over the distinct tasks the suite has, for the methods that ran on
    all of them, in the report block and, if there is one, the confirmation block; None with
    fewer than two such tasks or methods."""
    results = blocks["report"]
    tasks = [t for t in suite.tasks if t.key in AGGREGATE_TASKS]
    methods = [m.key for m in suite.methods if all((t.key, m.key) in results for t in tasks)]
    if len(tasks) < 2 or len(methods) < 2:
        return None

    def per_run(block):
        return {t.key: {m: block[t.key, m].per_run_mean() for m in methods} for t in tasks}

    confirmation = blocks.get("confirmation")
    return aggregate(
        per_run(results),
        {t.key: t.higher_is_better for t in tasks},
        per_run(confirmation) if confirmation else None,
        reps=suite.protocol.bootstrap_reps,
        improvement_reps=suite.protocol.improvement_reps,
    )
