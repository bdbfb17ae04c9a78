"""Sweeps: work units, the local and the Dask backend giving the same numbers, interruptions."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from okbc.cli import main
from okbc.experiments.sweep import Sweep, load_sweep, read_unit, run_sweep, unit_csv

distributed = pytest.importorskip("distributed")

BASE = {
    "task": "acrobot",
    "basis": "kernel_clustering",
    "episodes": 4,
    "settings": {"max_steps": 600},
}
SWEEP_TOML = """
seeds = 2
[base]
task = "acrobot"
basis = "kernel_clustering"
episodes = 4
[base.settings]
max_steps = 600
[grid]
sigma0 = [0.04, 0.06]
eta = [0.05, 0.1]
"""


def small_sweep() -> Sweep:
    return Sweep(base=BASE, grid={"sigma0": [0.04, 0.06], "eta": [0.05, 0.1]}, seeds=2)


def unit_results(folder: Path) -> dict[str, list[tuple]]:
    """Every unit's records without the timing column, by unit id."""
    return {
        path.stem: [
            tuple(v for k, v in row.items() if k != "seconds")
            for row in csv.DictReader(path.read_text().splitlines())
        ]
        for path in sorted((folder / "units").glob("*.csv"))
    }


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("local")
    run_sweep(small_sweep(), out, workers=1)
    return unit_results(out)


@pytest.fixture()
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=50
    ) as cluster:
        yield cluster


def test_units_have_stable_content_ids():
    first, second = small_sweep().units(), small_sweep().units()
    assert len(first) == 8
    assert [u.id for u in first] == [u.id for u in second]
    assert len({u.id for u in first}) == 8
    assert small_sweep().swept == ["sigma0", "eta"]


def test_local_sweep_writes_units_and_summary(tmp_path, local_reference):
    run_sweep(small_sweep(), tmp_path, workers=2)
    assert unit_results(tmp_path) == local_reference
    summary = list(csv.DictReader((tmp_path / "summary.csv").read_text().splitlines()))
    assert len(summary) == 8
    assert set(summary[0]) == {
        "unit",
        "sigma0",
        "eta",
        "run",
        "mean_steps",
        "final_steps",
        "diverged",
        "basis_size",
    }


def test_dask_backend_equals_local_backend(tmp_path, cluster, local_reference):
    run_sweep(small_sweep(), tmp_path, scheduler=cluster.scheduler_address)
    assert unit_results(tmp_path) == local_reference


def test_killed_worker_loses_nothing(tmp_path, cluster, local_reference):
    errors = []
    thread = threading.Thread(
        target=lambda: _run_catching(errors, small_sweep(), tmp_path, cluster.scheduler_address)
    )
    with distributed.Client(cluster.scheduler_address) as client:
        thread.start()
        busy = {}
        while not busy and thread.is_alive():  # a worker that is computing a unit right now
            busy = {w: keys for w, keys in client.processing().items() if keys}
            time.sleep(0.01)
        address, keys = next(iter(busy.items()))
        pid = client.run(os.getpid, workers=[address])[address]
        os.kill(pid, signal.SIGKILL)  # mid-unit: the unit is rescheduled on the other worker
    thread.join(timeout=300)
    assert not errors, errors
    assert all(key.startswith("okbc-") for key in keys)
    assert unit_results(tmp_path) == local_reference


def _run_catching(errors, sweep, out, scheduler):
    try:
        run_sweep(sweep, out, scheduler=scheduler)
    except Exception as exc:  # reported by the test
        errors.append(exc)


def test_killed_client_resumes_without_redoing_finished_units(tmp_path, cluster, local_reference):
    config = tmp_path / "sweep.toml"
    config.write_text(SWEEP_TOML)
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "okbc.cli",
        "sweep",
        str(config),
        "--out",
        str(out),
        "--scheduler",
        cluster.scheduler_address,
    ]
    proc = subprocess.Popen(command, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 180
    units = load_sweep(config).units()

    def sealed():  # finished units: the seal is written after the records
        return [u for u in units if read_unit(out, u) is not None]

    while len(sealed()) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {unit_csv(out, u).name: unit_csv(out, u).stat().st_mtime_ns for u in sealed()}
    assert 2 <= len(before) < 8, before

    resumed = subprocess.run(command, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert all(
        out.joinpath("units", name).stat().st_mtime_ns == mtime for name, mtime in before.items()
    )  # nothing finished was redone
    assert unit_results(out) == local_reference


def test_sweep_from_toml_equals_the_same_sweep_in_python(tmp_path):
    config = tmp_path / "s.toml"
    config.write_text(SWEEP_TOML)
    assert [u.id for u in load_sweep(config).units()] == [u.id for u in small_sweep().units()]


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        (dict(base=BASE), "the sweep is empty"),
        (dict(base=BASE, grid={"sigma0": []}), "grid setting 'sigma0' needs a non-empty list"),
        (dict(base=BASE, grid={"sigmaO": [0.1]}), "unknown setting 'sigmaO'"),
        (dict(base=BASE, grid={"k_min": [1.5]}), r"k_min must be in \(0, 1\]"),
        (
            dict(base=BASE, grid={"eta": [0.1]}, points=[{"eta": 0.1}]),
            "the sweep lists the same setting twice",
        ),
        (dict(base={**BASE, "runs": 3}, grid={"eta": [0.1]}), "takes no 'runs'"),
        (dict(base=BASE, grid={"k_min": [1, 1.0]}), "the same setting twice"),
        (dict(base=BASE, grid={"eta": [0.1]}, points=[{}]), r"every \[\[points\]\] entry"),
        (dict(base=BASE, grid={"eta": [0.1]}, seeds=0), "seeds must be an int >= 1"),
        (dict(grid={"eta": [0.1]}), r"needs a \[base\] experiment"),
    ],
)
def test_bad_sweeps_are_refused(sweep, message):
    with pytest.raises(ValueError, match=message):
        Sweep.from_dict(sweep)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("seeds = 2\nbase = 5\n[grid]\neta = [0.1]\n", "base must be a"),
        ('seeds = 2\ngrid = 5\n[base]\ntask = "acrobot"\n', "grid must be a"),
        ('[base]\ntask = "acrobot"\n[points]\neta = 0.1\n', "points must be a list"),
        ('[base]\ntask = "acrobot"\nsettings = 5\n[grid]\neta = [0.1]\n', "settings must be"),
        ('[base]\ntask = "acrobot"\n[grid]\neta = [0.1]\n', "an experiment needs a basis"),
        (
            '[base]\ntask = "acrobot"\nbasis = "fourier"\n[grid]\nalpha = [1979-05-27]\n',
            "not JSON serializable",
        ),
    ],
)
def test_malformed_sweep_files_are_refused_with_rc_2(tmp_path, capsys, text, message):
    config = tmp_path / "bad.toml"
    config.write_text(text)
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", str(config), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_cli_refuses_a_bad_sweep_file_before_any_work(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text(SWEEP_TOML.replace("eta = [0.05, 0.1]", "eta = [0.05, 0.05]"))
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", str(config), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "the sweep lists the same setting twice" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_missing_dask_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"pip install 'okbc\[dask\]'"):
        run_sweep(small_sweep(), tmp_path / "out", scheduler="tcp://127.0.0.1:1")
    assert not (tmp_path / "out").exists()


def test_diverging_units_are_kept_as_results(tmp_path):
    sweep = Sweep(
        base={"task": "acrobot", "basis": "fourier", "episodes": 3, "settings": {"max_steps": 300}},
        grid={"alpha": [0.001, 50.0]},
        seeds=1,
    )
    summary = list(csv.DictReader(run_sweep(sweep, tmp_path, workers=1).read_text().splitlines()))
    by_alpha = {row["alpha"]: row for row in summary}
    diverged, learned = by_alpha["50.0"], by_alpha["0.001"]
    assert diverged["diverged"] == "True" and learned["diverged"] == "False"
    assert float(diverged["mean_steps"]) == 300.0  # a failure at the step cap, not left out
    assert diverged["basis_size"] == "nan"
    assert 0 < float(learned["mean_steps"]) <= 300


def test_a_lost_scheduler_is_a_clear_error_and_finished_units_are_kept(tmp_path):
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=50
    )
    errors = []
    thread = threading.Thread(
        target=lambda: _run_catching(errors, small_sweep(), tmp_path, cluster.scheduler_address)
    )
    thread.start()
    while len(list((tmp_path / "units").glob("*.csv"))) < 1 and thread.is_alive():
        time.sleep(0.05)
    cluster.close()  # the scheduler goes away mid-sweep
    thread.join(timeout=120)
    assert not thread.is_alive()
    assert len(errors) == 1 and isinstance(errors[0], ConnectionError), errors
    assert "lost the Dask scheduler" in str(errors[0])
    assert "run the sweep again" in str(errors[0])
    assert list((tmp_path / "units").glob("*.csv"))  # what finished is still there


def test_an_experiment_given_more_runs_keeps_the_units_it_had():
    from dataclasses import replace

    from okbc.experiments.config import Experiment
    from okbc.experiments.sweep import Unit

    fewer = Experiment(task="mountain_car", basis="fourier", runs=20, episodes=5)
    more = replace(fewer, runs=50)
    assert [Unit(fewer, r).id for r in range(20)] == [Unit(more, r).id for r in range(20)]
    assert [fewer.run_seed(r) for r in range(20)] == [more.run_seed(r) for r in range(20)]
    assert Unit(fewer, 0).id != Unit(replace(fewer, episodes=6), 0).id
