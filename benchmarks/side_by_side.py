"""A learner's steps per second on workloads that stress one kernel, this tree against an earlier
revision, side by side in one run (the two alternate, ``--rounds`` times), and whether both
learned the same numbers (episodes, basis size, the weights' sum).

Workloads (``--workloads``, each on the compiled path; its first episode, the compile, is left
out of the time):

* ``adaptive_tiles``: one of the benchmark's tuning units that grows many tiles: SARSA(lambda)
  over ``AdaptiveTiles(patience=10)`` (Whiteson et al.'s rule, the value criterion), alpha =
  0.125 normalised by phi^T phi, replacing traces, 100 episodes of Mountain Car (RL-Glue);
* ``lspi_128``, ``lspi_1024``: online LSPI over the paper's clustering (sigma0 = 0.03) with
  ``max_features`` 128 (the benchmark's) and 1,024 (the default), 20 and 6 episodes of Mountain
  Car: the Sherman-Morrison update, O(features^2) per transition.
* ``true_online_gaussians``: true online SARSA(lambda) with its defaults (alpha / phi^T phi)
  over rlpy's local Gaussians (the benchmark's ``StateClustering`` configuration), 30 episodes
  of Acrobot (RL-Glue): the benchmark's slowest defaults row, thousands of active features;
* ``true_online_fourier``: true online SARSA(lambda) over Fourier O(3), alpha = 0.01, 1,000
  episodes of Mountain Car: a dense basis's cheap step, where fixed costs show.

"Same" compares every episode's length, the basis's size and the weights' bytes (SHA-256).

    python benchmarks/side_by_side.py --baseline e61814b [--workloads adaptive_tiles,lspi_128]
        [--seeds 0,7] [--rounds 2]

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

from _baseline import ROOT, checked_out

MOUNTAIN_CAR, ACROBOT = "okbc/MountainCar-RLGlue-v0", "okbc/Acrobot-RLGlue-v0"
LOCAL_GAUSSIANS = "levels=1, eta=0.0, normalized=False, new_weight='zero', k_min=0.9"
WORKLOADS = {  # name -> (task, agent, episodes after the first)
    "adaptive_tiles": (
        MOUNTAIN_CAR,
        "SarsaLambda(env, AdaptiveTiles(patience=10), alpha=0.125, normalize_alpha=True, "
        "traces='replacing', seed=seed)",
        99,
    ),
    "lspi_128": (
        MOUNTAIN_CAR,
        "OnlineLSPI(env, KernelClustering(sigma0=0.03), max_features=128, seed=seed)",
        19,
    ),
    "lspi_1024": (
        MOUNTAIN_CAR,
        "OnlineLSPI(env, KernelClustering(sigma0=0.03), max_features=1024, seed=seed)",
        5,
    ),
    "true_online_gaussians": (
        ACROBOT,
        f"TrueOnlineSarsaLambda(env, StateClustering({LOCAL_GAUSSIANS}), seed=seed)",
        29,
    ),
    "true_online_fourier": (
        MOUNTAIN_CAR,
        "TrueOnlineSarsaLambda(env, Fourier(order=3), alpha=0.01, seed=seed)",
        999,
    ),
}
RUN = """
import hashlib, json, sys, time
import gymnasium as gym
import numpy as np
import okbc
from okbc.agents import OnlineLSPI, SarsaLambda, TrueOnlineSarsaLambda
from okbc.bases import AdaptiveTiles, Fourier, KernelClustering, StateClustering

env = gym.make("{task}")
seed = int(sys.argv[1])
agent = {agent}
agent.learn(episodes=1)  # compiles
start = time.perf_counter()
records = agent.learn(episodes={episodes})
seconds = time.perf_counter() - start
weights = np.ascontiguousarray(agent.w[: agent.basis.n_features])
print(json.dumps({{"seconds": seconds, "steps": int(records["steps"].sum()),
                  "features": agent.basis.n_features,
                  "steps_per_episode": records["steps"].tolist(),
                  "weights": hashlib.sha256(weights.tobytes()).hexdigest()}}))
"""


def measure(workload: str, source: Path, cache: Path, seed: int) -> dict:
    task, agent, episodes = WORKLOADS[workload]
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    code = RUN.format(task=task, agent=agent, episodes=episodes)
    out = subprocess.run(
        [sys.executable, "-c", code, str(seed)], env=env, check=True, capture_output=True,
        text=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="a git revision")
    parser.add_argument("--workloads", default=",".join(WORKLOADS), help="comma-separated")
    parser.add_argument("--seeds", default="0,7", help="comma-separated agent seeds")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, checked_out(args.baseline, Path(tmp) / "b") as b:
        trees = {args.baseline: b / "src", "this tree": ROOT / "src"}
        header = f"{'workload':>22} {'seed':>4} {'tree':>12} {'features':>9} {'steps':>9}"
        print(f"{header} {'steps/s':>9} {'ratio':>6}")
        for workload in args.workloads.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                for _ in range(args.rounds):
                    got = {
                        name: measure(workload, src, Path(tmp) / f"cache-{i}", seed)
                        for i, (name, src) in enumerate(trees.items())
                    }
                    rates = {k: v["steps"] / v["seconds"] for k, v in got.items()}
                    for name, result in got.items():
                        print(
                            f"{workload:>22} {seed:>4} {name:>12} {result['features']:>9,} "
                            f"{result['steps']:>9,} {rates[name]:>9,.0f} "
                            f"{rates[name] / rates[args.baseline]:>6.2f}"
                        )
                    first, second = ({k: v for k, v in r.items() if k != "seconds"}
                                     for r in got.values())  # fmt: skip
                    print(f"{'':>22} same episodes, features and weights: {first == second}")


if __name__ == "__main__":
    main()
