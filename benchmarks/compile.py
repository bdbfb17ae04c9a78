"""Compile and start-up times of okbc's command line, this tree against an earlier revision,
side by side in one run (each measurement alternates between the two, rounds interleaved).

For each revision, in a new process with numba's disk cache empty, then warm:

1. cold: ``okbc run --task mountain_car --episodes 5 --runs 1`` with an empty cache (the
   interpreter, imports and every compile included): a new user's first command;
2. warm: the same again, everything loaded from the cache;
3. a new task, a new variant and a new learner, each right after, the cache holding what came
   before: what a combination of pieces already compiled costs (a task is called through a
   pointer from this tree's episode, so a new task or variant compiles only its own step);
4. ``okbc --help``.

    python benchmarks/compile.py [--baseline REV] [--rounds N]

The baseline is checked out with ``git worktree`` into a temporary folder and imported through
``PYTHONPATH`` by this tree's interpreter (same packages).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = ["run", "--episodes", "5", "--runs", "1"]
TRUE_ONLINE = "true_online_sarsa_lambda"
STEPS = [  # (label, arguments); each after the previous ones, in one cache
    ("cold: first run", [*RUN, "--task", "mountain_car"]),
    ("warm: the same", [*RUN, "--task", "mountain_car"]),
    ("new task (acrobot)", [*RUN, "--task", "acrobot"]),
    ("new variant (gymnasium)", [*RUN, "--task", "mountain_car", "--variant", "gymnasium"]),
    ("new learner (true online)", [*RUN, "--task", "mountain_car", "--learner", TRUE_ONLINE]),
    ("okbc --help", ["--help"]),
]


def timed_command(source: Path, cache: Path, out: Path, arguments: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    command = [sys.executable, "-c", "from okbc.cli import main; main()", *arguments]
    if arguments[0] == "run":
        command += ["--out", str(out / str(time.monotonic_ns()))]
    start = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="c89c14d")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        baseline = scratch / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(baseline),
                        args.baseline], check=True, capture_output=True)  # fmt: skip
        try:
            trees = {args.baseline: baseline / "src", "this tree": ROOT / "src"}
            times: dict[tuple[str, str], list[float]] = {}
            for round_ in range(args.rounds):
                for name, source in trees.items():
                    cache = scratch / f"cache-{round_}-{name.replace(' ', '_')}"
                    for label, arguments in STEPS:
                        seconds = timed_command(source, cache, scratch / "out", arguments)
                        times.setdefault((name, label), []).append(seconds)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(baseline)], check=False)  # fmt: skip
    old, new = trees
    print(f"Seconds, median of {args.rounds} rounds (each round: an empty cache, then in order)")
    print(f"{'':<28}{old:>12}{new:>12}{'ratio':>8}")
    for label, _ in STEPS:
        before = statistics.median(times[old, label])
        after = statistics.median(times[new, label])
        print(f"{label:<28}{before:>12.2f}{after:>12.2f}{after / before:>8.2f}")


if __name__ == "__main__":
    main()
