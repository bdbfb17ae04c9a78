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
from okbc.experiments.benchmark.changes import PREVIOUS, changes_section
from okbc.experiments.benchmark.protocol import (
    CARTPOLE_CAP,
    COLLAPSE_FACTOR,
    CONFIRMATION_SEED,
    DEVELOPMENT,
    FULL,
    MAKE_AGENT,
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
    BETTER,
    GOAL_TASKS,
    make_agent_verdicts,
    new_basis_verdicts,
    sutton_barto_record,
    task_rows,
)
from okbc.experiments.runner import source_revision
from okbc.experiments.statistics import (
    POWER,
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


def _wall_time_text(invocations: list[dict], suite: str) -> str:
    """The wall time of every invocation of ``suite`` (a protocol's name) that ran on the
    results folder (each resumes the units the earlier ones finished), this one included, up to
    the end of its runs (its report is written after them); the
    folder's other invocations (other suites', which may have run units this one shares, or
    from before invocations named their suite) are counted and named, not timed."""
    others = len([i for i in invocations if i.get("suite") != suite])
    invocations = [i for i in invocations if i.get("suite") == suite]
    timed = [i["seconds"] for i in invocations if i["seconds"] is not None]
    text = f"Wall time: {sum(timed) / 60:,.1f} minutes" + (
        f" over {len(invocations)} invocations (" + ", ".join(f"{s / 60:,.1f}" for s in timed) + ")"
        if len(invocations) > 1
        else ""
    )
    untimed = len(invocations) - len(timed)
    if untimed:
        text += f", and {untimed} killed before recording its time (not counted)"
    if others:
        text += (
            f"; the folder's {others} other invocations (of other suites, whose units this one "
            "may share, or from before invocations named their suite) are not timed here"
        )
    return text + "; the statistics and figures of this report, after the runs, are not counted."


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


COLLAPSE_MARK = "†"  # a method whose collapse rate's exact interval excludes 0


def _marked(row: dict) -> str:
    """The row's title, marked where it collapses (:func:`~.rows.collapse_marked`)."""
    return row["title"] + (f" {COLLAPSE_MARK}" if row["collapse_marked"] else "")


def _collapse_text(numbers: dict) -> str:
    low, high = numbers["collapse_ci"]
    return f"{numbers['collapses']}/{numbers['n_runs']} [{low:.0%}, {high:.0%}]"


def _resolution_text(table: dict) -> str:
    return " and ".join(
        f"±{steps:,.1f} ({block} block)" for block, steps in table["resolution"].items()
    )


def _ends_text(ends: dict) -> str:
    text = (
        f"Normalised: 0 is the uniform random policy "
        f"({interval_text(ends['random'], ends['random_ci'])}), 1 the best tuned method "
        f"({ends['best']:,.1f})."
    )
    if not ends["ahead"]:
        text += (
            " **The best tuned method does no better than random here: its scores mean little.**"
        )
    return text


def _table(task: Task, table: dict) -> list[str]:
    rows, ends = table["ranked"], table["ends"]
    better = "higher" if task.higher_is_better else "lower"
    confirmed = "confirmation" in rows[0]
    lines = [
        f"### {task.title}\n",
        f"{rows[0]['experiment']['episodes']} episodes, {rows[0]['n_runs']} report runs"
        + (f", {rows[0]['confirmation']['n_runs']} confirmation runs" if confirmed else "")
        + f"; mean steps per episode ({better} is better). Verdicts rest on the mean (AUC); "
        "the IQM (the middle half of the runs) is beside it. Tied: not shown worse than the "
        "best. Collapsed: runs whose AUC is beyond "
        f"{COLLAPSE_FACTOR:g}× the best tuned method's mean (exact 95% interval); "
        f"{COLLAPSE_MARK}: that interval excludes 0 over all the method's runs. "
        f"{_ends_text(ends)} **Power**: a rival with the best's spread whose mean differs "
        f"from the best's by {_resolution_text(table)} steps is found different with "
        f"probability {POWER:.0%} (each comparison's own figure is in BENCHMARK.json). "
        "(edge: a setting chosen at an end of its grid, beyond which the best may lie.)\n",
        "| rank | method | all episodes (AUC) | IQM | normalised | last 10 | diverged | "
        "collapsed | vs best: difference [95% CI], Holm p | tied with best |"
        + (" confirmation AUC | confirmation IQM | confirmation: vs the best, Holm p |"
           if confirmed else "")
        + " steps/s | chosen |",
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|---|---|" if confirmed else "")
        + "---|---|",
    ]  # fmt: skip
    for r in rows:
        tied = _tied_text(r)
        confirmation = ""
        if confirmed:
            c = r["confirmation"]
            verdict = _versus_text(c["vs_best"]) + f" ({c['verdict']})"
            confirmation = (
                f" {interval_text(c['auc_mean'], c['auc_ci'])} | "
                f"{interval_text(c['auc_iqm'], c['auc_iqm_ci'])} | {verdict} |"
            )
        lines.append(
            f"| {r['rank']} | {_marked(r)} | {interval_text(r['auc_mean'], r['auc_ci'])} | "
            f"{interval_text(r['auc_iqm'], r['auc_iqm_ci'])} | {r['normalised']:.2f} | "
            f"{interval_text(r['final_mean'], r['final_ci'])} | {r['n_diverged']}/{r['n_runs']} | "
            f"{_collapse_text(r)} | {_versus_text(r['vs_best'])} | {tied} |{confirmation} "
            f"{r['steps_per_second']:,.0f} | {setting_text(r['chosen'])}"
            + "".join(f" (edge: {k})" for k in r["on_grid_edge"])
            + (f" (developed beyond the grid: {r['development']})" if r["development"] else "")
            + " |"
        )
    return [*lines, ""]


def defaults_section(suite: Suite, tables: dict[str, dict], numbers: dict | None) -> list[str]:
    """Per task, every tuned method's defaults against its tuned row: what a user gets
    without tuning, and what tuning buys."""
    if not any(t["defaults"] for t in tables.values()):
        return []
    lines = [
        "## Defaults beside tuned\n",
        "Every tuned method with its basis's and learner's defaults (its fixed settings kept: "
        "they make it the method), on the same seeds: what a user gets without tuning. "
        f"Difference: the defaults minus the tuned row's AUC ({TEST_NAME}, Holm over the "
        "task's defaults rows in each block). ±: the difference found with probability "
        f"{POWER:.0%}. {COLLAPSE_MARK}: collapses (its rate's interval excludes 0).\n",
    ]
    if numbers is not None and numbers["unranked"]:
        lines += [
            "Across tasks, normalised as the aggregate is (IQM [95% CI]; the tuned row's IQM "
            "beside it):\n",
            "| method | IQM | mean | tuned row's IQM |",
            "|---|---|---|---|",
        ]
        for key, m in sorted(numbers["unranked"].items(), key=lambda kv: -kv[1]["iqm"]):
            tuned = numbers["methods"].get(suite.method(key).defaults_of)
            lines.append(
                f"| {suite.method(key).title} | {_estimate(m, 'iqm')} | {_estimate(m, 'mean')} | "
                + (_estimate(tuned, "iqm") if tuned else "—")
                + " |"
            )
        lines.append("")
    for task in suite.tasks:
        defaults = tables[task.key]["defaults"]
        if not defaults:
            continue
        confirmed = "confirmation" in defaults[0]
        lines += [
            f"### {task.title}\n",
            "| method | AUC | IQM | normalised | collapsed | vs tuned: difference [95% CI], "
            "Holm p, ± | verdict |" + (" confirmation: difference, Holm p, verdict |"
                                       if confirmed else ""),
            "|---|---|---|---|---|---|---|" + ("---|" if confirmed else ""),
        ]  # fmt: skip
        for d in defaults:
            vs = d["vs_tuned"]
            line = (
                f"| {_marked(d)} | {interval_text(d['auc_mean'], d['auc_ci'])} | "
                f"{interval_text(d['auc_iqm'], d['auc_iqm_ci'])} | {d['normalised']:.2f} | "
                f"{_collapse_text(d)} | {_tuned_text(vs)}, ±{vs['detectable']:,.0f} | "
                f"{vs['verdict']} |"
            )
            if confirmed:
                c = d["confirmation"]["vs_tuned"]
                line += f" {_tuned_text(c)}, {c['verdict']} |"
            lines.append(line)
        lines.append("")
    return lines


def _estimate(m: dict, name: str) -> str:
    low, high = m[f"{name}_ci"]
    return f"{m[name]:.2f} [{low:.2f}, {high:.2f}]"


def _tuned_text(vs: dict) -> str:
    low, high = vs["ci"]
    return f"{vs['difference']:+,.0f} [{low:+,.0f}, {high:+,.0f}], {vs['p_holm']:.2g}"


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
                f"| {ONLINE_BASES[family]} | {LEARNERS[r['learner']].title}"
                + (f" {COLLAPSE_MARK}" if r["collapse_marked"] else "")
                + " | "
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


def make_agent_section(suite: Suite, summaries: list[dict]) -> list[str]:
    """okbc.make_agent with its one setting against the best other method and every defaults
    row, per task, with the goal's tally in each block."""
    if not summaries:
        return []
    titles = {t.key: t.title for t in suite.tasks}
    blocks = [b for b in BLOCKS if b in summaries[0]]
    goal_titles = ", ".join(titles[k] for k in GOAL_TASKS if k in titles)
    lines = [
        f"## {MAKE_AGENT.title}: one setting against the best and every defaults row\n",
        "Per task, okbc.make_agent's AUC against the best other ranked method and against "
        f"every method's defaults row ({TEST_NAME}, Holm over every pair of every task in each "
        "block; *better*: the difference's interval excludes 0 and the adjusted p < 0.05, in "
        "make_agent's favour). Its goal: better than every defaults row on every task, and "
        f"first or tied with the best on {goal_titles}, in "
        + " and ".join(f"the {b} block" for b in blocks)
        + ".\n",
    ]
    for block in blocks:
        beats_all = [
            s for s in summaries if s[block]["defaults_beaten"] == len(s[block]["vs_defaults"])
        ]
        goal = [s for s in summaries if s["goal_task"]]
        level = [s for s in goal if s[block]["first_or_tied"]]
        lines.append(
            f"- {block.capitalize()} block: better than every defaults row on {len(beats_all)} "
            f"of {len(summaries)} tasks; first or tied with the best on {len(level)} of "
            f"{len(goal)} of the goal's tasks."
        )
    lines += [
        "",
        "| task | rank | vs the best other: method, difference [95% CI], Holm p, verdict "
        "| defaults rows it is better than |"
        + "".join(f" {b}: vs best, defaults |" for b in blocks[1:]),
        "|---|---|---|---|" + "---|" * len(blocks[1:]),
    ]
    for s in summaries:
        report = s["report"]
        best = report["vs_best_other"]

        line = (
            f"| {titles[s['task']]} | {s['rank']} | {suite.method(best['rival']).title}, "
            f"{_difference_text(best)}, {best['p_holm']:.2g}, {best['verdict']} | "
            f"{_defaults_text(suite, report)} |"
        )
        for b in blocks[1:]:
            other = s[b]["vs_best_other"]
            line += (
                f" {_difference_text(other)}, {other['verdict']}; {_defaults_text(suite, s[b])} |"
            )
        lines.append(line)
    return [*lines, ""]


def _defaults_text(suite: Suite, block_numbers: dict) -> str:
    """How many defaults rows make_agent is better than, and the shorter list by name: the rows
    it is not better than, or (when it beats fewer than half) the ones it is; none named at 0
    or all."""
    rows = block_numbers["vs_defaults"]
    beaten = [d["verdict"] in BETTER for d in rows]
    count = f"{sum(beaten)} of {len(rows)}"
    if sum(beaten) in (0, len(rows)):
        return count
    name_beaten = 2 * sum(beaten) < len(rows)
    named = [
        suite.method(d["rival"]).title.removesuffix(": defaults")
        for d, b in zip(rows, beaten, strict=True)
        if b == name_beaten
    ]
    return f"{count} ({'only' if name_beaten else 'not'}: {'; '.join(named)})"


def _one_setting_text(suite: Suite) -> list[str]:
    """The protocol's line for the methods with no grid: each tuned method's defaults row, and
    the methods that are one setting."""
    parts = []
    defaults = sum(1 for m in suite.methods if m.defaults_of and not m.ranked)
    if defaults:
        parts.append(
            f"{defaults} defaults row{'s' * (defaults != 1)} (every tuned method once more "
            "with its basis's and learner's defaults, its fixed settings kept; unranked, "
            "beside its tuned row)"
        )
    single = [m.title for m in suite.methods if not m.tuned and m.ranked]
    if single:
        parts.append(f"ranked with one setting: {'; '.join(single)}")
    return [f"- **No grid**: {'; '.join(parts)}."] if parts else []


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


def aggregate_section(numbers: dict | None, suite: Suite, marked: set[str]) -> list[str]:
    """``marked``: the methods that collapse on some task."""
    if numbers is None:
        return []
    titles = {t.key: t.title for t in suite.tasks}
    ranked = sorted(numbers["methods"].items(), key=lambda kv: -kv[1]["iqm"])
    confirmed = "confirmation" in ranked[0][1]

    lines = [
        "## One answer across tasks (rliable)\n",
        f"The methods that ran on every one of {', '.join(titles[t] for t in numbers['tasks'])}. "
        f"Normalised score: {numbers['normalisation']}. IQM (the mean of the "
        "middle half of all runs' scores) and mean over runs and tasks with stratified "
        f"bootstrap 95% intervals ({numbers['reps']:,} resamples), computed by rliable "
        "(Agarwal et al., NeurIPS 2021); higher is better. P(improves on the next): the "
        "probability that a report run of the method scores above a report run of the one "
        f"below it, averaged over tasks ({numbers['improvement_reps']} resamples for its "
        "interval, drawn once per pair: B over A is 1 - A over B in every resample, and its "
        "interval the mirror; every pair is in BENCHMARK.json). The statistics are rliable's, "
        "evaluated without scipy's per-call checks (okbc's tests hold them equal). The "
        "figures show the report block. "
        f"{COLLAPSE_MARK}: collapses on some task.\n",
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
            f"| {rank} | {suite.method(method).title}"
            + (f" {COLLAPSE_MARK}" if method in marked else "")
            + f" | {_estimate(m, 'iqm')} | "
            f"{_estimate(m, 'mean')} | {improvement} |"
            + (
                f" {_estimate(m['confirmation'], 'iqm')} | {_estimate(m['confirmation'], 'mean')} |"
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
    tables = {t.key: task_rows(t, blocks, chosen, suite) for t in suite.tasks}
    rows_by_task = {task: table["ranked"] for task, table in tables.items()}
    marked = {r["method"] for rows in rows_by_task.values() for r in rows if r["collapse_marked"]}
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
    numbers = across_tasks(suite, blocks, {t: table["ends"] for t, table in tables.items()})
    if numbers is not None:
        labels = {m: suite.method(m).title for m in numbers["methods"]}
        figures.aggregate_intervals(numbers, labels, fig_dir / "benchmark_aggregate")
        figures.performance_profiles(numbers, labels, fig_dir / "benchmark_profiles")
        figures.improvement_matrix(numbers, labels, fig_dir / "benchmark_improvement")
    check = sutton_barto_record(suite, blocks)
    spent = _learning_text(suite, learning_seconds)
    changes = changes_section(  # read before this report's BENCHMARK.json replaces it
        suite,
        report_dir / PREVIOUS,
        rows_by_task,
        None if numbers is None else {m: v["iqm"] for m, v in numbers["methods"].items()},
    )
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
        f"{spent} {_wall_time_text(invocations, protocol.name)} "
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
        *(f"    - {m.title}: {setting_text(m.grid)}" for m in suite.methods if m.tuned),
        *_one_setting_text(suite),
        f"- **Development beyond the grid**: {DEVELOPMENT}.",
        f"- **Not run**: {NOT_RUN}.\n",
        *changes,
        "## Ranking (area under the learning curve)\n",
        "![ranking](figures/benchmark_ranking.png)\n",
        "![learning curves](figures/benchmark_curves.png)\n",
    ]
    for task in suite.tasks:
        lines += _table(task, tables[task.key])
    verdicts = new_basis_verdicts(suite, blocks, rows_by_task)
    agent_verdicts = make_agent_verdicts(suite, blocks, tables)
    lines += [
        *aggregate_section(numbers, suite, marked),
        *defaults_section(suite, tables, numbers),
        *online_bases_section(suite, rows_by_task),
        *new_basis_section(suite, verdicts),
        *make_agent_section(suite, agent_verdicts),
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
        "defaults_rows": [r for table in tables.values() for r in table["defaults"]],
        "tasks": {
            task: {"ends": table["ends"], "resolution": table["resolution"]}
            for task, table in tables.items()
        },
        "sutton_barto_check": check,
        "new_basis": verdicts,
        "make_agent": agent_verdicts,
        "not_run": NOT_RUN,
    }
    if numbers is not None:
        data["aggregate"] = numbers.pop("methods")
        data["aggregate_defaults"] = numbers.pop("unranked")
        data["probability_of_improvement"] = numbers.pop("probability_of_improvement")
        data["aggregate_details"] = numbers
    atomic_write_text(report_dir / "BENCHMARK.json", json.dumps(data, indent=2) + "\n")
    path = report_dir / "BENCHMARK.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def across_tasks(suite: Suite, blocks: dict, ends: dict[str, dict]) -> dict | None:
    """rliable's aggregates over the distinct tasks the suite has, normalised by each task's
    fixed ``ends``, for the ranked methods that ran on all of them (and, IQM and mean only,
    the defaults rows), in the report block and, if there is one, the confirmation block; None
    with fewer than two such tasks or methods."""
    results = blocks["report"]
    tasks = [t for t in suite.tasks if t.key in AGGREGATE_TASKS]
    everywhere = [m for m in suite.methods if all((t.key, m.key) in results for t in tasks)]
    ranked = [m.key for m in everywhere if m.ranked]
    unranked = [m.key for m in everywhere if not m.ranked]
    if len(tasks) < 2 or len(ranked) < 2:
        return None

    def per_run(block, methods):
        if block is None or not methods:
            return None
        return {t.key: {m: block[t.key, m].per_run_mean() for m in methods} for t in tasks}

    confirmation = blocks.get("confirmation")
    return aggregate(
        per_run(results, ranked),
        {t.key: ends[t.key] for t in tasks},
        per_run(confirmation, ranked),
        reps=suite.protocol.bootstrap_reps,
        improvement_reps=suite.protocol.improvement_reps,
        unranked=per_run(results, unranked),
        unranked_confirmation=per_run(confirmation, unranked),
    )
