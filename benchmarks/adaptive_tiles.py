"""Adaptive tile coding's cost per step as its tiles grow, this tree against an earlier revision,
side by side in one run (the two alternate, ``--rounds`` times), and whether both learned the
same numbers.

The workload is one of the benchmark's tuning units that grows many tiles: SARSA(lambda) over
``AdaptiveTiles(patience=10)`` (Whiteson et al.'s rule, the value criterion) with alpha = 0.125
normalised by phi^T phi and replacing traces, 100 episodes of Mountain Car (RL-Glue), on the
compiled path. Its first episode (the compile) is left out of the time.

    python benchmarks/adaptive_tiles.py --baseline e61814b [--seeds 0,7] [--rounds 2]

The baseline is checked out with ``git worktree`` into a temporary folder and imported through
``PYTHONPATH`` by this interpreter (same packages), each tree with its own numba cache.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORKLOAD = """
import json, sys, time
import gymnasium as gym
import numpy as np
import okbc
from okbc.agents import SarsaLambda
from okbc.bases import AdaptiveTiles

env = gym.make("okbc/MountainCar-RLGlue-v0")
basis = AdaptiveTiles(patience=10)
agent = SarsaLambda(env, basis, alpha=0.125, normalize_alpha=True, traces="replacing",
                    seed=int(sys.argv[1]))
agent.learn(episodes=1)  # compiles
start = time.perf_counter()
records = agent.learn(episodes=99)
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds, "steps": int(records["steps"].sum()),
                  "tiles": basis.n_tiles, "steps_per_episode": records["steps"].tolist(),
                  "weights": float(np.abs(agent.w[: basis.n_features]).sum())}))
"""


def measure(source: Path, cache: Path, seed: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run(
        [sys.executable, "-c", WORKLOAD, str(seed)], env=env, check=True, capture_output=True,
        text=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="a git revision")
    parser.add_argument("--seeds", default="0,7", help="comma-separated agent seeds")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "baseline"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.baseline],
            check=True, capture_output=True,
        )  # fmt: skip
        try:
            trees = {args.baseline: base / "src", "this tree": ROOT / "src"}
            print(f"{'seed':>4} {'tree':>12} {'tiles':>8} {'steps':>9} {'steps/s':>9} {'ratio':>6}")
            for seed in (int(s) for s in args.seeds.split(",")):
                for _ in range(args.rounds):
                    got = {
                        name: measure(src, Path(tmp) / f"cache-{i}", seed)
                        for i, (name, src) in enumerate(trees.items())
                    }
                    rates = {k: v["steps"] / v["seconds"] for k, v in got.items()}
                    for name, result in got.items():
                        ratio = rates[name] / rates[args.baseline]
                        print(
                            f"{seed:>4} {name:>12} {result['tiles']:>8,} {result['steps']:>9,} "
                            f"{rates[name]:>9,.0f} {ratio:>6.2f}"
                        )
                    first, second = got.values()
                    same = {k: first[k] for k in first if k != "seconds"} == {
                        k: second[k] for k in second if k != "seconds"
                    }
                    print(f"     same episodes, tiles and weights: {same}")
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                check=False, capture_output=True,
            )  # fmt: skip


if __name__ == "__main__":
    main()
