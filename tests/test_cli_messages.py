"""What the command line says: one line for a folder it cannot read yet, the real window of the
"last episodes" it reports."""

from __future__ import annotations

import io
import signal
import subprocess
import sys

import gymnasium as gym
import pytest

from okbc.cli import main
from okbc.experiments import Experiment, run_experiment
from okbc.experiments.runner import checksum_file


def test_plotting_an_unfinished_folder_is_one_line_saying_how_to_finish_it(tmp_path, capsys):
    out = tmp_path / "exp"
    exp = Experiment(
        task="mountain_car", basis="fourier", episodes=2, runs=2, settings={"max_steps": 100}
    )
    run_experiment(exp, out, workers=1, stream=io.StringIO())
    checksum_file(out, 1).unlink()
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", str(out)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1  # before: a 20-line RuntimeError traceback
    assert "runs [1] have no complete results" in err and f"--out {out}" in err


@pytest.mark.parametrize("episodes", [3, 12])
def test_run_reports_the_window_it_averaged(tmp_path, capsys, episodes):
    args = ["run", "--task", "mountain_car", "--basis", "fourier", "--set", "max_steps=100"]
    main(
        [
            *args,
            "--episodes",
            str(episodes),
            "--runs",
            "1",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "r"),
        ]
    )
    assert f"last {min(episodes, 10)} episodes" in capsys.readouterr().out


def test_legends_show_the_settings_that_differ_from_the_defaults(tmp_path):
    from okbc.experiments.results import Results
    from okbc.figures import method_label

    def label(**settings):
        exp = Experiment(task="acrobot", basis="kernel_clustering", settings=settings)
        return method_label(Results(exp, {}, tmp_path, {}))

    assert label() == "kernel clustering, SARSA(λ)"
    assert label(sigma0=0.05, alpha=0.1) == "kernel clustering, SARSA(λ) (alpha=0.1, sigma0=0.05)"
    assert label(sigma0=0.03) == label()  # the default, given: nothing to tell apart
    fourier = Experiment(task="acrobot", basis="fourier", settings={"order": 2, "alpha": 0.002})
    assert (
        method_label(Results(fourier, {}, tmp_path, {})) == "O(2) Fourier, SARSA(λ) (alpha=0.002)"
    )


MISSING = "Box2D is not installed, run `pip install box2d`"


def _needs_box2d(**kwargs):
    raise gym.error.DependencyNotInstalled(MISSING)


def test_an_env_missing_its_extra_is_one_line_naming_it_and_writes_nothing(tmp_path, capsys):
    # Gymnasium's LunarLander-v3 without Box2D: its registered id passes okbc's checks and
    # gym.make raises Gymnasium's own error (before: a 30-line traceback).
    env_id = "OkbcTest/NeedsBox2D-v0"
    gym.register(id=env_id, entry_point=_needs_box2d)
    try:
        with pytest.raises(SystemExit) as exit_info:
            main(["run", "--env", env_id, "--episodes", "2", "--runs", "1", "--workers", "1",
                  "--out", str(tmp_path / "r")])  # fmt: skip
    finally:
        del gym.registry[env_id]
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == f"okbc: error: DependencyNotInstalled: {MISSING}\n"
    assert not (tmp_path / "r").exists()


def test_a_reader_that_stops_early_gets_no_error():
    """`okbc info | head -1`: the pipe closes before okbc has written everything (here before
    it writes anything: it takes a good part of a second to start)."""
    okbc = subprocess.Popen(
        [sys.executable, "-m", "okbc.cli", "info"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    okbc.stdout.close()
    stderr = okbc.stderr.read().decode()
    assert okbc.wait(timeout=60) == 128 + signal.SIGPIPE
    assert stderr == ""
