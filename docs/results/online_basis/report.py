"""Write docs/results/ONLINE_BASIS.md and its figures: okbc's newest online basis (the
benchmark's ``NEW_BASIS``, optimistic state clustering), its ablation on tuning seeds, and its
rows in the benchmark (read from the benchmark's folder and BENCHMARK.json, through the
benchmark's own machinery).

    make benchmark                      # results/benchmark-full and docs/results/BENCHMARK.*
    okbc sweep docs/results/online_basis/mountain_car.toml --out results/ablation-mountain_car
    okbc sweep docs/results/online_basis/acrobot.toml --out results/ablation-acrobot
    okbc sweep docs/results/online_basis/cartpole_rlglue_reward.toml \\
        --out results/ablation-cartpole_rlglue_reward
    python docs/results/online_basis/report.py
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from okbc import figures
from okbc.experiments import benchmark as B
from okbc.experiments.config import Experiment
from okbc.experiments.runner import source_revision
from okbc.experiments.statistics import TEST_NAME, compare, holm, interval_text, mean_interval
from okbc.experiments.sweep import load_sweep_folder

ROOT = Path(__file__).resolve().parents[3]
DOCS = ROOT / "docs" / "results"
RESULTS = ROOT / "results"
ABLATION_TASKS = ("mountain_car", "acrobot", "cartpole_rlglue_reward")
DESIGN_TEXT = Path(__file__).with_name("design.md")
# written by hand from this report's numbers, at the same revision
FINDINGS_TEXT = Path(__file__).with_name("findings.md")
# the families whose best rows the report shows beside the new basis's
SHOWN_FAMILIES = (B.NEW_BASIS, "state_clustering", "fourier", "tile_coding")


def ablation(task: B.Task, folder: Path) -> list[str]:
    """The table of one task's ablation sweep (in ``folder``): each point against the design
    (first point)."""
    sweep, rows = load_sweep_folder(folder)
    revision = json.loads((folder / "sweep.json").read_text())["source_revision"]
    # unit_scores lists the units in the sweep's order: each setting's seeds together
    points = [
        (setting, rows[i * sweep.seeds : (i + 1) * sweep.seeds])
        for i, setting in enumerate(sweep.settings())
    ]
    design_setting, design_runs = points[0]
    design = np.array([r["mean_steps"] for r in design_runs])
    others = points[1:]
    comparisons = [
        compare(np.array([r["mean_steps"] for r in runs]), design, task.higher_is_better)
        for _, runs in others
    ]
    adjusted = holm([c.p_value for c in comparisons])
    fixed = {k: v for k, v in sweep.base.get("settings", {}).items() if k not in ("max_steps",)}
    lines = [
        f"### {task.title}\n",
        f"Design: {B.setting_text({**fixed, **design_setting})}; {len(design_runs)} tuning "
        f"runs per row; {sweep.base['episodes']} episodes; {TEST_NAME}, Holm over the "
        f"{len(others)} changes; run at revision `{revision}`.\n",
        "| change | all episodes (AUC) | last 10 | diverged | centres × actions | vs design "
        "[95% CI], Holm p |",
        "|---|---|---|---|---|---|",
    ]
    for (setting, runs), c, p in zip(
        [(design_setting, design_runs), *others],
        [None, *comparisons],
        [None, *adjusted],
        strict=True,
    ):
        auc = np.array([r["mean_steps"] for r in runs])
        final = np.array([r["final_steps"] for r in runs])
        change = {k: v for k, v in setting.items() if design_setting.get(k) != v}
        label = "the design" if c is None else B.setting_text(change)
        versus = (
            "—"
            if c is None
            else (f"{c.difference:+,.0f} [{c.ci[0]:+,.0f}, {c.ci[1]:+,.0f}], {p:.2g}")
        )
        size = np.nanmean([r["basis_size"] for r in runs])
        diverged = sum(r["diverged"] for r in runs)
        lines.append(
            f"| {label} | {interval_text(*mean_interval(auc))} | "
            f"{interval_text(*mean_interval(final))} | {diverged}/{len(runs)} | {size:,.0f} | "
            f"{versus} |"
        )
    return [*lines, ""]


def benchmark_rows(data: dict, task_key: str) -> list[dict]:
    """Every row of the new basis on a task, and the best of each other shown family, best
    first."""
    rows = [r for r in data["rows"] if r["task"] == task_key]
    picked = [r for r in rows if r["family"] == B.NEW_BASIS]
    for family in SHOWN_FAMILIES[1:]:
        row = next((r for r in rows if r["family"] == family), None)
        if row is not None:
            picked.append(row)
    return sorted(picked, key=lambda r: r["rank"])


def curves(data: dict, suite: B.Suite, benchmark_folder: Path, docs: Path) -> None:
    results = []
    for task in suite.tasks:
        if task.key == "cartpole":
            continue
        for row in benchmark_rows(data, task.key):
            exp = Experiment.from_dict(row["experiment"])
            results.append(B.results_of(exp, benchmark_folder))
    figures.learning_curves(
        results,
        docs / "figures" / "online_basis_curves",
        window=5,
        title="Optimistic state clustering against the best of its rivals (report seeds)",
    )


def cluster_picture(data: dict, suite: B.Suite, benchmark_folder: Path, docs: Path) -> str:
    """Learn report run 0 of the new basis's Mountain Car row with its defaults again and draw
    its centres."""
    row = next(
        r
        for r in benchmark_rows(data, "mountain_car")
        if r["family"] == B.NEW_BASIS and not suite.method(r["method"]).tuned
    )
    exp = Experiment.from_dict(row["experiment"])
    agent = exp.build(0)
    steps = agent.learn(episodes=exp.episodes)["steps"]
    expected = B.results_of(exp, benchmark_folder).steps[0]
    if not np.array_equal(steps, expected):
        raise RuntimeError("the relearned run differs from the benchmark's: is the code the same?")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "agent.npz"
        agent.save(path)
        figures.mountain_car_clusters(path, docs / "figures" / "online_basis_mountain_car")
    return f"{agent.basis.n_centres} centres after {exp.episodes} episodes (report run 0)"


def difference_text(comparison: dict) -> str:
    low, high = comparison["difference_ci"]
    return f"{comparison['difference']:+,.0f} [{low:+,.0f}, {high:+,.0f}]"


def verdict_lines(data: dict, suite: B.Suite) -> list[str]:
    """A plain verdict per goal and method, then the benchmark's own comparison table."""
    verdicts = data["new_basis"]
    lines = []
    # its defaults first: goal 2 asks for one setting on every task
    methods = sorted(
        dict.fromkeys(v["method"] for v in verdicts["comparisons"]),
        key=lambda m: suite.method(m).tuned,
    )
    for task_key in (t.key for t in suite.tasks if t.key in B.GOAL_TASKS):
        for method in methods:
            mine = [
                v
                for v in verdicts["comparisons"]
                if v["task"] == task_key and v["method"] == method
            ]
            # met in both blocks: a verdict the confirmation block does not repeat is no finding
            beaten = [v for v in mine if v["verdict"].startswith("beats") and v.get("agrees", True)]
            rest = [v for v in mine if v not in beaten]
            lines.append(
                f"- **{suite.task(task_key).title}, {suite.method(method).title}: goal "
                f"{'met' if mine and not rest else 'not met'}.** It beats the best of "
                f"{len(beaten)} of the {len(mine)} other families in both blocks"
                + ("." if not rest else "; not:")
            )
            lines += [
                f"    - {suite.method(v['rival']).title}: {v['verdict']}, {difference_text(v)}"
                + (
                    f" (confirmation: {v['confirmation']['verdict']}, "
                    f"{difference_text(v['confirmation'])})"
                    if "confirmation" in v
                    else ""
                )
                for v in rest
            ]
    for sb in sorted(verdicts["sutton_barto"], key=lambda sb: suite.method(sb["method"]).tuned):
        blocks = [block for block in ("report", "confirmation") if block in sb]
        met = "met" if all(sb[block]["below_published"] for block in blocks) else "not met"
        lines.append(
            f"- **Sutton & Barto's Mountain Car, below about 178 over the first 50 episodes, "
            f"{suite.method(sb['method']).title}: goal {met}.** "
            + "; ".join(
                f"{block} block {interval_text(sb[block]['mean'], sb[block]['ci'])}"
                for block in blocks
            )
            + "."
        )
    return [*lines, "", *B.new_basis_section(suite, verdicts)[1:]]


def main(
    docs: Path = DOCS,
    results: Path = RESULTS,
    suite: B.Suite | None = None,
    ablation_tasks: tuple[str, ...] = ABLATION_TASKS,
) -> Path:
    """Write ``docs``/ONLINE_BASIS.md from ``docs``/BENCHMARK.json, the benchmark's units
    (``results``/benchmark-full) and the ablation sweeps (``results``/ablation-TASK);
    ``suite``: the benchmark's (default: the full one)."""
    data = json.loads((docs / "BENCHMARK.json").read_text())
    suite = suite or B.Suite(B.FULL)
    benchmark_folder = results / "benchmark-full"
    lines = [
        "# okbc's online basis: optimistic state clustering\n",
        f"Written by `docs/results/online_basis/report.py` at revision `{source_revision()}` "
        f"from `BENCHMARK.json` (revision `{data['source_revision']}`) and the ablation sweeps "
        "in `docs/results/online_basis/`. "
        f"Statistics: {TEST_NAME}. Development and tuning used tuning seeds only; the report "
        "and confirmation seeds were run once, by the benchmark, with the design and its grid "
        "frozen.\n",
        "## Verdict per task (the benchmark's report and confirmation blocks)\n",
        *verdict_lines(data, suite),
        "",
        FINDINGS_TEXT.read_text(),
        DESIGN_TEXT.read_text(),
        "## The ablation (tuning seeds)\n",
        "One ingredient changed at a time from its defaults (the one setting it runs on every "
        "task), on the benchmark's ten tuning runs (seeds spawned from 1000, never reported); "
        "ten runs detect only large effects, so *not shown different* is not *no effect*.\n",
    ]
    for key in ablation_tasks:
        lines += ablation(suite.task(key), results / f"ablation-{key}")
    lines += [
        "## In the benchmark (report and confirmation seeds)\n",
        "Optimistic state clustering's rows, with its defaults and tuned, and the best state "
        "clustering, Fourier and tile coding rows of every task, from `BENCHMARK.json` (every "
        "method's row, and the protocol, are in `BENCHMARK.md`).\n",
        "| task | rank | method | AUC | last 10 | diverged | collapsed | confirmation AUC | "
        "chosen |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in suite.tasks:
        for r in benchmark_rows(data, task.key):
            lines.append(
                f"| {task.title} | {r['rank']} | {r['title']} | "
                f"{interval_text(r['auc_mean'], r['auc_ci'])} | "
                f"{interval_text(r['final_mean'], r['final_ci'])} | "
                f"{r['n_diverged']}/{r['n_runs']} | {r['collapsed']:.0%} | "
                f"{interval_text(r['confirmation']['auc_mean'], r['confirmation']['auc_ci'])} | "
                f"{B.setting_text(r['chosen'])} |"
            )
    curves(data, suite, benchmark_folder, docs)
    picture = cluster_picture(data, suite, benchmark_folder, docs)
    lines += [
        "",
        "![learning curves](figures/online_basis_curves.png)\n",
        f"Mountain Car, its defaults: {picture}; greedy policy behind, 1-σ ellipses.\n",
        "![centres](figures/online_basis_mountain_car.png)\n",
    ]
    path = docs / "ONLINE_BASIS.md"
    path.write_text("\n".join(lines) + "\n")
    return path


if __name__ == "__main__":
    print(main())
    sys.exit(0)
