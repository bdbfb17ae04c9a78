"""Whether this tree learns the same numbers as a results folder's finished units: reruns a
sample of them here and compares each unit's records with the stored ones (every column but
the seconds). A change meant to keep the bits (a faster kernel, a refactoring) is checked
against units made by the code before it, such as the committed benchmark records
(``make unpack`` restores them into ``results/benchmark-full``).

    python benchmarks/same_bits.py results/benchmark-full [--match "true online"]
        [--tasks mountain_car,acrobot] [--units 8] [--seed 0]

The sample is drawn with ``--seed`` from the units whose label contains ``--match`` on the
given tasks; it exits with status 1 if any unit differs.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import random
import sys
from pathlib import Path

from okbc.experiments.sweep import learn_unit


def without_seconds(text: str) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    column = rows[0].index("seconds")
    return [row[:column] + row[column + 1 :] for row in rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a sweep's or benchmark's results folder")
    parser.add_argument("--match", default="", help="text the units' labels contain")
    parser.add_argument("--tasks", default="", help="comma-separated task names (default: all)")
    parser.add_argument("--units", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    tasks = set(filter(None, args.tasks.split(",")))
    candidates = []
    for path in sorted((args.results / "units").glob("*.json")):
        sealed = json.loads(path.read_text())
        experiment = sealed["experiment"]
        label = experiment.get("label") or ""
        if args.match in label and (not tasks or experiment["task"] in tasks):
            candidates.append((path, sealed))
    if not candidates:
        parser.error(f"no unit in {args.results / 'units'} matches {args.match!r} on {tasks}")
    random.Random(args.seed).shuffle(candidates)
    differ = 0
    for path, sealed in candidates[: args.units]:
        experiment = sealed["experiment"]
        stored = path.with_suffix(".csv").read_text()
        same = without_seconds(learn_unit(experiment, sealed["run"])) == without_seconds(stored)
        differ += not same
        print(f"{'same' if same else 'DIFFERENT':>9}  {experiment['task']}: "
              f"{experiment.get('label')}, run {sealed['run']}", flush=True)  # fmt: skip
    checked = min(args.units, len(candidates))
    print(f"{checked - differ} of {checked} units identical ({len(candidates)} matched)")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
