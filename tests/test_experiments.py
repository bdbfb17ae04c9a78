"""The experiment harness and the CLI: files and their contents, resume, refusals, figures."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from okbc.agents import SarsaLambda
from okbc.cli import main
from okbc.experiments import Experiment, load_results, run_experiment
from okbc.experiments import reproduce as rep
from okbc.experiments.results import Results

OKBC = [sys.executable, "-m", "okbc.cli"]


def rows(path: Path) -> list[dict]:
    return list(csv.DictReader(path.read_text().splitlines()))


def without_seconds(path: Path) -> list[tuple]:
    return [tuple(v for k, v in row.items() if k != "seconds") for row in rows(path)]


def test_cli_run_writes_config_records_and_agents(tmp_path, capsys):
    out = tmp_path / "mc"
    code = main(
        [
            "run",
            "--task",
            "mountain_car",
            "--episodes",
            "3",
            "--runs",
            "2",
            "--seed",
            "7",
            "--set",
            "max_steps=300",
            "--set",
            "sigma0=0.05",
            "--out",
            str(out),
            "--workers",
            "1",
        ]
    )
    assert code == 0
    assert "mean steps per episode" in capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())
    assert config["experiment"] == {
        "task": "mountain_car",
        "basis": "kernel_clustering",
        "learner": "sarsa_lambda",
        "variant": "rlglue",
        "settings": {"max_steps": 300, "sigma0": 0.05},
        "episodes": 3,
        "runs": 2,
        "seed": 7,
        "label": "",
    }
    assert config["okbc_version"] and config["source_revision"]
    resolved = config["resolved_settings"]  # defaults included
    assert resolved["basis"]["sigma0"] == 0.05 and resolved["basis"]["k_min"] == 0.5
    assert resolved["learner"] == {
        "alpha": 0.05,
        "gamma": 1.0,
        "lam": 0.9,
        "epsilon": 0.0,
        "traces": "accumulating",
        "normalize_alpha": False,  # KernelClustering's preference
        "alpha_bound": False,
        "prior_value": 0.0,
    }
    assert resolved["task"]["max_steps"] == 300 and resolved["task"]["random_start"] is False
    assert resolved["task"]["reward_scale"] == 1.0 and resolved["task"]["reward_shift"] == 0.0
    episodes = rows(out / "episodes.csv")
    assert len(episodes) == 6
    assert list(episodes[0]) == [
        "run",
        "episode",
        "steps",
        "return",
        "mean_abs_td_error",
        "truncated",
        "basis_size",
        "seconds",
    ]
    assert [(r["run"], r["episode"]) for r in episodes] == [
        (str(r), str(e)) for r in range(2) for e in range(3)
    ]
    for r in episodes:
        assert 1 <= int(r["steps"]) <= 300
        assert float(r["return"]) == -int(r["steps"]) + (int(r["steps"]) < 300)
    agent = SarsaLambda.load(out / "runs" / "run-0001.agent.npz")
    assert agent.episodes_done == 3
    assert agent.basis.n_features == int(episodes[-1]["basis_size"])
    assert not list(out.rglob("*.tmp"))


def test_same_experiment_same_numbers_in_a_pool_or_in_process(tmp_path):
    exp = Experiment(
        task="acrobot",
        basis="fourier",
        episodes=3,
        runs=3,
        seed=1,
        settings={"max_steps": 400, "alpha": 0.002},
    )
    serial = run_experiment(exp, tmp_path / "serial", workers=1)
    pooled = run_experiment(exp, tmp_path / "pooled", workers=2)
    for key in ("steps", "return", "basis_size"):
        np.testing.assert_array_equal(serial[key], pooled[key])
    assert not np.array_equal(serial["steps"][0], serial["steps"][1])  # runs differ


def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    args = [
        "run",
        "--task",
        "acrobot",
        "--episodes",
        "8",
        "--runs",
        "4",
        "--seed",
        "3",
        "--workers",
        "1",
        "--set",
        "max_steps=1500",
    ]
    reference = tmp_path / "reference"
    assert (
        subprocess.run([*OKBC, *args, "--out", str(reference)], capture_output=True).returncode == 0
    )

    interrupted = tmp_path / "interrupted"
    proc = subprocess.Popen([*OKBC, *args, "--out", str(interrupted)], stderr=subprocess.DEVNULL)
    first = interrupted / "runs" / "run-0000.sha256"  # a run is finished once sealed
    deadline = time.monotonic() + 120
    while not first.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = sorted(p.name for p in (interrupted / "runs").glob("run-*.sha256"))
    assert finished and len(finished) < 4, finished  # killed mid-way, some runs lost
    assert not (interrupted / "episodes.csv").exists()

    resumed = subprocess.run(
        [*OKBC, *args, "--out", str(interrupted)], capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"runs {len(finished)}/4" in resumed.stderr  # the finished runs were not redone
    assert without_seconds(interrupted / "episodes.csv") == without_seconds(
        reference / "episodes.csv"
    )
    assert not list(interrupted.rglob("*.tmp"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "lunar_lander"], "invalid choice: 'lunar_lander'"),
        (["--task", "acrobot", "--basis", "tiles"], "invalid choice: 'tiles'"),
        (["--task", "acrobot", "--set", "alhpa=0.1"], "unknown setting 'alhpa'"),
        (["--task", "acrobot", "--set", "alpha=fast"], "alpha must be a number, got 'fast'"),
        (["--task", "acrobot", "--set", "k_min=2"], r"k_min must be in \(0, 1\], got 2"),
        (["--task", "acrobot", "--set", "max_steps=0"], "max_steps must be a positive int"),
        (["--task", "acrobot", "--episodes", "0"], "episodes must be an int >= 1 and <= 100,000"),
        (["--task", "acrobot", "--set", "sigma0"], "--set takes name=value"),
        (
            ["--task", "cartpole", "--variant", "gymnasium", "--set", "state_bounds=[[0,1]]"],
            "state_bounds has 1 pairs but observations have 4",
        ),
    ],
)
def test_bad_configs_are_refused_before_any_work(tmp_path, args, message, capsys):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exit_info:
        main(["run", *args, "--out", str(out)])
    assert exit_info.value.code == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_toml_config_and_flags_override_it(tmp_path):
    config = tmp_path / "exp.toml"
    config.write_text(
        'task = "mountain_car"\nbasis = "fourier"\nepisodes = 2\nruns = 1\n'
        "[settings]\nalpha = 0.02\nmax_steps = 200\n"
    )
    out = tmp_path / "out"
    assert (
        main(
            [
                "run",
                "--config",
                str(config),
                "--set",
                "alpha=0.005",
                "--out",
                str(out),
                "--workers",
                "1",
            ]
        )
        == 0
    )
    stored = json.loads((out / "config.json").read_text())["experiment"]
    assert stored["basis"] == "fourier" and stored["settings"] == {"alpha": 0.005, "max_steps": 200}
    (tmp_path / "bad.toml").write_text('task = "acrobot"\nepsiodes = 3\n')
    with pytest.raises(SystemExit):
        main(["run", "--config", str(tmp_path / "bad.toml")])


def test_a_folder_holding_another_experiment_is_refused(tmp_path):
    exp = Experiment(
        task="mountain_car", basis="fourier", episodes=1, runs=1, settings={"max_steps": 50}
    )
    run_experiment(exp, tmp_path, workers=1)
    other = Experiment(
        task="mountain_car", basis="fourier", episodes=2, runs=1, settings={"max_steps": 50}
    )
    with pytest.raises(ValueError, match=r"holds a different experiment .*episodes"):
        run_experiment(other, tmp_path, workers=1)


def test_plot_writes_png_and_svg_without_a_display(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MPLBACKEND")}
    folders = []
    for basis in ("kernel_clustering", "fourier"):
        folder = tmp_path / basis
        subprocess.run(
            [
                *OKBC,
                "run",
                "--task",
                "mountain_car",
                "--basis",
                basis,
                "--episodes",
                "3",
                "--runs",
                "2",
                "--set",
                "max_steps=500",
                "--out",
                str(folder),
                "--workers",
                "1",
            ],
            check=True,
            capture_output=True,
            env=env,
        )
        folders.append(str(folder))
    figs = tmp_path / "figs"
    done = subprocess.run(
        [*OKBC, "plot", *folders, "--out", str(figs), "--smooth", "2"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    for name in ("learning_curves", "basis_size", "clusters-kernel_clustering"):
        for suffix in ("png", "svg"):
            path = figs / f"{name}.{suffix}"
            assert path.stat().st_size > 5_000, path
    assert (figs / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_saved_figure_is_the_same_bytes_every_time(tmp_path):
    from matplotlib.figure import Figure

    from okbc import figures

    def draw(base):
        fig = Figure()
        ax = fig.subplots()
        ax.fill_between([0, 1, 2], [0, 1, 0], [1, 2, 1], alpha=0.2)
        ax.plot([0, 1, 2], [1, 0, 1], label="a line")
        ax.legend()
        return figures.save(fig, base)

    first, again = draw(tmp_path / "first"), draw(tmp_path / "again")
    assert [p.suffix for p in first] == [".png", ".svg"]
    for a, b in zip(first, again, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.suffix
    assert b"<dc:date>" not in first[1].read_bytes()


def test_a_method_has_one_colour_in_every_panel(tmp_path):
    from matplotlib.colors import to_hex

    from okbc import figures
    from okbc.experiments.results import Results

    def result(task, basis):
        exp = Experiment.from_dict(
            {"task": task, "basis": basis, "learner": "sarsa_lambda", "episodes": 3}
        )
        return Results(exp, {"steps": np.full((2, 3), 100.0)}, tmp_path, {})

    fig = figures._curve_panels(
        [
            result("mountain_car", "fourier"),
            result("mountain_car", "tile_coding"),
            result("acrobot", "tile_coding"),  # first in its panel: the cycle would give it C0
            result("acrobot", "fourier"),
        ],
        "steps", "steps", 1, True, "t",
    )  # fmt: skip
    colours = [
        {line.get_label(): to_hex(line.get_color()) for line in ax.get_lines()} for ax in fig.axes
    ]
    assert colours[0] == colours[1] and len(set(colours[0].values())) == 2


def test_info_lists_tasks_bases_and_settings(capsys):
    assert main(["info"]) == 0
    text = capsys.readouterr().out
    for needle in (
        "mountain_car",
        "okbc/Acrobot-RLGlue-v0",
        "k_min = 0.5",
        "sigma0 = 0.03",
        "order = 3",
        "lam = 0.9",
        "reward = None",
    ):
        assert needle in text


def test_reproduce_report_on_a_short_run(tmp_path):
    """The report's machinery on a short version of the paper's experiment: every table row and
    claim line in REPORT.md, and REPORT.json with the fields it promises."""
    tasks = (
        rep.Task("mountain_car", "mountain_car", 4, {"max_steps": 400}, "Mountain Car"),
        rep.Task("acrobot", "acrobot", 3, {"max_steps": 400}, "Acrobot"),
    )
    jobs = rep.paper_jobs(tmp_path, tasks, runs=3)
    kept: list[int] = []
    results = dict(zip(jobs, rep._run(jobs, 2, sys.stderr, "short", kept), strict=True))
    assert kept == [0]
    rep._run(jobs, 2, sys.stderr, "short", kept)
    assert kept == [0, 18]  # the second invocation kept all 6 x 3 runs
    assert {m for _, m in results} == {"kernel_clustering", "fourier_2009", "fourier_norm"}
    unscaled = results["acrobot", "fourier_2009"].meta["resolved_settings"]
    assert unscaled["basis"]["step_scaling"] == "none" and unscaled["learner"]["epsilon"] == 0.01
    report = rep.write_report(tmp_path / "report", results, {}, {}, 1.0, full=False, kept=18)
    assert "it kept 18 runs that an earlier, interrupted one had finished" in report.read_text()
    report = rep.write_report(tmp_path / "report", results, {}, {}, 1.0, full=False)
    text = report.read_text()
    assert "interrupted" not in text  # said only when it happened
    assert "**Claim 1**" in text and "**Claim 2**" in text and "diverged 0/3" in text
    data = json.loads((tmp_path / "report" / "REPORT.json").read_text())
    rows, claims = data["paper"]["rows"], data["paper"]["claims"]
    assert len(rows) == 6 and len(claims) == 2 * 2 + 2 * 2  # 2 claims x 2 tasks x 2 baselines
    row_fields = {"task", "method", "settings", "n_runs", "n_diverged", "mean_all", "ci_all",
                  "mean_last10", "ci_last10"}  # fmt: skip
    claim_fields = {"claim", "task", "metric", "difference", "ci", "p_value", "test", "verdict"}
    for row in rows:
        assert row_fields <= set(row)
        assert set(row["settings"]) == {"task", "basis", "learner"}
        low, high = row["ci_all"]
        assert low <= row["mean_all"] <= high and row["n_runs"] == 3
    for claim in claims:
        assert claim_fields <= set(claim)
        assert claim["verdict"] in ("supported", "contradicted", "not shown")
        assert "permutation" in claim["test"] and 0.0 <= claim["p_value"] <= 1.0
        assert claim["ci"][0] <= claim["difference"] <= claim["ci"][1]
        assert claim["verdict"] in text


def test_tuning_picks_by_the_conservative_bound_with_an_equal_budget(tmp_path):
    task = rep.Task("mountain_car", "mountain_car", 3, {"max_steps": 300}, "Mountain Car")
    jobs = rep.tuning_jobs(tmp_path, (task,), runs=2)
    per_method = {}
    for _, key, setting, _ in jobs:
        if setting == "alpha":
            per_method[key] = per_method.get(key, 0) + 1
    assert set(per_method) == {m.key for m in rep.METHODS}
    assert len(set(per_method.values())) == 1  # the same number of settings for every method
    steady = np.full((4, 3), 100.0)
    shaky = np.repeat([[10.0], [60.0], [100.0], [130.0]], 3, axis=1)  # mean 75, but wide
    fake = {}
    for key in per_method:
        grid = rep.TUNING_GRIDS[key]
        fake[task.key, key, "alpha", grid[0]] = fake_results(shaky)
        fake[task.key, key, "alpha", grid[1]] = fake_results(steady)
    best = rep.best_settings(task, fake)
    assert all(best[key] == {"alpha": rep.TUNING_GRIDS[key][1]} for key in per_method)


def fake_results(steps):
    exp = Experiment(task="mountain_car", basis="fourier", settings={"max_steps": 300})
    records = {"steps": steps, "basis_size": np.ones_like(steps)}
    return Results(exp, records, Path("."), {})


@pytest.mark.slow
def test_make_reproduce_default_end_to_end(tmp_path):
    done = subprocess.run(
        [*OKBC, "reproduce", "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "REPORT.md").read_text()
    assert "**Claim 1**" in report and "**Claim 2**" in report
    assert (tmp_path / "figures" / "figure1.png").exists()
    assert load_results(tmp_path / "paper" / "acrobot" / "fourier_2009").steps.shape == (10, 150)


def test_a_diverging_run_is_recorded_not_fatal(tmp_path):
    exp = Experiment(
        task="acrobot",
        basis="fourier",
        episodes=6,
        runs=2,
        seed=0,
        settings={"alpha": 50.0, "max_steps": 300},
    )
    records = run_experiment(exp, tmp_path, workers=1)
    assert np.isnan(records["steps"]).all(axis=1).all()  # diverged in episode 0: nothing played
    result = load_results(tmp_path)
    assert result.diverged_runs == 2
    text = (tmp_path / "runs" / "run-0000.csv").read_text()
    assert text.splitlines()[1].split(",")[2] == "nan"


@pytest.mark.parametrize("label", ["/abs/path", "../../escape", "a/b", "..", 5])
def test_a_label_is_a_name_not_a_path(label):
    with pytest.raises((ValueError, TypeError), match="label must be"):
        Experiment(task="mountain_car", basis="fourier", label=label)


def test_bad_workers_are_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--task", "mountain_car", "--basis", "fourier", "--workers", "-1",
              "--out", str(out)])  # fmt: skip
    assert exit_info.value.code == 2
    assert "workers must be an int >= 1" in capsys.readouterr().err
    assert not out.exists()


def test_results_honour_the_umask_and_only_okbcs_temporaries_are_cleared(tmp_path):
    exp = Experiment(task="mountain_car", basis="fourier", episodes=1, runs=1,
                     settings={"max_steps": 50})  # fmt: skip
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    (out / ".my-notes.tmp").write_text("mine")
    (out / "runs" / ".okbc-run-0000.csv.abc.tmp").write_text("a crash's leftover")
    previous = os.umask(0o022)
    try:
        run_experiment(exp, out, workers=1)
    finally:
        os.umask(previous)
    assert (out / ".my-notes.tmp").read_text() == "mine"
    assert not list((out / "runs").glob(".okbc-*.tmp"))
    for path in (out / "config.json", out / "runs" / "run-0000.csv", out / "episodes.csv"):
        assert path.stat().st_mode & 0o777 == 0o644, path


def test_plot_refuses_a_bad_smoothing_window_and_accepts_a_long_one(tmp_path, capsys):
    exp = Experiment(task="mountain_car", basis="fourier", episodes=3, runs=2,
                     settings={"max_steps": 50})  # fmt: skip
    run_experiment(exp, tmp_path / "out", workers=1)
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", str(tmp_path / "out"), "--smooth", "-5"])
    assert exit_info.value.code == 2 and "--smooth must be an int >= 1" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "out"), "--smooth", "1000"]) == 0


def test_okbc_run_says_how_many_runs_diverged_and_plots_them(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["run", "--task", "acrobot", "--basis", "fourier", "--set", "alpha=50.0", "--set",
            "max_steps=300", "--episodes", "3", "--runs", "2", "--workers", "1"]  # fmt: skip
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 of 2 runs diverged (counted as failures at 300 steps per episode)" in text
    assert "nan" not in text
    assert main(["plot", str(out), "--out", str(tmp_path / "figures")]) == 0
    assert (tmp_path / "figures" / "learning_curves.png").stat().st_size > 5_000
