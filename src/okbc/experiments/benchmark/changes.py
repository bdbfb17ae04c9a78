"""What changed since the previous report: the BENCHMARK.json a new report replaces, compared
with the new one's rows and aggregate, so that an edition names the findings it moved.

The previous file is read as any file okbc reads (it may be edited, truncated or crafted):
each field used is checked, and a file that does not hold them is named in the section, never
fatal to the report it would have been compared with.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from okbc._io import read_json
from okbc.experiments.benchmark.protocol import Suite

PREVIOUS = "BENCHMARK.json"


class PreviousReportError(ValueError):
    """The previous BENCHMARK.json holds no comparable rows."""


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def read_previous(path: Path) -> dict[str, Any]:
    """The fields of a previous BENCHMARK.json this comparison uses: its revision, per (task,
    method) the rank, mean AUC with its interval and whether it tied the best, and each
    method's aggregate IQM (absent in the first edition)."""
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise PreviousReportError(f"{path}: no list of rows")
    rows = {}
    for i, r in enumerate(data["rows"]):
        ok = (
            isinstance(r, dict)
            and isinstance(r.get("task"), str)
            and isinstance(r.get("method"), str)
            and isinstance(r.get("rank"), int)
            and not isinstance(r["rank"], bool)
            and _number(r.get("auc_mean"))
            and isinstance(r.get("auc_ci"), list)
            and len(r["auc_ci"]) == 2
            and all(_number(v) for v in r["auc_ci"])
            and isinstance(r.get("tied_with_best"), bool)
        )
        if not ok:
            raise PreviousReportError(
                f"{path}: row {i} is {r!r:.120}; expected task and method (text), rank (an "
                "integer), auc_mean and auc_ci (finite numbers) and tied_with_best (true/false)"
            )
        rows[r["task"], r["method"]] = r
    aggregate = data.get("aggregate")
    entries = aggregate.items() if isinstance(aggregate, dict) else []
    iqm = {m: v["iqm"] for m, v in entries if isinstance(v, dict) and _number(v.get("iqm"))}
    revision = data.get("source_revision")
    revision = revision if isinstance(revision, str) else "unknown"
    return {"revision": revision, "rows": rows, "iqm": iqm}


def _names(suite: Suite, keys) -> str:
    """Methods' titles (a method no longer in the suite by its key); titles hold commas."""
    known = {m.key for m in suite.methods}
    return "; ".join(suite.method(k).title if k in known else k for k in keys) or "none"


def changes_section(
    suite: Suite, previous_path: Path, rows_by_task: dict[str, list[dict]], iqm: dict | None
) -> list[str]:
    """The report's "since the previous report" section: per task, the best method and the
    methods tied with it before and now, and every shared row whose mean moved outside its
    previous 95% interval; across tasks, the first by IQM. ``iqm``: this report's aggregate
    IQM per method (None: no aggregate)."""
    if not previous_path.exists():
        return []
    try:
        before = read_previous(previous_path)
    except (OSError, ValueError) as exc:
        return ["## Since the previous report\n", f"Not compared: {exc}\n"]
    lines = [
        "## Since the previous report\n",
        f"Against the `BENCHMARK.json` this report replaced (revision `{before['revision']}`): "
        "per task, the best method (report block) and the methods not shown worse than it, "
        "and every method in both whose mean now lies outside its previous 95% interval.\n",
    ]
    for task in suite.tasks:
        rows = rows_by_task.get(task.key, [])
        old = {m: r for (t, m), r in before["rows"].items() if t == task.key}
        if not rows or not old:
            continue
        best_now, best_then = rows[0]["method"], min(old.values(), key=lambda r: r["rank"])
        tied_now = {r["method"] for r in rows if r["tied_with_best"]}
        tied_then = {m for m, r in old.items() if r["tied_with_best"]}
        shared = [r for r in rows if r["method"] in old]
        moved = [
            f"{suite.method(r['method']).title} {then['auc_mean']:,.1f} → {r['auc_mean']:,.1f}"
            for r, then in ((r, old[r["method"]]) for r in shared)
            if not then["auc_ci"][0] <= r["auc_mean"] <= then["auc_ci"][1]
        ]
        added = [r["method"] for r in rows if r["method"] not in old]
        lines += [
            f"- **{task.title}**: best {_names(suite, [best_then['method']])} → "
            f"{_names(suite, [best_now])}.",
            f"    - not shown worse than the best, newly: "
            f"{_names(suite, sorted(tied_now - tied_then))}; no longer: "
            f"{_names(suite, sorted(tied_then - tied_now))}.",
            f"    - new rows: {_names(suite, added)}.",
            f"    - moved beyond their previous interval: {'; '.join(moved) or 'none'}.",
        ]
    if iqm and before["iqm"]:
        first_now = max(iqm, key=iqm.get)
        first_then = max(before["iqm"], key=before["iqm"].get)
        lines.append(
            f"- **Across tasks** (IQM of normalised scores, report block): first "
            f"{_names(suite, [first_then])} ({before['iqm'][first_then]:.2f}) → "
            f"{_names(suite, [first_now])} ({iqm[first_now]:.2f}) (scores compare within a "
            "report: the normalisation may differ between editions)."
        )
    return [*lines, ""]
