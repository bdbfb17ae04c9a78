"""Agents' steps per second on okbc's two paths, and SARSA(lambda) in plain Python, side by side.

1. SARSA(lambda) per task (Gymnasium's variants, so that all three can run the same task) and
   basis, the same settings and seed and the same episodes, run by
   (a) okbc's compiled path on ``okbc/<task>``,
   (b) okbc's generic path over Gymnasium's own environment,
   (c) ``plain_sarsa.py``: the algorithm written with per-step Python and numpy, without okbc.
2. Every learner x basis in the registries, compiled and generic, on the same tasks.
3. The cost of one learning step of every learner over ``KernelClustering`` held at 10, 100
   and 1,000 clusters (online LSPI's is quadratic in them).

    python benchmarks/agents.py [--episodes N]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import okbc  # noqa: F401
import plain_sarsa
from okbc.agents import LEARNERS, SarsaLambda
from okbc.bases import BASES, Fourier, KernelClustering
from okbc.bases.base import resolve_bounds
from okbc.envs import CartPole

CARTPOLE_BOUNDS = CartPole.state_bounds
TASKS = [  # (Gymnasium id, bounds, Fourier alpha)
    ("MountainCar-v0", None, 0.01),
    ("CartPole-v1", CARTPOLE_BOUNDS, 0.001),
    ("Acrobot-v1", None, 0.0005),
]
SEED = 0


def timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def okbc_run(env_id, kind, bounds, alpha, episodes, path):
    basis = (
        KernelClustering(state_bounds=bounds)
        if kind == "clustering"
        else Fourier(state_bounds=bounds)
    )
    agent = SarsaLambda(gym.make(env_id), basis, alpha=alpha, seed=SEED, path=path)
    records, seconds = timed(lambda: agent.learn(episodes=episodes))
    return records["steps"], seconds, agent


def plain_run(env_id, kind, bounds, alpha, episodes, agent):
    """Same seeds as ``agent`` (an okbc agent built with SEED), so the same random stream."""
    env = gym.make(env_id)
    lo, high = resolve_bounds(env.observation_space, None if bounds is None else np.array(bounds))
    d, m = lo.shape[0], int(env.action_space.n)
    basis = (
        plain_sarsa.PlainKernelClustering(d, m, sigma0=agent.basis.sigma0)
        if kind == "clustering"
        else plain_sarsa.PlainFourier(d, m)
    )
    seeds = np.random.SeedSequence(SEED).spawn(2)
    env_seed = int(seeds[0].generate_state(1)[0])
    rng_state = int(seeds[1].generate_state(1, dtype=np.uint64)[0])
    (steps, w), seconds = timed(
        lambda: plain_sarsa.learn(
            env, basis, episodes, alpha or agent.alpha, lo, high, rng_state, env_seed
        )
    )
    return steps, w, seconds


def compare_paths(episodes: int) -> None:
    print(f"SARSA(lambda), {episodes} episodes, seed {SEED}; compile time excluded\n")
    header = (
        f"{'task':<15}{'basis':<12}{'steps':>8}{'compiled/s':>12}{'generic/s':>11}"
        f"{'plain/s':>10}{'comp/plain':>11}{'gen/plain':>10}  same numbers"
    )
    print(header)
    print("-" * len(header))
    for gym_id, bounds, fourier_alpha in TASKS:
        okbc_id = f"okbc/{gym_id}"
        for kind in ("clustering", "fourier"):
            alpha = fourier_alpha if kind == "fourier" else None
            # The same run once untimed, so that every kernel it reaches is compiled.
            okbc_run(okbc_id, kind, bounds, alpha, episodes, "compiled")
            okbc_run(gym_id, kind, bounds, alpha, episodes, "generic")
            steps_a, secs_a, agent = okbc_run(okbc_id, kind, bounds, alpha, episodes, "compiled")
            steps_b, secs_b, _ = okbc_run(gym_id, kind, bounds, alpha, episodes, "generic")
            steps_c, _, secs_c = plain_run(gym_id, kind, bounds, alpha, episodes, agent)
            total = steps_a.sum()
            same_ab = np.array_equal(steps_a, steps_b)
            agree = int(np.argmin(np.append(steps_a == steps_c, False)))
            plain_rate = steps_c.sum() / secs_c
            print(
                f"{gym_id:<15}{kind:<12}{total:>8}{total / secs_a:>12,.0f}{total / secs_b:>11,.0f}"
                f"{plain_rate:>10,.0f}{total / secs_a / plain_rate:>10,.0f}x"
                f"{total / secs_b / plain_rate:>9,.1f}x  compiled=generic: {same_ab}, "
                f"plain equal for the first {agree}/{episodes} episodes"
            )


def learner_agent(learner, basis, env_id, bounds, alpha, path):
    cls = LEARNERS[learner]
    settings = {"alpha": alpha} if alpha and "alpha" in cls.parameter_names() else {}
    basis_kwargs = {} if bounds is None else {"state_bounds": bounds}
    return cls(gym.make(env_id), BASES[basis](**basis_kwargs), seed=SEED, path=path, **settings)


def learner_rates(episodes: int) -> None:
    print(f"\nEvery learner x basis, {episodes} episodes, steps per second (compile excluded)\n")
    header = (
        f"{'task':<15}{'learner':<26}{'basis':<19}{'steps':>8}{'compiled/s':>12}{'generic/s':>11}"
    )
    print(header)
    print("-" * len(header))
    for gym_id, bounds, fourier_alpha in TASKS:
        for learner in LEARNERS:
            for basis in BASES:
                alpha = fourier_alpha if basis == "fourier" else None
                rates, steps = [], 0
                try:
                    for env_id, path in ((f"okbc/{gym_id}", "compiled"), (gym_id, "generic")):
                        # the same run once untimed, so that every kernel it reaches is compiled
                        learner_agent(learner, basis, env_id, bounds, alpha, path).learn(episodes)
                        agent = learner_agent(learner, basis, env_id, bounds, alpha, path)
                        records, seconds = timed(lambda a=agent: a.learn(episodes=episodes))
                        steps = int(records["steps"].sum())
                        rates.append(f"{steps / seconds:,.0f}")
                except ValueError:  # online LSPI's max_features
                    rates = ["refused:", "too large"]
                print(f"{gym_id:<15}{learner:<26}{basis:<19}{steps:>8}{rates[0]:>12}{rates[1]:>11}")


def cost_per_step() -> None:
    print("\nKernelClustering held at a cap, compiled path on okbc/Acrobot-RLGlue-v0:")
    print(f"{'learner':<26}{'clusters':>9}{'us/step':>10}{'us/step/cluster':>17}")
    for learner, cls in LEARNERS.items():
        for clusters in (10, 100, 1000):
            basis = KernelClustering(sigma0=0.01, max_clusters=clusters)
            env = gym.make("okbc/Acrobot-RLGlue-v0", max_steps=2000)
            agent = cls(env, basis, seed=SEED)
            while agent.basis.n_features < clusters:
                agent.learn(episodes=1)
            records, seconds = timed(lambda a=agent: a.learn(episodes=5))
            us = 1e6 * seconds / records["steps"].sum()
            print(f"{learner:<26}{clusters:>9}{us:>10.2f}{us / clusters:>17.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    compare_paths(args.episodes)
    learner_rates(args.episodes)
    cost_per_step()


if __name__ == "__main__":
    main()
