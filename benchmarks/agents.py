"""Agents' steps per second on okbc's two paths, and SARSA(lambda) in plain Python, side by side.

1. SARSA(lambda) per task (Gymnasium's variants, so that all three can run the same task) and
   basis, the same settings and seed and the same episodes, run by
   (a) okbc's compiled path on ``okbc/<task>``,
   (b) okbc's generic path over Gymnasium's own environment,
   (c) ``plain_sarsa.py``: the algorithm written with per-step Python and numpy, without okbc.
2. Every learner x basis in the registries, compiled and generic, on the same tasks.
3. The cost of one learning step of every learner over ``KernelClustering`` held at 1,000,
   3,000 and 10,000 clusters on Acrobot (online LSPI's at 10, 100 and 1,000: it is quadratic
   in them).
4. The paper's method against the hand-written C loop ``../shared/anchors/okbc_mc.c`` (built
   with ``cc -O3 -march=native`` when a compiler is present), the same workload and settings:
   ns per step per cluster and the ratio, at about 375 clusters (sigma0 = 0.05) and 9,000
   (sigma0 = 0.01), over okbc runs whose cluster count is within 20% of the C's.
5. Start-up: for every okbc task x basis x learner, a new process's first episode (agent
   built, one episode learned), with numba's disk cache empty and then warm: the compile time
   of each specialisation.
6. Sparse features: tile coding's cost per step (8 active tiles per action out of 4,096 x 3
   or 2,376 x 3) with SARSA(lambda) and true online SARSA(lambda), where the learners touch
   only the active rows and the trace list.
7. The vectorised functions of ``okbc._vecmath`` against libm's, per call, in numba passes
   over the arguments the kernels see: exp(-q) and cos(pi t).

    python benchmarks/agents.py [--episodes N] [--sections compare_paths,sparse_steps,...]
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from numba import njit

import okbc  # noqa: F401
import plain_sarsa
from okbc import _vecmath as vecmath
from okbc.agents import LEARNERS, SarsaLambda
from okbc.bases import BASES, Fourier, KernelClustering, TileCoding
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


# Clusters at which one step is timed: online LSPI's step is quadratic in them.
CLUSTER_CAPS = {"online_lspi": (10, 100, 1000)}
TD_CLUSTER_CAPS = (1000, 3000, 10000)


def cost_per_step() -> None:
    print("\nKernelClustering held at a cap, compiled path on okbc/Acrobot-RLGlue-v0:")
    print(f"{'learner':<26}{'clusters':>9}{'us/step':>10}{'ns/step/cluster':>17}")
    for learner, cls in LEARNERS.items():
        for clusters in CLUSTER_CAPS.get(learner, TD_CLUSTER_CAPS):
            basis = KernelClustering(sigma0=0.01, max_clusters=clusters)
            env = gym.make("okbc/Acrobot-RLGlue-v0", max_steps=2000)
            agent = cls(env, basis, seed=SEED)
            while agent.basis.n_features < clusters:
                agent.learn(episodes=1)
            records, seconds = timed(lambda a=agent: a.learn(episodes=5))
            ns = 1e9 * seconds / records["steps"].sum()
            print(f"{learner:<26}{clusters:>9}{ns / 1e3:>10.2f}{ns / clusters:>17.2f}")


C_ANCHOR = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "okbc_mc.c"


def agent(sigma0: float, seed: int) -> SarsaLambda:
    """The C loop's method and settings in okbc."""
    basis = KernelClustering(
        sigma0=sigma0, prior_count=5.0, new_weight="zero", update_order="td_first"
    )
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=5000)
    return SarsaLambda(env, basis, alpha=0.05, seed=seed)


# The C's random stream is not okbc's: a run's cluster count depends on its seed (at sigma0 =
# 0.05 some seeds build 30-60 clusters, others ~380), and a per-cluster cost is only
# comparable between runs of about the same size. okbc's seeds are tried in order until
# MATCHED_RUNS of them end within MATCH_TOLERANCE of the C's count.
MATCHED_RUNS = 3
MATCH_TOLERANCE = 0.2
MAX_SEEDS = 10


def against_c(episodes: int = 100) -> None:
    """The hand-written C loop of the paper's method against okbc's compiled path, the same
    workload: RL-Library Mountain Car capped at 5,000 steps, the C's settings."""
    print(f"\nAgainst the hand-written C loop ({C_ANCHOR.name}), {episodes} episodes:")
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None or not C_ANCHOR.exists():
        print("  skipped: " + ("no C compiler" if compiler is None else f"no {C_ANCHOR}"))
        return
    agent(0.05, SEED).learn(episodes=1)  # compile outside the timing
    with tempfile.TemporaryDirectory() as tmp:
        binary = Path(tmp) / "okbc_mc"
        build = [compiler, "-O3", "-march=native", "-o", str(binary), str(C_ANCHOR), "-lm"]
        subprocess.run(build, check=True)
        print(f"{'sigma0':>7}{'run':>8}{'clusters':>10}{'ns/step/cl':>12}{'okbc / C':>10}")
        for sigma0 in (0.05, 0.01):
            out = subprocess.run(
                [str(binary), str(episodes), str(sigma0)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.split()
            c = dict(zip(out[::2], out[1::2], strict=True))
            c_clusters, c_ns = int(c["clusters"]), float(c["ns_per_step_per_cluster"])
            print(f"{sigma0:>7}{'C':>8}{c_clusters:>10}{c_ns:>12.2f}")
            ratios = []
            for seed in range(MAX_SEEDS):
                timed_agent = agent(sigma0, seed)
                records, seconds = timed(lambda a=timed_agent: a.learn(episodes=episodes))
                clusters = timed_agent.basis.n_features
                ns = 1e9 * seconds / records["steps"].sum() / clusters
                matched = abs(clusters - c_clusters) <= MATCH_TOLERANCE * c_clusters
                ratios += [ns / c_ns] if matched else []
                note = f"{ns / c_ns:>10.2f}" if matched else "  (size not matched)"
                print(f"{sigma0:>7}{f'okbc {seed}':>8}{clusters:>10}{ns:>12.2f}{note}")
                if len(ratios) == MATCHED_RUNS:
                    break
            summary = f"{np.median(ratios):.2f}" if ratios else "no run of matched size"
            print(f"{sigma0:>7}  okbc / C, median of the matched runs: {summary}")


FIRST_EPISODE = """
import sys, time
t0 = time.perf_counter()
import gymnasium as gym
import okbc
from okbc.agents import LEARNERS
from okbc.bases import BASES
from okbc.envs import CartPole
task, basis, learner = sys.argv[1:]
bounds = {"state_bounds": CartPole.state_bounds} if "CartPole" in task else {}
small = {"tile_coding": {"memory_size": 4096}} if "MountainCar" not in task else {}
t1 = time.perf_counter()
made = BASES[basis](**bounds, **small.get(basis, {}))
agent = LEARNERS[learner](gym.make(task, max_steps=2000), made, seed=0)
agent.learn(episodes=1)
print(t1 - t0, time.perf_counter() - t1)
"""


def start_up() -> None:
    print("\nStart-up in a new process: import, then building the agent and its first episode")
    print(f"{'task':<28}{'basis':<19}{'learner':<26}{'cold s':>8}{'warm s':>8}{'import s':>9}")
    tasks = ("okbc/MountainCar-RLGlue-v0", "okbc/Acrobot-RLGlue-v0", "okbc/CartPole-RLGlue-v0")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for task, basis, learner in itertools.product(tasks, BASES, LEARNERS):
            times = []
            for _ in ("cold", "warm"):
                done = subprocess.run(
                    [sys.executable, "-c", FIRST_EPISODE, task, basis, learner],
                    env=env, capture_output=True, text=True,
                )  # fmt: skip
                if done.returncode:
                    times = None  # e.g. a basis over online LSPI's max_features
                    break
                times.append([float(x) for x in done.stdout.split()])
            if times is None:
                print(f"{task:<28}{basis:<19}{learner:<26}{'refused':>8}")
                continue
            (_, cold), (imported, warm) = times
            print(f"{task:<28}{basis:<19}{learner:<26}{cold:>8.2f}{warm:>8.2f}{imported:>9.2f}")
    print("  (cold: an empty cache for the first row, later rows reuse the kernels they share; "
          "warm: everything loaded from the disk cache)")  # fmt: skip


def sparse_steps(episodes: int = 100) -> None:
    print("\nTile coding, 8 tilings, compiled path (targets: <= 2 us/step; within 1.5x of 512 "
          "features on the same task, to 65,536 hashed and to exact tiles)")  # fmt: skip
    print(f"{'task':<16}{'features':<22}{'learner':<26}{'active rows':>12}{'steps':>8}"
          f"{'us/step':>9}{'/ 512':>7}")  # fmt: skip
    cases = {"MountainCar-v0": (None, (512, 4096, 65536, None)),
             "CartPole-v1": (CARTPOLE_BOUNDS, (512, 65536, None))}  # fmt: skip
    for learner in ("sarsa_lambda", "true_online_sarsa_lambda"):
        for task, (bounds, memory_sizes) in cases.items():
            smallest = None
            for memory_size in memory_sizes:
                made = TileCoding(memory_size=memory_size, state_bounds=bounds)
                timed_agent = LEARNERS[learner](gym.make(f"okbc/{task}"), made, seed=SEED)
                timed_agent.learn(episodes=1)  # compiled outside the timing
                records, seconds = timed(lambda a=timed_agent: a.learn(episodes=episodes))
                size = f"{made.n_features:,}" + (" hashed" if memory_size else " exact")
                us = 1e6 * seconds / records["steps"].sum()
                smallest = smallest or us
                active = made.n_tilings * made.n_actions
                print(f"{task:<16}{size:<22}{learner:<26}{active:>12}"
                      f"{records['steps'].sum():>8}{us:>9.2f}{us / smallest:>7.2f}")  # fmt: skip


@njit
def _libm_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])


@njit
def _okbc_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = vecmath.exp(x[i])


@njit
def _libm_cospi(x, out):
    for i in range(x.shape[0]):
        out[i] = math.cos(math.pi * x[i])


@njit
def _okbc_cospi(x, out):
    for i in range(x.shape[0]):
        out[i] = vecmath.cospi(x[i])


def math_functions(repeats: int = 200) -> None:
    print("\nPer call, a numba pass over 100,000 arguments (libm | okbc._vecmath | ratio)")
    rng = np.random.default_rng(SEED)
    cases = (
        ("exp(x), x in [-30, 0]", -30 * rng.random(100_000), _libm_exp, _okbc_exp),
        ("cos(pi t), t in [0, 12]", 12 * rng.random(100_000), _libm_cospi, _okbc_cospi),
    )
    for name, x, libm, ours in cases:
        out = np.empty_like(x)
        costs = []
        for kernel in (libm, ours):
            kernel(x, out)  # compiled outside the timing
            _, seconds = timed(lambda k=kernel, x=x, out=out: [k(x, out) for _ in range(repeats)])
            costs.append(1e9 * seconds / repeats / x.size)
        print(f"  {name:<26}{costs[0]:>7.2f} ns |{costs[1]:>6.2f} ns |{costs[0] / costs[1]:>5.1f}x")


SECTIONS = {
    "compare_paths": compare_paths,
    "learner_rates": learner_rates,
    "cost_per_step": cost_per_step,
    "against_c": against_c,
    "sparse_steps": sparse_steps,
    "math_functions": math_functions,
    "start_up": start_up,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--sections", default=",".join(SECTIONS), help="comma-separated, in order")
    args = parser.parse_args()
    for name in args.sections.split(","):
        if name not in SECTIONS:
            parser.error(f"--sections: {name!r} is not one of {', '.join(SECTIONS)}")
        section = SECTIONS[name]
        section(args.episodes) if name in ("compare_paths", "learner_rates") else section()


if __name__ == "__main__":
    main()
