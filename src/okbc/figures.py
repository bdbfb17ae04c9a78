"""Figures: learning curves like the paper's Figure 1, basis sizes, Mountain Car's clusters and
sensitivity curves. Drawn on ``matplotlib.figure.Figure`` (no pyplot, no display needed) and
saved as PNG and SVG."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps, rc_context
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from matplotlib.ticker import NullFormatter

from okbc import agents
from okbc.agents import LEARNERS
from okbc.bases import BASES
from okbc.envs import TASKS
from okbc.experiments.config import AUTO, setting_defaults
from okbc.experiments.results import Results, smooth
from okbc.experiments.statistics import curve_band

TASK_TITLES = {key: cls.title for key, cls in TASKS.items()}  # else a Gymnasium id, as it is
ACTION_NAMES = {"mountain_car": ("push left", "no push", "push right")}
ACTION_COLOURS = ("#1f77b4", "#7f7f7f", "#d62728")
FORMATS = ("png", "svg")


def method_label(result: Results) -> str:
    """The experiment's label, or its basis and learner and every setting it was given that
    differs from the default (bar those the basis's name shows), so that two runs of one method
    with other settings are told apart."""
    exp = result.experiment
    if exp.label:
        return exp.label
    if exp.basis == AUTO:
        return "okbc.make_agent"
    basis = BASES[exp.basis]
    name = f"{basis.label(exp.split_settings()['basis'])}, {LEARNERS[exp.learner].title}"
    defaults = setting_defaults(exp.task, exp.basis, exp.learner)
    changed = [
        f"{key}={value}"
        for key, value in sorted(exp.settings.items())
        if key not in basis.label_settings and value != defaults.get(key)
    ]
    return f"{name} ({', '.join(changed)})" if changed else name


def save(fig: Figure, base: Path) -> list[Path]:
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = [base.with_suffix(f".{fmt}") for fmt in FORMATS]
    # the same figure, the same bytes: a committed figure changes only when its data does (SVG
    # otherwise stamps the date and draws its element ids at random)
    with rc_context({"svg.hashsalt": "okbc"}):
        for path in paths:
            metadata = {"Date": None} if path.suffix == ".svg" else None
            fig.savefig(path, dpi=150, bbox_inches="tight", metadata=metadata)
    return paths


def panel_title(result: Results) -> str:
    """The task, its variant and any task setting (e.g. Cart-Pole's reward)."""
    exp = result.experiment
    task_settings = exp.split_settings()["task"]
    extras = "".join(f", {k}={v}" for k, v in sorted(task_settings.items()))
    inside = f"{exp.variant}{extras}".lstrip(", ")
    title = TASK_TITLES.get(exp.task, exp.task)
    return f"{title} ({inside})" if inside else title


def _by_task(results: Sequence[Results]) -> dict[str, list[Results]]:
    """Results grouped into panels: one per task and task settings."""
    grouped: dict[str, list[Results]] = {}
    for result in results:
        grouped.setdefault(panel_title(result), []).append(result)
    return grouped


def _curve_panels(
    results: Sequence[Results], key: str, ylabel: str, window: int, log: bool, title: str
) -> Figure:
    grouped = _by_task(results)
    cols = 2 if len(grouped) == 4 else min(len(grouped), 3)
    rows = -(-len(grouped) // cols)
    fig = Figure(figsize=(5.6 * cols, 4.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(grouped) :]:
        ax.set_visible(False)
    # one colour per method in every panel, in the order methods first appear
    labels = dict.fromkeys(method_label(r) for r in results)
    palette = [f"C{i}" for i in range(10)] if len(labels) <= 10 else colormaps["tab20"].colors
    colours = {label: palette[i % len(palette)] for i, label in enumerate(labels)}
    for ax, (panel, group) in zip(axes, grouped.items(), strict=False):
        for result in group:
            name = method_label(result)
            colour = colours[name]
            values = result.scored(key)  # a diverged run's steps count as failures
            values = values[np.isfinite(values).all(axis=1)]  # what else a diverged run lacks
            if values.shape[0] == 0:
                ax.plot([], [], color=colour, label=f"{name}: every run diverged")
                continue
            mean, low, high = curve_band(smooth(values, window))
            episodes = np.arange(1, mean.shape[0] + 1)
            runs = values.shape[0]
            ax.plot(episodes, mean, lw=1.6, color=colour, label=f"{name} ({runs} runs)")
            if log:
                low = np.maximum(low, mean.min() / 2)  # log axes: > 0
            ax.fill_between(episodes, low, high, color=colour, alpha=0.2, lw=0)
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel(ylabel + (f", {window}-episode moving average" if window > 1 else ""))
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    fig.suptitle(title)
    return fig


def learning_curves(
    results: Sequence[Results],
    base: Path,
    window: int = 1,
    title: str = "Steps per episode: mean over runs, 95% bootstrap band",
) -> list[Path]:
    """Figure 1's layout: one panel per task, methods overlaid (log scale: steps span decades)."""
    fig = _curve_panels(results, "steps", "steps per episode", window, True, title)
    return save(fig, base)


def basis_sizes(results: Sequence[Results], base: Path) -> list[Path]:
    """Number of basis functions after each episode (clusters, or the fixed Fourier count)."""
    fig = _curve_panels(
        results,
        "basis_size",
        "basis functions",
        1,
        True,
        "Basis size: mean over runs, 95% bootstrap band",
    )
    return save(fig, base)


def mountain_car_clusters(agent_path: Path, base: Path, resolution: int = 160) -> list[Path]:
    """A learned Mountain Car agent: greedy policy as background, clusters as 1-sigma ellipses
    coloured by their most probable action (state clustering's centres in greys, one per
    width)."""
    agent = agents.load(agent_path)
    basis = agent.basis
    (x_lo, v_lo), (x_hi, v_hi) = basis.lo, basis.lo + basis.span
    xs, vs = np.linspace(x_lo, x_hi, resolution), np.linspace(v_lo, v_hi, resolution)
    policy = np.array([[agent.predict(np.array([x, v]))[0] for x in xs] for v in vs])
    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax = fig.subplots()
    ax.imshow(
        policy,
        origin="lower",
        extent=(x_lo, x_hi, v_lo, v_hi),
        aspect="auto",
        cmap=ListedColormap(ACTION_COLOURS),
        alpha=0.25,
        vmin=0,
        vmax=2,
        interpolation="nearest",
    )
    if hasattr(basis, "centroids"):
        centres, sigmas = basis.centroids, np.sqrt(basis.variances)
        actions = basis.action_probabilities.argmax(axis=1)
        for (x, v), (sx, sv), a in zip(centres, sigmas, actions, strict=True):
            ax.add_patch(
                Ellipse(
                    (x, v), 2 * sx, 2 * sv, fill=False, lw=0.6, color=ACTION_COLOURS[a], alpha=0.8
                )
            )
        count = f"{len(centres)} clusters"
    elif hasattr(basis, "centres"):  # state clustering: centres serve every action
        levels = np.unique(basis.widths[:, 0])
        shades = dict(zip(levels, np.linspace(0.1, 0.6, len(levels)), strict=True))
        for (x, v), (sx, sv) in zip(basis.centres, basis.widths, strict=True):
            ax.add_patch(Ellipse((x, v), 2 * sx, 2 * sv, fill=False, lw=0.6, color=str(shades[sx])))
        count = f"{len(basis.centres)} centres, {len(shades)} width{'s' * (len(shades) > 1)}"
    else:
        count = f"{basis.n_features} Fourier features"
    for a, name in enumerate(ACTION_NAMES["mountain_car"]):
        ax.plot([], [], color=ACTION_COLOURS[a], lw=3, label=name)
    ax.legend(
        loc="upper left", fontsize=8, title="greedy action / cluster's action", title_fontsize=8
    )
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(v_lo, v_hi)
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(f"Mountain Car after {agent.episodes_done} episodes: {count} (1-sigma ellipses)")
    return save(fig, base)


def sensitivity(
    table: dict[str, dict[str, list[tuple]]],
    base: Path,
    ylabel: str = "mean steps per episode (all episodes)",
    title: str = "Sensitivity: mean over seeds, 95% bootstrap intervals",
    log: bool = True,
) -> list[Path]:
    """One panel per swept setting: ``table[setting][line]`` = [(value, mean, (low, high))]; a
    line is a task or a combination of the other swept settings. Non-numeric values are
    categories."""
    cols = min(len(table), 3)
    rows = -(-len(table) // cols)
    fig = Figure(figsize=(4.6 * cols, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(table) :]:
        ax.set_visible(False)
    for ax, (setting, lines) in zip(axes, table.items(), strict=False):
        values = [v for points in lines.values() for v, _, _ in points]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        categories = list(dict.fromkeys(values)) if not numeric else []
        for label, points in lines.items():
            points = sorted(points, key=lambda p: p[0] if numeric else categories.index(p[0]))
            xs = [p[0] if numeric else categories.index(p[0]) for p in points]
            ax.errorbar(
                xs,
                [p[1] for p in points],
                yerr=[[p[1] - p[2][0] for p in points], [p[2][1] - p[1] for p in points]],
                marker="o",
                ms=4,
                capsize=3,
                label=TASK_TITLES.get(label, label),
            )
        if categories:
            ax.set_xticks(range(len(categories)), [str(c) for c in categories])
        elif min(values) > 0 and max(values) >= 20 * min(values):
            ax.set_xscale("log")  # a log grid, as step sizes are swept
        ax.set_xlabel(setting)
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return save(fig, base)


def ranking(rows_by_task: dict[str, list[dict]], titles: dict[str, str], base: Path) -> list[Path]:
    """One panel per task: each method's mean steps per episode over all episodes with its 95%
    interval, best first; methods tied with the best in colour, the rest grey.
    ``rows_by_task[task]``: ranked rows with title, auc_mean, auc_ci and tied_with_best."""
    cols = min(len(rows_by_task), 2)
    rows = -(-len(rows_by_task) // cols)
    height = max(len(r) for r in rows_by_task.values()) * 0.32 + 1.2
    fig = Figure(figsize=(7.5 * cols, height * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(rows_by_task) :]:
        ax.set_visible(False)
    for ax, (task, ranked) in zip(axes, rows_by_task.items(), strict=False):
        y = np.arange(len(ranked))[::-1]
        means = np.array([r["auc_mean"] for r in ranked])
        ci = np.array([r["auc_ci"] for r in ranked], dtype=float)
        ci = np.where(np.isfinite(ci), ci, means[:, None])  # one run: no interval
        colours = ["#1f77b4" if r["tied_with_best"] else "#9a9a9a" for r in ranked]
        ax.hlines(y, ci[:, 0], ci[:, 1], colors=colours, lw=2)
        ax.scatter(means, y, c=colours, zorder=3, s=18)
        ax.set_yticks(y, [r["title"] for r in ranked], fontsize=7)
        ax.set_title(titles[task], fontsize=9)
        ax.set_xlabel("mean steps per episode, all episodes (95% bootstrap interval)")
        if means.min() > 0 and means.max() >= 5 * means.min():
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels would overlap
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Benchmark ranking: blue = tied with the best (Holm-adjusted), grey = worse")
    return save(fig, base)


def aggregate_intervals(numbers: dict, labels: dict[str, str], base: Path) -> list[Path]:
    """rliable's aggregates: each method's IQM and mean of normalised scores with their
    stratified bootstrap 95% intervals, best IQM first. ``numbers``: as
    :func:`okbc.experiments.benchmark.aggregate.aggregate` returns."""
    ranked = sorted(numbers["methods"], key=lambda m: -numbers["methods"][m]["iqm"])
    y = np.arange(len(ranked))[::-1]
    fig = Figure(figsize=(10, 0.3 * len(ranked) + 1.4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, key, name in zip(axes, ("iqm", "mean"), ("IQM", "mean"), strict=True):
        values = np.array([numbers["methods"][m][key] for m in ranked])
        ci = np.array([numbers["methods"][m][f"{key}_ci"] for m in ranked])
        ax.hlines(y, ci[:, 0], ci[:, 1], colors="#1f77b4", lw=3, alpha=0.6)
        ax.scatter(values, y, c="k", zorder=3, s=12)
        ax.set_xlabel(f"{name} of normalised AUC (95% stratified bootstrap interval)")
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_yticks(y, [labels[m] for m in ranked], fontsize=7)
    fig.suptitle("Across tasks: 1 = the task's best method's mean, 0 = its worst's")
    return save(fig, base)


def performance_profiles(numbers: dict, labels: dict[str, str], base: Path) -> list[Path]:
    """rliable's performance profiles: the fraction of runs (over tasks) whose normalised score
    is above tau, with 95% bands; the five best IQMs in colour, the rest grey."""
    profiles = numbers["performance_profiles"]
    taus = np.array(profiles["taus"])
    ranked = sorted(numbers["methods"], key=lambda m: -numbers["methods"][m]["iqm"])
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for i, m in enumerate(reversed(ranked)):
        top = len(ranked) - 1 - i < 5
        colour = f"C{len(ranked) - 1 - i}" if top else "#b0b0b0"
        fraction, band = np.array(profiles[m]["fraction"]), np.array(profiles[m]["ci"])
        ax.plot(taus, fraction, color=colour, lw=1.8 if top else 0.8,
                label=labels[m] if top else None)  # fmt: skip
        if top:
            ax.fill_between(taus, band[0], band[1], color=colour, alpha=0.15, lw=0)
    ax.set_xlabel("normalised score τ")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.grid(alpha=0.3)
    handles, names = ax.get_legend_handles_labels()
    ax.legend(handles[::-1], names[::-1], fontsize=7)  # the best first
    ax.set_title("Performance profiles (the five best IQMs in colour)")
    return save(fig, base)


def improvement_matrix(numbers: dict, labels: dict[str, str], base: Path) -> list[Path]:
    """rliable's probability of improvement: cell (row a, column b) is P(a run of a scores
    above a run of b), averaged over tasks; methods in IQM order."""
    ranked = sorted(numbers["methods"], key=lambda m: -numbers["methods"][m]["iqm"])
    pairs = numbers["probability_of_improvement"]
    matrix = np.array([[np.nan if a == b else pairs[a][b][0] for b in ranked] for a in ranked])
    size = 0.42 * len(ranked) + 2.5
    fig = Figure(figsize=(size + 1.5, size), layout="constrained")
    ax = fig.subplots()
    image = ax.imshow(matrix, cmap="RdBu", vmin=0.0, vmax=1.0)
    names = [labels[m] for m in ranked]
    ax.set_xticks(range(len(ranked)), names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(ranked)), names, fontsize=6)
    for i, j in np.ndindex(matrix.shape):
        if i != j:
            ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=4.5)
    fig.colorbar(image, ax=ax, label="P(row improves on column)")
    ax.set_title("Probability of improvement")
    return save(fig, base)
