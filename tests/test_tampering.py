"""Result folders edited by hand: runs whose files changed are redone and said so, reading them
back refuses them, config.json must stay what produced the runs, and one folder holds one
kind of thing."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from okbc.experiments import Experiment, load_results, run_experiment
from okbc.experiments.runner import agent_file, checksum_file, run_csv
from okbc.experiments.sweep import Sweep, read_unit, run_sweep, unit_csv, unit_json

EXP = Experiment(
    task="mountain_car",
    basis="fourier",
    episodes=3,
    runs=2,
    seed=4,
    settings={"max_steps": 400, "alpha": 0.01},
)


@pytest.fixture
def done(tmp_path):
    out = tmp_path / "exp"
    records = run_experiment(EXP, out, workers=1, stream=None)
    return out, records


def edit_first_steps(path, value: str) -> None:
    lines = path.read_text().splitlines()
    cells = lines[1].split(",")
    cells[2] = value  # run, episode, steps, ...
    lines[1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("damage", ["edit", "nan", "truncate_agent", "delete_agent", "seal"])
def test_a_run_whose_files_changed_is_redone_and_said(done, damage):
    out, records = done
    if damage == "edit":
        edit_first_steps(run_csv(out, 0), "1")
    elif damage == "nan":
        edit_first_steps(run_csv(out, 0), "nan")
    elif damage == "truncate_agent":
        data = agent_file(out, 0).read_bytes()
        agent_file(out, 0).write_bytes(data[: len(data) // 2])
    elif damage == "delete_agent":
        agent_file(out, 0).unlink()
    else:
        checksum_file(out, 0).write_text("{}")
    with pytest.raises(RuntimeError, match=r"runs \[0\].*checksums"):
        load_results(out)
    stream = io.StringIO()
    again = run_experiment(EXP, out, workers=1, stream=stream)
    said = stream.getvalue()
    why = (
        "seal file is not a seal okbc writes"
        if damage == "seal"
        else "files are unfinished or do not match their checksums"
    )
    assert f"run 0's {why}" in said
    assert "run 1's" not in said
    for key in ("steps", "return"):
        np.testing.assert_array_equal(again[key], records[key])  # redone to the same numbers
    load_results(out)  # sealed again


def test_an_intact_folder_is_resumed_without_rerunning(done):
    out, _ = done
    stamp = run_csv(out, 1).stat().st_mtime_ns
    stream = io.StringIO()
    run_experiment(EXP, out, workers=1, stream=stream)
    assert run_csv(out, 1).stat().st_mtime_ns == stamp
    assert "checksums" not in stream.getvalue()


@pytest.mark.parametrize("field", ["source_revision", "okbc_version"])
def test_an_edited_record_of_what_produced_the_runs_is_refused(done, field):
    out, _ = done
    config = json.loads((out / "config.json").read_text())
    config[field] = "something else"
    (out / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"config.json was edited after run 0 was written"):
        run_experiment(EXP, out, workers=1)
    with pytest.raises(ValueError, match=r"config.json was edited"):
        load_results(out)


@pytest.mark.parametrize("field", ["resolved_settings", "code"])
def test_runs_made_by_other_code_or_defaults_are_all_redone_and_said(done, field):
    out, records = done
    config = json.loads((out / "config.json").read_text())
    if field == "code":
        config["code"] = "0" * 16  # another version of okbc's learning code
    else:
        config["resolved_settings"]["learner"]["lam"] = 0.5  # other defaults
    (out / "config.json").write_text(json.dumps(config))
    stream = io.StringIO()
    again = run_experiment(EXP, out, workers=1, stream=stream)
    assert f"config.json's {field} differ); running them all again" in stream.getvalue()
    np.testing.assert_array_equal(again["steps"], records["steps"])
    assert json.loads((out / "config.json").read_text()) != config  # rewritten by this code
    stamp = run_csv(out, 0).stat().st_mtime_ns
    run_experiment(EXP, out, workers=1, stream=io.StringIO())
    assert run_csv(out, 0).stat().st_mtime_ns == stamp  # and resumed as its own since


@pytest.mark.parametrize("text", ['{"experiment": 5}', "[1, 2]", '"x"', "{}", "\x00\xff"])
def test_a_config_json_that_is_not_one_is_refused(tmp_path, text):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "config.json").write_text(text)
    with pytest.raises(ValueError, match="is not an okbc experiment file"):
        run_experiment(EXP, out, workers=1)


SWEEP = Sweep(
    base={"task": "mountain_car", "basis": "fourier", "episodes": 2, "settings": {"max_steps": 50}},
    grid={"alpha": [0.01]},
    seeds=1,
)


def test_an_experiment_folder_and_a_sweep_folder_do_not_cross(tmp_path):
    run_experiment(EXP, tmp_path / "exp", workers=1)
    with pytest.raises(
        ValueError, match=r"holds config.json \(experiment results\), so it cannot hold sweep"
    ):
        run_sweep(SWEEP, tmp_path / "exp", workers=1)
    run_sweep(SWEEP, tmp_path / "sweep", workers=1)
    with pytest.raises(
        ValueError, match=r"holds sweep.json \(sweep results\), so it cannot hold experiment"
    ):
        run_experiment(EXP, tmp_path / "sweep", workers=1)
    assert not (tmp_path / "sweep" / "config.json").exists()


@pytest.mark.parametrize("damage", ["edit", "delete_seal", "old_seal"])
def test_a_sweep_unit_whose_files_changed_is_redone_and_said(tmp_path, damage):
    out = tmp_path / "sweep"
    run_sweep(SWEEP, out, workers=1, stream=io.StringIO())
    (unit,) = SWEEP.units()
    before = unit_csv(out, unit).read_text()
    if damage == "edit":
        edit_first_steps(unit_csv(out, unit), "1")
    elif damage == "delete_seal":
        unit_json(out, unit).unlink()
    else:  # a seal without the digest, as okbc wrote before sealing
        unit_json(out, unit).write_text(json.dumps(unit.content))
    assert read_unit(out, unit) is None
    stream = io.StringIO()
    run_sweep(SWEEP, out, workers=1, stream=stream)
    assert "1 units have files that are unfinished or do not match" in stream.getvalue()

    def timeless(text):  # every column but the last, "seconds"
        return [line.rsplit(",", 1)[0] for line in text.splitlines()]

    assert timeless(unit_csv(out, unit).read_text()) == timeless(before)
    assert read_unit(out, unit) is not None
