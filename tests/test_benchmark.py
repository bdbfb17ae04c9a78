"""``okbc benchmark``: the same budget for every method, disjoint seeds, the conservative choice,
rows that rerun with ``okbc run``, resuming, and the statistics it ranks with."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
from rliable import metrics

from okbc import cli
from okbc.agents import SarsaLambda
from okbc.bases import Fourier
from okbc.experiments import benchmark as bench
from okbc.experiments import statistics
from okbc.experiments.benchmark import Method, Protocol, Suite, Task
from okbc.experiments.config import Experiment
from okbc.experiments.statistics import conservative_bound, holm, interval_text
from okbc.experiments.sweep import Sweep, load_sweep, run_sweep

# Small bootstraps across tasks: what the tests check of the aggregate is its structure and
# which method it ranks where, not its intervals' last digits (the full protocol's took 80%
# of these tests' time).
TINY = Protocol(
    "test", tuning_runs=2, report_runs=3, confirmation_runs=2, max_episodes=None,
    bootstrap_reps=200, improvement_reps=50,
)  # fmt: skip
TASKS = (
    Task("mountain_car", "mountain_car", "rlglue", 4, {"max_steps": 2000}, "tiny Mountain Car"),
    Task("cartpole_rlglue_reward", "cartpole", "rlglue", 4, {"max_steps": 300}, "tiny Cart-Pole"),
)
METHODS = (
    # Two settings each, far apart, so that choosing between them matters.
    Method(
        "kc_sarsa", "kernel_clustering", "sarsa_lambda", "clustering", {}, {"alpha": [0.05, 0.5]}
    ),
    Method("fourier", "fourier", "sarsa_lambda", "Fourier", {"order": 1}, {"alpha": [0.005, 0.1]}),
    Method(
        "rbf_lspi",
        "rbf",
        "online_lspi",
        "RBF LSPI",
        {"n_centers": 3},
        {"regularization": [1.0, 100.0]},
    ),
    # okbc's own basis, whose knob sets two settings at once
    Method(
        "sc",
        "state_clustering",
        "true_online_sarsa_lambda",
        "state clustering",
        {"alpha": 0.25},
        {"kernels": [{"normalized": False, "levels": 3}, {"normalized": True, "levels": 1}]},
    ),
    # the same basis configured as another method: its family tells them apart
    Method(
        "lg",
        "state_clustering",
        "true_online_sarsa_lambda",
        "local Gaussians",
        {**bench.LOCAL_GAUSSIANS, "alpha": 0.25},
        {"resolution": bench.GRIDS["local_gaussians"]["resolution"]},
        family="local_gaussians",
    ),
    Method("ifdd", "ifdd", "sarsa_lambda", "iFDD+", {"bins": 5}, {"alpha": [0.1, 0.5]}),
    # okbc's newest basis with its defaults: untuned, one setting
    Method("oc", "optimistic_clustering", "true_online_sarsa_lambda", "optimistic", {}, {}),
)
METHODS += (bench.defaults_row(METHODS[1]),)  # Fourier's defaults, beside its tuned row
RANKED = tuple(m for m in METHODS if m.ranked)
CHECK = Method(
    "check", "tile_coding", "sarsa_lambda", "tiles", {"alpha": 0.5}, {}, ("mountain_car",)
)


def test_settings_at_an_end_of_a_grid_axis_are_flagged():
    grid = {"alpha": [0.1, 0.2, 0.4], "order": [2, 3]}
    assert bench.grid_edges(grid, {"alpha": 0.4, "order": 2}) == ["alpha"]
    assert bench.grid_edges(grid, {"alpha": 0.1, "order": 3}) == ["alpha"]
    assert bench.grid_edges(grid, {"alpha": 0.2, "order": 3}) == []  # two values: no edge


def test_holm_adjusts_by_rank_and_keeps_the_order():
    assert holm([0.01, 0.04, 0.03, 0.2]) == pytest.approx([0.04, 0.09, 0.09, 0.2])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([]) == []


def test_the_criterion_prefers_a_setting_good_on_every_seed():
    steady = np.array([120.0, 122.0, 119.0, 121.0, 123.0])
    edge = np.array([95.0, 96.0, 94.0, 97.0, 200.0])  # better mean, one seed fails
    assert edge.mean() < steady.mean()
    assert conservative_bound(steady, False) < conservative_bound(edge, False)
    # Where longer is better the bad side is the lower bound, negated.
    assert conservative_bound(steady, True) < conservative_bound(steady - 50, True)


def test_every_method_has_the_same_budget_and_every_setting_builds():
    suite = Suite(bench.FULL)
    assert {len(m.settings_grid()) for m in suite.methods if m.tuned} == {suite.budget}
    untuned = [m.key for m in suite.methods if not m.tuned and m.ranked]
    # optimistic clustering's defaults and make_agent: one setting each, fewer runs, never more
    assert untuned == ["oc_true_online", "make_agent"]
    assert suite.method("oc_true_online").settings_grid() == [{}]
    for task, method in suite.pairs():
        for setting in method.settings_grid():
            bench.experiment(task, method, setting, 1, bench.TUNING_SEED, bench.FULL)
    unequal = Method("x", "fourier", "sarsa_lambda", "x", {}, {"alpha": [0.1, 0.2, 0.4]})
    with pytest.raises(ValueError, match="same tuning budget"):
        Suite(TINY, TASKS, (*METHODS, unequal))


def test_tuning_seeds_are_disjoint_from_report_seeds():
    task, method = Suite(bench.FULL).pairs()[0]
    setting = method.settings_grid()[0]
    tuning = bench.experiment(task, method, setting, 5, bench.TUNING_SEED, bench.FULL)
    report = bench.experiment(task, method, setting, 20, bench.REPORT_SEED, bench.FULL)
    assert not {tuning.run_seed(r) for r in range(5)} & {report.run_seed(r) for r in range(20)}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    suite = Suite(TINY, TASKS, METHODS, CHECK)
    bench.benchmark(out / "runs", out / "report", workers=1, stream=None, suite=suite)
    return suite, out


def report(out):
    return json.loads((out / "report" / "BENCHMARK.json").read_text())


def test_rows_are_ranked_in_the_tasks_direction_with_every_field(tiny):
    suite, out = tiny
    data = report(out)
    fields = {
        "task", "method", "basis", "learner", "settings", "tuning", "n_runs", "n_diverged",
        "auc_mean", "auc_ci", "final_mean", "final_ci", "steps_per_second", "rank",
        "tied_with_best", "command",
    }  # fmt: skip
    for task in suite.tasks:
        rows = [r for r in data["rows"] if r["task"] == task.key]
        assert [r["rank"] for r in rows] == list(range(1, len(RANKED) + 1))
        assert all(fields <= set(r) for r in rows)
        means = [r["auc_mean"] for r in rows]
        assert means == sorted(means, reverse=task.higher_is_better)
        assert rows[0]["tied_with_best"] and rows[0]["vs_best"] is None
        assert all(r["n_runs"] == TINY.report_runs and r["steps_per_second"] > 0 for r in rows)
        assert {"task", "basis", "learner"} == set(rows[0]["settings"])
    for name in ("BENCHMARK.md", "figures/benchmark_ranking.png", "figures/benchmark_curves.png"):
        assert (out / "report" / name).exists()
    assert "short benchmark" in (out / "report" / "BENCHMARK.md").read_text()


def test_the_chosen_setting_has_the_best_bound_of_the_tuning_scores(tiny):
    _, out = tiny
    for row in report(out)["rows"]:
        scores = row["tuning"]["scores"]
        assert len(scores) == (2 if row["tuning"]["grid"] else 1)  # an untuned method: one
        assert row["chosen"] == min(scores, key=lambda s: s["bound"])["setting"]
        assert row["tuning"]["seed"] == bench.TUNING_SEED
        assert row["tuning"]["task"] == row["task"]
    chosen = {json.dumps(r["chosen"]) for r in report(out)["rows"]}
    firsts = {json.dumps(r["tuning"]["scores"][0]["setting"]) for r in report(out)["rows"]}
    assert chosen != firsts  # not simply the first setting every time


def test_a_rows_command_reruns_its_numbers_with_okbc_run(tiny, tmp_path):
    _, out = tiny
    rows = report(out)["rows"]
    row = next(r for r in rows if r["method"] == "rbf_lspi" and r["task"].startswith("cartpole"))
    argv = [*shlex.split(row["command"])[1:], "--out", str(tmp_path / "again"), "--workers", "1"]
    assert cli.main(argv) == 0
    with open(tmp_path / "again" / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    per_run = [
        np.mean([float(r["steps"]) for r in rows if r["run"] == str(run)])
        for run in range(row["n_runs"])
    ]
    assert np.mean(per_run) == row["auc_mean"]


def test_the_external_check_is_reported_in_both_blocks(tiny):
    _, out = tiny
    check = report(out)["sutton_barto_check"]
    assert check["method"] == "tiles"
    for block, runs in (("report", TINY.report_runs), ("confirmation", TINY.confirmation_runs)):
        numbers = check[block]
        assert numbers["n_runs"] == runs and numbers["episodes"] == 4
        assert numbers["ci"][0] <= numbers["mean"] <= numbers["ci"][1]
    assert check["report"]["mean"] != check["confirmation"]["mean"]  # other seeds


def test_each_row_is_tested_again_on_the_confirmation_block(tiny):
    _, out = tiny
    rows = report(out)["rows"]
    for task in TASKS:
        ranked = [r for r in rows if r["task"] == task.key]
        better = any(r["confirmation"]["verdict"] == "better" for r in ranked)
        for row in ranked:
            c = row["confirmation"]
            assert c["n_runs"] == TINY.confirmation_runs
            assert c["auc_ci"][0] <= c["auc_mean"] <= c["auc_ci"][1]
            assert c["auc_mean"] != row["auc_mean"]  # other seeds
            said = "best" if row["rank"] == 1 else "tied" if row["tied_with_best"] else "worse"
            assert (c["verdict"] == "best") == (row["rank"] == 1)
            assert c["agrees"] == (not better if said == "best" else c["verdict"] == said)
            assert 0.0 <= row["collapsed"] <= 1.0 and 0.0 <= c["collapsed"] <= 1.0
    seeds = {
        block: {bench.experiment(TASKS[0], METHODS[0], {}, runs, seed, TINY).run_seed(r)
                for r in range(runs)}
        for block, runs, seed in (
            ("tuning", 10, bench.TUNING_SEED), ("report", 50, bench.REPORT_SEED),
            ("confirmation", bench.FULL.confirmation_runs, bench.CONFIRMATION_SEED),
        )
    }  # fmt: skip
    assert not seeds["confirmation"] & (seeds["report"] | seeds["tuning"])


def test_no_committed_development_sweep_draws_report_or_confirmation_seeds():
    """A default chosen on a sweep's seeds is developed on them: they must not be reported."""
    reported = {
        bench.experiment(TASKS[0], METHODS[0], {}, runs, seed, TINY).run_seed(r)
        for runs, seed in (
            (bench.FULL.report_runs, bench.REPORT_SEED),
            (bench.FULL.confirmation_runs, bench.CONFIRMATION_SEED),
        )
        for r in range(runs)
    }
    sweeps = sorted((Path(__file__).parents[1] / "docs" / "results").glob("*/*.toml"))
    assert len(sweeps) >= 5  # the sigma0 sweeps and the ablations
    for path in sweeps:
        drawn = {u.experiment.run_seed(u.run) for u in load_sweep(path).units()}
        assert not drawn & reported, path


class Runs:
    """A stand-in for Results: only what the verdicts read."""

    def __init__(self, values):
        self.values = np.asarray(values, dtype=float)
        self.steps = self.values[:, None]  # one episode per run

    def per_run_mean(self):
        return self.values


def test_verdicts_against_the_best_see_worse_tied_and_better():
    task = TASKS[0]  # fewer steps is better
    rng = np.random.default_rng(0)
    best = Runs(100 + rng.normal(0, 1, 30))
    verdicts = bench.versus_best(
        task, [best, Runs(130 + rng.normal(0, 1, 30)), Runs(100 + rng.normal(0, 1, 30)),
               Runs(70 + rng.normal(0, 1, 30))]
    )  # fmt: skip
    assert [v for v, _ in verdicts] == ["best", "worse", "tied", "better"]
    assert verdicts[1][1]["difference"] == pytest.approx(30, abs=1)  # this one minus the best
    longer = TASKS[1]
    assert [v for v, _ in bench.versus_best(longer, [best, Runs(best.values - 30)])][1] == "worse"


def test_a_collapsed_run_is_one_beyond_three_times_the_best_mean():
    shorter, longer = TASKS
    assert bench.collapse_threshold(shorter, 100.0) == 300.0
    assert bench.collapse_threshold(longer, 900.0) == 300.0
    runs = [100, 250, 301, 5000]
    assert bench.collapsed_count(runs, shorter, 300.0) == 2
    assert bench.collapsed_count(runs, longer, 300.0) == 2  # 100 and 250 fell short


def test_a_method_is_marked_once_its_collapse_rate_excludes_zero(tiny):
    _, out = tiny
    data = report(out)
    text = (out / "report" / "BENCHMARK.md").read_text()
    for row in (*data["rows"], *data["defaults_rows"]):
        task = next(t for t in TASKS if t.key == row["task"])
        # beyond three times the best tuned method's mean: the fixed end, not the table's best
        threshold = bench.collapse_threshold(task, data["tasks"][task.key]["ends"]["best"])
        for block, runs, seed in (
            (row, TINY.report_runs, bench.REPORT_SEED),
            (row["confirmation"], TINY.confirmation_runs, bench.CONFIRMATION_SEED),
        ):
            exp = bench.experiment(task, suite_method(row["method"]), row["chosen"], runs, seed,
                                   TINY)  # fmt: skip
            values = bench.results_of(exp, out / "runs").per_run_mean()
            assert block["collapses"] == bench.collapsed_count(values, task, threshold)
            low, high = block["collapse_ci"]
            assert low <= block["collapsed"] <= high and (low == 0) == (block["collapses"] == 0)
        pooled = row["collapses"] + row["confirmation"]["collapses"]
        assert row["collapse_marked"] == (pooled > 0)  # the exact interval: 0 only at none
    # every ranked row's title carries the mark exactly when it is marked
    for row in data["rows"]:
        mark = " †" if row["collapse_marked"] else ""
        assert f"| {row['rank']} | {row['title']}{mark} | " in text
    assert statistics.proportion_interval(0, 50) == (0.0, pytest.approx(0.0711, abs=1e-4))
    low, high = statistics.proportion_interval(1, 50)  # Clopper-Pearson
    assert low == pytest.approx(0.000506, abs=1e-6) and high == pytest.approx(0.1065, abs=1e-4)


def test_collapse_marks_count_both_blocks():
    row = {"collapses": 0, "n_runs": 50, "confirmation": {"collapses": 1, "n_runs": 50}}
    assert bench.rows.collapse_marked(row)
    row["confirmation"]["collapses"] = 0
    assert not bench.rows.collapse_marked(row)


def test_the_iqm_is_robust_to_a_collapse_the_mean_is_not():
    values = np.array([100.0 + i for i in range(19)] + [10_000.0])  # one collapsed run in 20
    iqm, (low, high) = statistics.iqm_interval(values)
    assert iqm == pytest.approx(metrics.aggregate_iqm(values[:, None]))  # rliable's IQM
    assert 100 < low <= iqm <= high < 120
    assert statistics.mean_interval(values)[0] > 590


def test_the_detectable_difference_is_found_at_the_stated_power():
    """Samples whose means differ by the detectable difference are told apart about 80% of
    the time by a two-sided test at 5%: a wrong z or a missing square root fails this."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(100, 10, 50), rng.normal(100, 30, 50)
    shift = statistics.detectable_difference(a, b)
    standard_error = np.sqrt(a.var(ddof=1) / 50 + b.var(ddof=1) / 50)
    assert shift / standard_error == pytest.approx(1.95996 + 0.84162, abs=1e-4)
    found = 0
    for _ in range(4000):  # Welch's z on fresh samples with the same spreads
        x, y = rng.normal(100, 10, 50), rng.normal(100 + shift, 30, 50)
        z = (y.mean() - x.mean()) / np.sqrt(x.var(ddof=1) / 50 + y.var(ddof=1) / 50)
        found += abs(z) > 1.96
    assert 0.75 < found / 4000 < 0.86


def test_every_verdict_states_the_difference_its_block_resolves(tiny):
    _, out = tiny
    data = report(out)
    text = (out / "report" / "BENCHMARK.md").read_text()
    for task in TASKS:
        resolution = data["tasks"][task.key]["resolution"]
        assert set(resolution) == {"report", "confirmation"} and all(
            v > 0 for v in resolution.values()
        )
        assert f"±{resolution['report']:,.1f} (report block)" in text
        for row in (r for r in data["rows"] if r["task"] == task.key and r["rank"] > 1):
            for block in (row, row["confirmation"]):
                assert block["vs_best"]["detectable"] > 0


def test_defaults_stand_beside_their_tuned_row_and_are_compared_with_it(tiny):
    _, out = tiny
    data = report(out)
    ranked = {(r["task"], r["method"]): r for r in data["rows"]}
    text = (out / "report" / "BENCHMARK.md").read_text()
    section = text.split("## Defaults beside tuned")[1].split("\n## ")[0]
    assert [r["method"] for r in data["defaults_rows"]] == ["fourier_defaults"] * len(TASKS)
    for row in data["defaults_rows"]:
        tuned = ranked[row["task"], "fourier"]
        assert row["defaults_of"] == "fourier" and "rank" not in row
        assert row["chosen"] == {} and row["settings"]["basis"]["order"] == 1  # fixed: kept
        for block, base in ((row, tuned), (row["confirmation"], tuned["confirmation"])):
            vs = block["vs_tuned"]
            assert vs["difference"] == pytest.approx(block["auc_mean"] - base["auc_mean"])
            assert vs["ci"][0] <= vs["difference"] <= vs["ci"][1]
            assert vs["verdict"] in ("better", "worse", "tied")
        assert interval_text(row["auc_mean"], row["auc_ci"]) in section
    assert Suite(bench.FULL).method("fourier_sarsa_defaults").grid == {}
    full = Suite(bench.FULL)
    for m in full.methods:  # every tuned method has its defaults, unranked, its fixed settings
        if m.tuned:
            d = next(x for x in full.methods if x.defaults_of == m.key)
            assert not d.tuned and d.settings == m.settings and d.family == m.family
    assert full.method("oc_true_online").ranked  # okbc's one-setting method stays ranked


def test_one_answer_across_tasks_normalises_each_task_by_fixed_ends_and_aggregates_with_rliable(
    tiny,
):
    _, out = tiny
    data = report(out)
    rows = data["rows"]
    aggregate, pairs = data["aggregate"], data["probability_of_improvement"]
    assert set(aggregate) == {m.key for m in RANKED}  # every method ran on both tasks
    assert set(data["aggregate_defaults"]) == {"fourier_defaults"}
    for task in TASKS:
        ends = data["tasks"][task.key]["ends"]
        tuned = {r["method"]: r["auc_mean"] for r in rows if r["task"] == task.key
                 and suite_method(r["method"]).tuned}  # fmt: skip
        best = (max if task.higher_is_better else min)(tuned, key=tuned.get)
        assert (ends["best_method"], ends["best"]) == (best, tuned[best])
        random = bench.results_of(
            bench.experiment(task, bench.RANDOM_POLICY, {}, TINY.report_runs, 0, TINY),
            out / "runs",
        )
        assert ends["random"] == pytest.approx(np.mean(random.per_run_mean()))
        assert ends["random_runs"] == TINY.report_runs
    for method, numbers in {**aggregate, **data["aggregate_defaults"]}.items():
        # the mean of normalised per-run scores is the mean over tasks of the normalised mean;
        # the confirmation block is normalised by the report block's ends
        expected, confirmation = [], []
        for task in TASKS:
            row = next(r for r in (*rows, *data["defaults_rows"])
                       if r["task"] == task.key and r["method"] == method)  # fmt: skip
            ends = data["tasks"][task.key]["ends"]
            z, one = ends["random"], ends["best"]
            expected.append((row["auc_mean"] - z) / (one - z))
            confirmation.append((row["confirmation"]["auc_mean"] - z) / (one - z))
            assert row["normalised"] == pytest.approx(expected[-1])
        assert numbers["mean"] == pytest.approx(np.mean(expected))
        assert numbers["confirmation"]["mean"] == pytest.approx(np.mean(confirmation))
        for block in (numbers, numbers["confirmation"]):
            assert block["mean_ci"][0] <= block["mean"] <= block["mean_ci"][1]
            assert block["iqm_ci"][0] <= block["iqm"] <= block["iqm_ci"][1]
    for method in aggregate:
        for other, (p, (low, high)) in pairs[method].items():
            assert low <= p <= high and p + pairs[other][method][0] == pytest.approx(1.0)
    for name in ("aggregate", "profiles", "improvement"):
        assert (out / "report" / "figures" / f"benchmark_{name}.png").exists()
    text = (out / "report" / "BENCHMARK.md").read_text()
    assert "## One answer across tasks (rliable)" in text and "confirmation IQM" in text
    assert "First by IQM: " in text


def suite_method(key):
    return next(m for m in METHODS if m.key == key)


def test_the_ends_do_not_move_when_a_failing_or_untuned_method_joins():
    task = TASKS[0]  # fewer steps is better
    random, tuned = Runs([900.0, 1000.0, 1100.0]), Runs([100.0, 110.0, 120.0])
    tuned_method = Method("t", "fourier", "sarsa_lambda", "t", {}, {"alpha": [0.1, 0.2]})
    suite = Suite(TINY, (task,), (tuned_method,), None)
    blocks = {"report": {(task.key, "random_policy"): random, (task.key, "t"): tuned}}
    ends = bench.task_ends(task, blocks, suite)
    assert (ends["random"], ends["best"], ends["best_method"]) == (1000.0, 110.0, "t")
    failing = Method("f", "fourier", "sarsa_lambda", "f", {}, {})  # untuned: not a reference
    bigger = Suite(TINY, (task,), (tuned_method, failing), None)
    blocks["report"][task.key, "f"] = Runs([50.0, 60.0, 70.0])  # better, but not a reference
    assert bench.task_ends(task, blocks, bigger) == ends
    assert bench.normalised(110.0, ends) == 1.0 and bench.normalised(1000.0, ends) == 0.0
    assert ends["ahead"]
    blocks["report"][task.key, "t"] = Runs([1000.0, 1100.0, 1200.0])  # worse than random
    assert not bench.task_ends(task, blocks, suite)["ahead"]


def test_running_again_resumes_and_another_protocol_reuses_the_units_it_shares(tiny):
    suite, out = tiny
    units = sorted((out / "runs" / "units").iterdir())
    stamps = [p.stat().st_mtime_ns for p in units]
    before = report(out)["rows"]
    bench.benchmark(out / "runs", out / "report", workers=1, stream=None, suite=suite)
    assert sorted((out / "runs" / "units").iterdir()) == units
    assert [p.stat().st_mtime_ns for p in units] == stamps  # nothing was run again
    assert report(out)["rows"] == before
    learning = report(out)["learning_seconds"]  # per phase, per method that ran in it
    assert set(learning) == {"tuning", "report", "confirmation"}
    assert set(learning["tuning"]) == {m.key for m in METHODS}
    assert set(learning["report"]) == {m.key for m in (*METHODS, CHECK, bench.RANDOM_POLICY)}
    assert all(s > 0 for phase in learning.values() for s in phase.values())
    for method in METHODS:  # every setting's tuning runs counted, not one setting's
        spent = sum(
            bench.results_of(
                bench.experiment(task, method, setting, TINY.tuning_runs, bench.TUNING_SEED, TINY),
                out / "runs",
            ).wall_seconds
            for task in TASKS
            if task.tuned_on is None
            for setting in TINY.grid(method)
        )
        assert learning["tuning"][method.key] == pytest.approx(spent)
    invocations = json.loads((out / "runs" / "invocations.json").read_text())
    assert report(out)["invocations"] == invocations and len(invocations) == 2
    assert all(i["seconds"] >= 0 for i in invocations)
    total = sum(i["seconds"] for i in invocations) / 60
    assert (
        f"Wall time: {total:,.1f} minutes over 2 invocations"
        in (out / "report" / "BENCHMARK.md").read_text()
    )
    # the second report was compared with the first, which it replaced: nothing moved
    again = (out / "report" / "BENCHMARK.md").read_text()
    assert "## Since the previous report" in again
    assert "moved beyond their previous interval: none." in again
    fewer = Suite(TINY, TASKS, METHODS[:2], CHECK)  # methods may change: units are reused
    bench.benchmark(out / "runs", out / "fewer", workers=1, stream=None, suite=fewer)
    assert [p.stat().st_mtime_ns for p in units] == stamps
    assert sorted((out / "runs" / "units").iterdir()) == units
    more = Suite(dataclasses.replace(TINY, report_runs=TINY.report_runs + 1), TASKS, METHODS, CHECK)
    bench.benchmark(out / "runs", out / "more", workers=1, stream=None, suite=more)
    assert [p.stat().st_mtime_ns for p in units] == stamps  # kept, and one more run per row
    added = len(list((out / "runs" / "units").iterdir())) - len(units)
    more_data = json.loads((out / "more" / "BENCHMARK.json").read_text())
    rows = more_data["rows"] + more_data["defaults_rows"]
    assert {r["n_runs"] for r in rows} == {TINY.report_runs + 1}
    # a csv and a seal per new run: each row's, the check's, the random policy's on each task
    assert added == 2 * (len(rows) + 1 + len(TASKS))


def test_a_knob_of_several_settings_sets_them_all():
    grid = next(m for m in METHODS if m.key == "sc").settings_grid()
    assert grid == [{"normalized": False, "levels": 3}, {"normalized": True, "levels": 1}]
    assert bench.grid_edges({"kernels": [{"levels": 1}] * 3}, grid[0]) == []


def test_the_new_basis_is_compared_with_its_rivals_and_the_verdict_follows(tiny):
    _, out = tiny
    data = report(out)
    rows = {(r["task"], r["method"]): r for r in data["rows"]}
    comparisons = data["new_basis"]["comparisons"]
    for task in TASKS:  # the best row of every other family, once each
        ranked = [r for r in data["rows"] if r["task"] == task.key]
        best = {}
        for r in ranked:
            best.setdefault(r["family"], r["method"])
        del best["optimistic_clustering"]
        mine = [c for c in comparisons if c["task"] == task.key]
        assert sorted(c["rival"] for c in mine) == sorted(best.values())
        assert len(best) == 6  # kernel clustering, Fourier, RBF, state clustering, lg, iFDD+
    for c in comparisons:
        ours, rival = rows[c["task"], c["method"]], rows[c["task"], c["rival"]]
        assert ours["basis"] == "optimistic_clustering" and c["method"] == "oc"
        assert rival["family"] == c["rival_family"] != "optimistic_clustering"
        assert ours["chosen"] == {}  # untuned: its defaults
        assert c["difference"] == pytest.approx(ours["auc_mean"] - rival["auc_mean"])
        low, high = c["difference_ci"]
        sign = 1 if c["task"].startswith("cartpole") else -1  # +1 where longer is better
        significant = c["p_holm"] < 0.05
        better = significant and (low > 0 if sign > 0 else high < 0)
        worse = significant and (high < 0 if sign > 0 else low > 0)
        (o_low, o_high), (r_low, r_high) = ours["auc_ci"], rival["auc_ci"]
        apart = o_low > r_high if sign > 0 else o_high < r_low
        expected = (
            "beats it, intervals apart" if better and apart
            else "better, but the intervals overlap" if better
            else "worse" if worse
            else "not shown different"
        )  # fmt: skip
        assert c["verdict"] == expected
    text = (out / "report" / "BENCHMARK.md").read_text()
    assert "## Where optimistic state clustering (okbc's) stands" in text
    # an untuned method's chosen setting and grid are named, not left blank
    ranked = [  # its rows in the tasks' rankings (the rliable table has 7 columns, these 12)
        line
        for line in text.splitlines()
        if re.match(r"\| \d+ \| optimistic \|", line) and line.count(" | ") >= 10
    ]
    assert len(ranked) == len(TASKS)
    assert all(line.rsplit(" | ", 1)[1].startswith("its defaults") for line in ranked), ranked
    # the grids are one sub-item per tuned method, not one paragraph of every setting; the
    # methods with no grid are counted and named on one line, not listed as "its defaults"
    grids = text.split("- **Grids**", 1)[1].split("\n- **", 1)[0].splitlines()[1:]
    tuned = [m for m in METHODS if m.tuned]
    assert [line.split(":")[0] for line in grids] == [f"    - {m.title}" for m in tuned]
    assert "\n- **No grid**: 1 defaults row (" in text
    assert "; ranked with one setting: optimistic.\n" in text


@pytest.mark.parametrize(
    "invocations",
    [
        {"started": "x", "revision": "y", "seconds": 1.0},  # not a list
        [{"started": "x", "revision": "y", "seconds": -1.0}],
        [{"started": "x", "revision": "y", "seconds": "60"}],
        [{"started": "x", "revision": "y", "seconds": True}],
        [{"started": "x", "revision": "y", "seconds": 1e400}],  # inf
        [{"started": "x", "revision": "y"}],
        [{"started": "x", "revision": "y", "seconds": 1.0, "units": 3}],
        [{"started": 1, "revision": "y", "seconds": 1.0}],
        ["x"],
    ],
)
def test_a_crafted_invocation_record_is_refused_before_anything_is_written(tmp_path, invocations):
    out = tmp_path / "runs"
    out.mkdir()
    (out / "invocations.json").write_text(json.dumps(invocations))
    with pytest.raises(ValueError, match="invocation"):
        bench.benchmark(out, workers=1, stream=None, suite=Suite(TINY, TASKS, METHODS, CHECK))
    written = sorted(p.name for p in out.iterdir() if not p.name.startswith(".okbc."))  # lock
    assert written == ["invocations.json"]


def test_bad_workers_are_refused_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["benchmark", "--out", str(tmp_path / "b"), "--workers", "0"])
    assert exc.value.code == 2 and "workers must be an int >= 1" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_time_limit_replaces_the_registered_one_on_both_paths():
    exp = Experiment(
        task="mountain_car",
        basis="fourier",
        variant="gymnasium",
        settings={"time_limit": 1000},
        episodes=1,
        runs=1,
    )
    assert exp.resolved_settings()["task"]["time_limit"] == 1000
    compiled = exp.build(0)
    generic = SarsaLambda(exp.build(0).env, Fourier(), seed=exp.run_seed(0), path="generic")
    steps = compiled.learn(1)["steps"][0]
    assert steps > 200  # Gymnasium's own limit would have stopped it at 200
    assert generic.learn(1)["steps"][0] == steps
    with pytest.raises(ValueError, match=r"time_limit must be an int >= 1 and < 2\*\*63, got 0"):
        Experiment(task="mountain_car", basis="fourier", settings={"time_limit": 0})


def test_online_bases_are_side_by_side_each_with_its_best_learner(tiny):
    _, out = tiny
    data = report(out)
    text = (out / "report" / "BENCHMARK.md").read_text()
    section = text.split("## Online bases side by side")[1].split("\n## ")[0]
    for task in TASKS:
        rows = [r for r in data["rows"] if r["task"] == task.key]
        table = section.split(f"### {task.title}")[1].split("###")[0]
        listed = [line.split(" | ")[0].strip("| ") for line in table.splitlines()[4:] if line]
        families = [f for f in bench.ONLINE_BASES if any(r["family"] == f for r in rows)]
        assert listed == [bench.ONLINE_BASES[f] for f in families]
        for family in families:
            best = next(r for r in rows if r["family"] == family)  # rows are ranked
            line = next(
                x for x in table.splitlines() if x.startswith(f"| {bench.ONLINE_BASES[family]} |")
            )
            assert f"| {best['rank']} of {len(rows)} |" in line
            assert interval_text(best["auc_mean"], best["auc_ci"]) in line
            # a tie the confirmation block does not give again is marked
            assert ("(not confirmed)" in line) == (not best["confirmation"]["agrees"])
            assert best["features_at_end"] > 0
    # only okbc's newest basis is compared with the others
    assert {c["method"] for c in data["new_basis"]["comparisons"]} == {"oc"}


def test_a_method_developed_beyond_its_grid_says_so_in_its_row(tiny):
    _, out = tiny
    text = (out / "report" / "BENCHMARK.md").read_text()
    for row in report(out)["rows"]:
        developed = row["family"] in (
            "state_clustering", "optimistic_clustering", "ifdd", "local_gaussians"
        )  # fmt: skip
        assert (row["development"] is not None) == developed
        mark = " †" if row["collapse_marked"] else ""
        line = next(
            x
            for x in text.splitlines()
            if x.startswith(f"| {row['rank']} | {row['title']}{mark} |")
        )
        assert ("developed beyond the grid" in line) == developed


def test_make_agent_is_tested_against_the_best_other_and_every_defaults_row():
    """Its goal's tally follows the verdicts: on Mountain Car (fewer steps better) it is ahead
    of both defaults rows and tied with the best; on Cart-Pole (longer better) a defaults row
    beats it and the best is ahead of it, in the report block and not in the confirmation."""
    from okbc.experiments.benchmark.rows import make_agent_verdicts

    rng = np.random.default_rng(1)
    car_key, pole_key = "mountain_car", "cartpole_rlglue_reward"

    def runs(mean):
        return Runs(mean + rng.normal(0, 1, 30))

    means = {  # (task, method) -> mean per-run AUC, per block
        "report": {
            (car_key, "make_agent"): 100, (car_key, "kc_sarsa"): 100,
            (car_key, "fourier"): 150, (car_key, "rbf_lspi"): 130,
            (pole_key, "make_agent"): 100, (pole_key, "kc_sarsa"): 200,
            (pole_key, "fourier"): 150, (pole_key, "rbf_lspi"): 50,
        },
    }  # fmt: skip
    means["confirmation"] = {**means["report"], (pole_key, "kc_sarsa"): 100}
    blocks = {b: {k: runs(v) for k, v in m.items()} for b, m in means.items()}
    tables = {
        t.key: {
            "ranked": sorted(
                ({"method": k, "rank": 0, "auc_mean": means["report"][t.key, k]}
                 for k in ("make_agent", "kc_sarsa")),
                key=lambda r: -r["auc_mean"] if t.higher_is_better else r["auc_mean"],
            ),
            "defaults": [{"method": "fourier"}, {"method": "rbf_lspi"}],
        }
        for t in TASKS
    }  # fmt: skip
    for table in tables.values():
        for rank, row in enumerate(table["ranked"], 1):
            row["rank"] = rank
    suite = Suite(TINY, TASKS, (*METHODS, bench.MAKE_AGENT), None)
    summaries = {s["task"]: s for s in make_agent_verdicts(suite, blocks, tables)}
    car, pole = summaries[car_key], summaries[pole_key]
    assert car["goal_task"] and pole["goal_task"]
    for block in ("report", "confirmation"):
        assert car[block]["vs_best_other"]["rival"] == "kc_sarsa"
        assert car[block]["vs_best_other"]["verdict"] == "not shown different"
        assert car[block]["first_or_tied"] and car[block]["defaults_beaten"] == 2
        assert [d["verdict"] for d in pole[block]["vs_defaults"]] == [
            "worse", "beats it, intervals apart"
        ]  # fmt: skip
        assert pole[block]["defaults_beaten"] == 1
    assert pole["report"]["vs_best_other"]["verdict"] == "worse"
    assert not pole["report"]["first_or_tied"]
    assert pole["confirmation"]["first_or_tied"]  # level with the best on those runs
    text = "\n".join(bench.report.make_agent_section(suite, list(summaries.values())))
    assert (
        "- Report block: better than every defaults row on 1 of 2 tasks; first or tied with "
        "the best on 1 of 2 of the goal's tasks." in text
    )
    assert (
        "- Confirmation block: better than every defaults row on 1 of 2 tasks; first or "
        "tied with the best on 2 of 2 of the goal's tasks." in text
    )
    assert "1 of 2 (not: Fourier)" in text and "2 of 2 |" in text
    # the shorter list is the one named: fewer than half beaten names those it beats
    three = {"vs_defaults": [{"rival": m.key, "verdict": v} for m, v in zip(
        METHODS[:3], ("worse", "beats it, intervals apart", "not shown different"), strict=True
    )]}  # fmt: skip
    assert bench.report._defaults_text(suite, three) == f"1 of 3 (only: {METHODS[1].title})"


def test_each_suite_times_its_own_invocations_of_a_shared_folder():
    """Suites share a folder (and its units): a report's wall time is its own suite's, the
    others named, not added (before, the any-task suite's hours read as the benchmark's)."""
    invocations = [
        {"started": "a", "revision": "r", "seconds": 600.0},  # before suites were named
        {"started": "b", "revision": "r", "seconds": 3000.0, "suite": "any-task"},
        {"started": "c", "revision": "r", "seconds": 120.0, "suite": "full"},
        {"started": "d", "revision": "r", "seconds": None, "suite": "full"},
        {"started": "e", "revision": "r", "seconds": 60.0, "suite": "full"},
    ]
    text = bench.report._wall_time_text(invocations, "full")
    assert text.startswith("Wall time: 3.0 minutes over 3 invocations (2.0, 1.0)")
    assert "1 killed before recording its time" in text
    assert "the folder's 2 other invocations" in text
    assert text.endswith(
        "; the statistics and figures of this report, after the runs, are not counted."
    )
    assert bench.report._wall_time_text(invocations, "any-task").startswith(
        "Wall time: 50.0 minutes; the folder's 4 other invocations"
    )


def test_an_invocation_names_its_suite_and_a_crafted_suite_is_refused(tiny, tmp_path):
    _, out = tiny
    invocations = json.loads((out / "runs" / "invocations.json").read_text())
    assert {i["suite"] for i in invocations} == {TINY.name}
    (tmp_path / "invocations.json").write_text(
        json.dumps([{"started": "a", "revision": "r", "seconds": 1.0, "suite": 3}])
    )
    with pytest.raises(ValueError, match="optionally suite"):
        bench.run.read_invocations(tmp_path)


def test_each_pairs_improvement_is_rliables_bootstrapped_once_and_its_mirror_is_exact():
    from rliable import metrics

    from okbc.experiments.benchmark import aggregate

    rng = np.random.default_rng(3)
    scores = {
        m: rng.normal(size=(5, 2)) + shift for m, shift in zip("abc", (0.0, 0.3, 0.3), strict=True)
    }
    scores["c"][:, 1] = scores["b"][:, 1]  # ties count a half
    table = aggregate._improvement(scores, reps=50)
    assert set(table) == set(scores) and all(set(table[m]) == set(scores) - {m} for m in scores)
    for a in scores:
        for b, (p, (low, high)) in table[a].items():
            assert p == pytest.approx(metrics.probability_of_improvement(scores[a], scores[b]))
            assert aggregate.probability_of_improvement(scores[a], scores[b]) == pytest.approx(
                metrics.probability_of_improvement(scores[a], scores[b]), abs=1e-12
            )
            assert low <= p <= high
            mirror_p, mirror_ci = table[b][a]
            assert mirror_p == pytest.approx(1.0 - p)
            assert mirror_ci == pytest.approx([1.0 - high, 1.0 - low], abs=1e-12)
    # the first pair's interval is rliable's own, from the same generator
    _, cis = aggregate._estimates(
        {"ab": (scores["a"], scores["b"])}, metrics.probability_of_improvement, 50
    )
    assert table["a"]["b"][1] == pytest.approx([float(v) for v in cis["ab"][:, 0]], abs=1e-12)


@pytest.mark.parametrize("shape", [(3, 4), (50, 4), (7, 1), (2, 2)])
def test_the_aggregates_statistics_are_rliables_own(shape):
    from rliable import library as rly
    from rliable import metrics

    from okbc.experiments.benchmark import aggregate

    rng = np.random.default_rng(shape[0])
    x = np.round(rng.normal(0.5, 0.6, size=shape), 1)  # rounded: ties, and runs at a threshold
    assert aggregate.iqm(x) == pytest.approx(metrics.aggregate_iqm(x), abs=1e-12)
    np.testing.assert_array_equal(
        aggregate.score_distribution(x), rly.score_distributions(x, aggregate.PROFILE_TAUS)
    )
    # and so are their bootstrap intervals, from the same resamples
    ours = aggregate._estimates({"m": x}, aggregate.iqm, 200)[1]["m"]
    theirs = aggregate._estimates({"m": x}, metrics.aggregate_iqm, 200)[1]["m"]
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def _online_basis_report():
    """docs/results/online_basis/report.py, the script that writes ONLINE_BASIS.md."""
    path = Path(__file__).parents[1] / "docs" / "results" / "online_basis" / "report.py"
    spec = importlib.util.spec_from_file_location("online_basis_report", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_online_basis_report_reads_this_benchmarks_json_and_units(tiny, tmp_path):
    suite, out = tiny
    docs, results = tmp_path / "docs", tmp_path / "results"
    shutil.copytree(out / "report", docs)
    results.mkdir()
    (results / "benchmark-full").symlink_to(out / "runs", target_is_directory=True)
    base = {
        "task": "mountain_car", "basis": "optimistic_clustering",
        "learner": "true_online_sarsa_lambda", "variant": "rlglue", "episodes": 4,
        "seed": bench.TUNING_SEED, "settings": {"max_steps": 2000},
    }  # fmt: skip
    ablation = Sweep(base=base, points=[{"alpha": 0.25}, {"prior_mass": 0.0}], seeds=2)
    run_sweep(ablation, results / "ablation-mountain_car", workers=1, stream=None)
    path = _online_basis_report().main(docs, results, suite, ("mountain_car",))
    text = path.read_text()
    data = report(out)
    # A verdict per goal task and method of the new basis, against every other family's best.
    for task in ("tiny Mountain Car", "tiny Cart-Pole"):
        assert f"**{task}, optimistic: goal" in text
    rivals = {r["family"] for r in data["rows"] if r["family"] != bench.NEW_BASIS}
    assert f"of the {len(rivals)} other families" in text
    # The ablation's table: the design, then its one change against it.
    assert "| the design |" in text and "| prior_mass = 0.0 |" in text
    # The new basis's benchmark rows with their confirmation numbers, and both figures; its
    # Mountain Car run relearned to the benchmark's own numbers (else the script raises).
    oc = next(r for r in data["rows"] if r["method"] == "oc" and r["task"] == "mountain_car")
    assert f"| tiny Mountain Car | {oc['rank']} | optimistic |" in text
    assert "centres after 4 episodes (report run 0)" in text
    for figure in ("online_basis_curves.png", "online_basis_mountain_car.png"):
        assert (docs / "figures" / figure).exists()
