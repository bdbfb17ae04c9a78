"""Every benchmark row's steps per second, this tree against an earlier revision, side by side
in one run: speed round three's "warm speed kept" (each row within 5% of the baseline's or
better).

A row is one ranked method on one task, as a results folder's report block ran it (the unit of
run 1 on seed 0 whose label is the method's): its experiment is rerun here for ``--episodes``
episodes in each tree, the first episode (the compile) left out of the time. Each tree runs
every row in one process with its own numba cache; the trees alternate, ``--rounds`` times, and
a row's ratio is the median over rounds of this tree's steps per second over the baseline's
(each pass's figure the fastest of ``--repeats`` runs, which resists interference). A
row the baseline cannot build (a setting or method added since) is reported as such.

    python benchmarks/rows.py results/benchmark-full --baseline f4df204 [--episodes 6]
        [--rounds 2] [--repeats 1] [--tasks mountain_car,acrobot] [--match Fourier]

The baseline is checked out with ``git worktree`` into a temporary folder and imported through
``PYTHONPATH`` by this interpreter (same packages). "Same" says whether both trees' episodes
had the same lengths (learning code changed since the baseline makes some rows differ: their
speeds then compare different work).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _baseline import ROOT, checked_out

REPORT_SEED, RUN = 0, 1
# The settings that make a task of the benchmark (the rest are the method's): a row's name
TASK_SETTINGS = ("reward", "time_limit", "reward_scale", "reward_shift", "random_start")
# Run in each tree: every row's experiment for the given episodes; one JSON line per row.
MEASURE = """
import json, sys
import numpy as np
from okbc.experiments.runner import learn_run
repeats = int(sys.argv[1])
for line in sys.stdin:
    row = json.loads(line)
    fastest = None
    for _ in range(repeats):  # the fastest of the repeats: interference only slows a run down
        try:
            _, records = learn_run(row["experiment"], row["run"])
        except Exception as exc:  # a row this tree cannot build
            fastest = {"row": row["row"], "error": f"{type(exc).__name__}: {exc}"[:200]}
            break
        steps, seconds = records["steps"][1:], records["seconds"][1:]
        timed = {"row": row["row"], "steps": float(np.nansum(steps)),
                 "seconds": float(np.nansum(seconds)), "lengths": records["steps"].tolist()}
        if fastest is None or timed["seconds"] < fastest["seconds"]:
            fastest = timed
    print(json.dumps(fastest), flush=True)
"""


def report_rows(results: Path, episodes: int, tasks: set[str], match: str = "") -> list[dict]:
    """One row per (task, ranked method): its report-block experiment, shortened."""
    rows = {}
    for path in sorted((results / "units").glob("*.json")):
        sealed = json.loads(path.read_text())
        experiment = sealed["experiment"]
        label = experiment.get("label") or ""
        if sealed["run"] != RUN or experiment["seed"] != REPORT_SEED:
            continue
        if label.endswith(": defaults") or label.startswith("uniform random"):
            continue  # a defaults row (unranked) or the random policy: not a method's row
        if (tasks and experiment["task"] not in tasks) or match not in label:
            continue
        task = {k: v for k, v in experiment["settings"].items() if k in TASK_SETTINGS}
        key = f"{experiment['task']}/{experiment['variant']} {task or ''}: {label}"
        rows[key] = {"row": key, "run": RUN,
                     "experiment": {**experiment, "episodes": episodes, "runs": RUN}}  # fmt: skip
    return [rows[key] for key in sorted(rows)]


def measure(source: Path, cache: Path, rows: list[dict], repeats: int) -> dict[str, dict]:
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, str(repeats)],
        input="".join(json.dumps(r) + "\n" for r in rows),
        env=env, check=True, capture_output=True, text=True,
    )  # fmt: skip
    measured = (json.loads(line) for line in done.stdout.splitlines() if line.startswith("{"))
    return {m["row"]: m for m in measured}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a benchmark's results folder")
    parser.add_argument("--baseline", required=True, help="a git revision")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="runs per row and pass (fastest)")
    parser.add_argument("--tasks", default="", help="comma-separated (default: every task)")
    parser.add_argument("--match", default="", help="text the rows' method names contain")
    args = parser.parse_args()
    tasks = set(filter(None, args.tasks.split(",")))
    rows = report_rows(args.results, args.episodes, tasks, args.match)
    if not rows:
        parser.error(f"no report-block unit in {args.results / 'units'}")
    with tempfile.TemporaryDirectory() as tmp, checked_out(args.baseline, Path(tmp) / "b") as b:
        trees = {args.baseline: b / "src", "this tree": ROOT / "src"}
        # a first pass compiles every row in each tree's cache, untimed
        rounds = {name: [] for name in trees}
        for round_ in range(args.rounds + 1):
            for i, (name, source) in enumerate(trees.items()):
                got = measure(source, Path(tmp) / f"cache-{i}", rows, args.repeats)
                if round_:
                    rounds[name].append(got)
    old, new = trees
    print(f"{'row':<96}{old:>12}{'this tree':>12}{'ratio':>7}{'steps':>10}  same")
    ratios, missing = {}, []
    for row in (r["row"] for r in rows):
        per_tree = {name: [got[row] for got in rounds[name]] for name in trees}
        if any("error" in m for ms in per_tree.values() for m in ms):
            why = next(m["error"] for ms in per_tree.values() for m in ms if "error" in m)
            missing.append(row)
            print(f"{row[:95]:<96}  not built in both trees: {why[:80]}")
            continue
        rate = {n: statistics.median(m["steps"] / m["seconds"] for m in ms)
                for n, ms in per_tree.items()}  # fmt: skip
        ratio = statistics.median(
            b["steps"] / b["seconds"] / (a["steps"] / a["seconds"])
            for a, b in zip(per_tree[old], per_tree[new], strict=True)
        )
        ratios[row] = ratio
        same = per_tree[old][0]["lengths"] == per_tree[new][0]["lengths"]
        steps = per_tree[new][0]["steps"]
        print(f"{row[:95]:<96}{rate[old]:>12,.0f}{rate[new]:>12,.0f}{ratio:>7.2f}{steps:>10,.0f}"
              f"  {same}")  # fmt: skip
    slower = sorted((r for r in ratios.items() if r[1] < 0.95), key=lambda r: r[1])
    print(f"\n{len(ratios)} rows in both trees ({len(missing)} not): median ratio "
          f"{statistics.median(ratios.values()):.2f}, {len(ratios) - len(slower)} within 5% "
          f"or faster, {len(slower)} slower by more than 5%"
          + "".join(f"\n  {ratio:.2f}  {row}" for row, ratio in slower))  # fmt: skip


if __name__ == "__main__":
    main()
