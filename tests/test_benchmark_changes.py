"""The report names what changed since the BENCHMARK.json it replaces, and reads that file as
any file okbc reads: a crafted or truncated one is named, never fatal."""

from __future__ import annotations

import json

from okbc.experiments.benchmark.changes import changes_section
from okbc.experiments.benchmark.protocol import FULL, Suite

SUITE = Suite(FULL)
TITLE = {m.key: m.title for m in SUITE.methods}


def old_row(method, rank, mean, ci, tied):
    return {"task": "mountain_car", "method": method, "rank": rank, "auc_mean": mean,
            "auc_ci": ci, "tied_with_best": tied}  # fmt: skip


def new_row(method, mean, tied):
    return {"method": method, "auc_mean": mean, "tied_with_best": tied}


def previous(tmp_path, rows, aggregate=None):
    path = tmp_path / "BENCHMARK.json"
    data = {"source_revision": "abc123", "rows": rows}
    if aggregate is not None:
        data["aggregate"] = aggregate
    path.write_text(json.dumps(data))
    return path


def test_the_best_the_tie_new_rows_and_moved_means_are_named(tmp_path):
    path = previous(tmp_path, [
        old_row("fourier_sarsa", 1, 140.0, [138.0, 142.0], True),
        old_row("kc_sarsa", 2, 141.0, [139.0, 143.0], True),
        old_row("tile_sarsa", 3, 150.0, [148.0, 152.0], False),
    ], aggregate={"fourier_sarsa": {"iqm": 0.97}, "kc_sarsa": {"iqm": 0.90}})  # fmt: skip
    rows = {"mountain_car": [
        new_row("kc_sarsa", 139.5, True),  # within its interval: not listed as moved
        new_row("tile_sarsa", 141.0, True),  # moved from 150 [148, 152] and joined the tie
        new_row("fourier_sarsa", 147.0, False),  # moved and left the tie
        new_row("make_agent", 160.0, False),
    ]}  # fmt: skip
    text = "\n".join(changes_section(SUITE, path, rows, {"kc_sarsa": 0.95, "make_agent": 0.5}))
    assert "revision `abc123`" in text
    assert f"best {TITLE['fourier_sarsa']} → {TITLE['kc_sarsa']}." in text
    assert f"newly: {TITLE['tile_sarsa']}; no longer: {TITLE['fourier_sarsa']}." in text
    assert f"new rows: {TITLE['make_agent']}." in text
    assert (
        f"moved beyond their previous interval: {TITLE['tile_sarsa']} 150.0 → 141.0; "
        f"{TITLE['fourier_sarsa']} 140.0 → 147.0." in text
    )
    assert f"first {TITLE['fourier_sarsa']} (0.97) → {TITLE['kc_sarsa']} (0.95)" in text


def test_no_previous_report_no_section(tmp_path):
    assert changes_section(SUITE, tmp_path / "BENCHMARK.json", {"mountain_car": []}, None) == []


def test_a_crafted_or_truncated_previous_report_is_named_not_fatal(tmp_path):
    rows = {"mountain_car": [new_row("kc_sarsa", 139.5, True)]}
    crafted = previous(tmp_path, [old_row("kc_sarsa", "1", 141.0, [139.0, 143.0], True)])
    text = "\n".join(changes_section(SUITE, crafted, rows, None))
    assert "Not compared:" in text and "row 0" in text and "rank (an integer)" in text
    crafted.write_text('{"rows": [')
    assert "Not compared:" in "\n".join(changes_section(SUITE, crafted, rows, None))
    boolean = previous(tmp_path, [old_row("kc_sarsa", True, 141.0, [139.0, 143.0], True)])
    assert "rank (an integer)" in "\n".join(changes_section(SUITE, boolean, rows, None))
    nan = previous(tmp_path, [old_row("kc_sarsa", 1, float("nan"), [139.0, 143.0], True)])
    assert "Not compared:" in "\n".join(changes_section(SUITE, nan, rows, None))
