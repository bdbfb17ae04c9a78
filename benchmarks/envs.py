"""Steps per second of okbc's tasks, side by side in one run.

For each task: (a) the compiled step function inside a numba loop, (b) okbc's ``gymnasium.Env``
stepped from Python, (c) Gymnasium's own environment stepped from Python; both (b) and (c) made
with ``gymnasium.make``, so they carry the same wrappers. Random actions; reset on episode end.

    python benchmarks/envs.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from numba import njit

import okbc  # noqa: F401  (registers the ids)

PAIRS = [
    ("MountainCar-v0", "okbc/MountainCar-v0"),
    ("CartPole-v1", "okbc/CartPole-v1"),
    ("Acrobot-v1", "okbc/Acrobot-v1"),
]


@njit
def compiled_loop(step, start, actions):
    state = start
    for a in actions:
        state, _, terminated = step(state, a)
        if terminated:
            state = start
    return state


def compiled_rate(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    task, start = env.unwrapped.compiled_task, env.unwrapped.state.copy()
    actions = np.random.default_rng(0).integers(env.action_space.n, size=steps)
    compiled_loop(task.step, start, actions[:10])  # compile outside the timing
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        compiled_loop(task.step, start, actions)
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def python_rate(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(env.action_space.n, size=steps).tolist()
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="Python-side steps per task")
    args = parser.parse_args()
    header = (
        f"{'task':<16}{'compiled/s':>14}{'okbc Env/s':>14}{'Gymnasium/s':>14}"
        f"{'compiled/Gym':>14}{'okbc Env/Gym':>14}"
    )
    print(header)
    print("-" * len(header))
    for gym_id, okbc_id in PAIRS:
        compiled = compiled_rate(okbc_id, 50 * args.steps)
        ours = python_rate(okbc_id, args.steps)
        theirs = python_rate(gym_id, args.steps)
        print(
            f"{gym_id:<16}{compiled:>14,.0f}{ours:>14,.0f}{theirs:>14,.0f}"
            f"{compiled / theirs:>13,.0f}x{ours / theirs:>13.2f}x"
        )


if __name__ == "__main__":
    main()
