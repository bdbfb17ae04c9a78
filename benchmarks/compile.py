"""Compile and start-up times of okbc's command line, this tree against an earlier revision,
side by side in one run (each measurement alternates between the two, rounds interleaved).

For each revision, in a new process with numba's disk cache empty, then warm:

1. cold: ``okbc run --task mountain_car --episodes 5 --runs 1`` with an empty cache (the
   interpreter, imports and every compile included): a new user's first command;
2. warm: the same again, everything loaded from the cache;
3. a new task, a new variant and a new learner, each right after, the cache holding what came
   before: what a combination of pieces already compiled costs (a task is called through a
   pointer from this tree's episode, so a new task or variant compiles only its own step);
4. the same run right after an edit of ``okbc/cli.py`` (a module with no compiled code): what
   a contributor's edit outside the kernels costs the next run;
5. ``okbc --help``.

With ``--registry``, this tree alone: every basis x learner's episode on both paths and every
task's functions compiled into an empty cache, one basis per process over ``--workers``
processes: what a test suite that runs every combination pays for compiling (wall and CPU).

With ``--breakdown``, this tree alone: the cold first run in a new process, numba's compile
events recorded: where its seconds go (each compiled function's own time, its callees' apart).

    python benchmarks/compile.py [--baseline REV] [--rounds N]
    python benchmarks/compile.py --registry [--workers N]
    python benchmarks/compile.py --breakdown

The baseline is checked out with ``git worktree`` into a temporary folder, this tree's sources
copied beside it (the edit is made to the copies), and both are imported through
``PYTHONPATH`` by this tree's interpreter (same packages).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _baseline import ROOT, checked_out

RUN = ["run", "--episodes", "5", "--runs", "1"]
TRUE_ONLINE = "true_online_sarsa_lambda"
STEPS = [  # (label, arguments); each after the previous ones, in one cache
    ("cold: first run", [*RUN, "--task", "mountain_car"]),
    ("warm: the same", [*RUN, "--task", "mountain_car"]),
    ("new task (acrobot)", [*RUN, "--task", "acrobot"]),
    ("new variant (gymnasium)", [*RUN, "--task", "mountain_car", "--variant", "gymnasium"]),
    ("new learner (true online)", [*RUN, "--task", "mountain_car", "--learner", TRUE_ONLINE]),
    ("after an edit of cli.py", [*RUN, "--task", "mountain_car"]),
    ("okbc --help", ["--help"]),
]
EDITED = {"after an edit of cli.py": "okbc/cli.py"}  # step label -> the file edited before it
# Where --registry runs each basis x learner: any task serves (the episode calls the task through
# pointers); settings that keep every learner within its max_features.
REGISTRY_ENV, REGISTRY_STEPS = "okbc/MountainCar-RLGlue-v0", 20
SMALL = {"tile_coding": {"n_tilings": 4, "n_tiles": 4, "memory_size": 512}, "rbf": {"n_centers": 4}}


def timed_command(source: Path, cache: Path, out: Path, arguments: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    command = [sys.executable, "-c", "from okbc.cli import main; main()", *arguments]
    if arguments[0] == "run":
        command += ["--out", str(out / str(time.monotonic_ns()))]
    start = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def compile_basis(basis_name: str) -> tuple[str, float]:
    """Run one short episode of every learner over ``basis_name`` on both paths (or, for
    "tasks", compile every task's functions); returns (name, seconds)."""
    import gymnasium as gym

    from okbc.agents import LEARNERS
    from okbc.agents import _kernels as K
    from okbc.bases import BASES
    from okbc.envs import ENV_IDS

    start = time.perf_counter()
    if basis_name == "tasks":
        for env_id in ENV_IDS.values():
            task = gym.make(env_id).unwrapped.compiled_task
            K.task_functions(task.step, task.observe)
    else:
        env = gym.make(REGISTRY_ENV, max_steps=REGISTRY_STEPS)
        for learner in LEARNERS.values():
            for path in ("compiled", "generic"):
                basis = BASES[basis_name](**SMALL.get(basis_name, {}))
                learner(env, basis, seed=0, path=path).learn(episodes=1)
    return basis_name, time.perf_counter() - start


def registry(workers: int) -> None:
    import multiprocessing

    from okbc.bases import BASES

    with tempfile.TemporaryDirectory() as cache:
        os.environ["NUMBA_CACHE_DIR"] = cache  # the workers inherit it
        start = time.perf_counter()
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for name, seconds in pool.imap(compile_basis, ["tasks", *BASES]):
                print(f"{name:<24}{seconds:>8.1f} s")
        wall = time.perf_counter() - start
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"every basis x learner x path and every task, an empty cache, {workers} processes: "
          f"{wall:.0f} s wall, {cpu.ru_utime + cpu.ru_stime:.0f} s CPU")  # fmt: skip


# Run in the measured process: numba's "numba:compile" events nest (a function's compile
# includes its callees'), so each function's own time is its time less its direct callees'.
BREAKDOWN = """
import json, sys, time
from numba.core import event
stack, rows = [], []
class Compiles(event.Listener):
    def on_start(self, ev):
        stack.append([ev.data["dispatcher"].py_func.__qualname__, time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, start, callees = stack.pop()
        seconds = time.perf_counter() - start
        if stack:
            stack[-1][2] += seconds
        rows.append((name, len(stack), seconds, seconds - callees))
event.register("numba:compile", Compiles())
start = time.perf_counter()
from okbc.cli import main
main(sys.argv[1:] + ["--quiet"])
print(json.dumps({"wall": time.perf_counter() - start, "rows": rows}))
"""


def breakdown() -> None:
    with tempfile.TemporaryDirectory() as scratch:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(scratch) / "cache")}
        arguments = [*STEPS[0][1], "--out", str(Path(scratch) / "out")]
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", BREAKDOWN, *arguments], env=env,
                              check=True, capture_output=True, text=True)  # fmt: skip
        process = time.perf_counter() - start
    measured = json.loads(done.stdout.splitlines()[-1])
    rows = measured["rows"]
    compiling = sum(seconds for _, depth, seconds, _ in rows if depth == 0)
    print(f"cold first run ({' '.join(STEPS[0][1])}), an empty cache: {process:.1f} s in all, "
          f"{measured['wall']:.1f} s from importing okbc.cli, {compiling:.1f} s compiling "
          f"({len(rows)} functions)")  # fmt: skip
    print(f"{'function':<36}{'depth':>6}{'with callees':>14}{'own':>8}")
    for name, depth, seconds, own in sorted(rows, key=lambda row: -row[3])[:15]:
        print(f"{name:<36}{depth:>6}{seconds:>14.2f}{own:>8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="c89c14d")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--registry", action="store_true")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--breakdown", action="store_true")
    args = parser.parse_args()
    if args.breakdown:
        breakdown()
        return
    if args.registry:
        registry(args.workers)
        return
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        this = scratch / "this" / "src"
        shutil.copytree(ROOT / "src", this, ignore=shutil.ignore_patterns("__pycache__"))
        with checked_out(args.baseline, scratch / "baseline") as baseline:
            trees = {args.baseline: baseline / "src", "this tree": this}
            times: dict[tuple[str, str], list[float]] = {}
            for round_ in range(args.rounds):
                for name, source in trees.items():
                    cache = scratch / f"cache-{round_}-{name.replace(' ', '_')}"
                    for label, arguments in STEPS:
                        if label in EDITED:
                            with open(source / EDITED[label], "a") as edited:
                                edited.write(f"# edited in round {round_}\n")
                        seconds = timed_command(source, cache, scratch / "out", arguments)
                        times.setdefault((name, label), []).append(seconds)
    old, new = trees
    print(f"Seconds, median of {args.rounds} rounds (each round: an empty cache, then in order)")
    print(f"{'':<28}{old:>12}{new:>12}{'ratio':>8}")
    for label, _ in STEPS:
        before = statistics.median(times[old, label])
        after = statistics.median(times[new, label])
        print(f"{label:<28}{before:>12.2f}{after:>12.2f}{after / before:>8.2f}")


if __name__ == "__main__":
    main()
