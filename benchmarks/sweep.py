"""Throughput of one fixed sweep: 1 local worker, 2 local workers, and a 2-worker Dask
LocalCluster, side by side in one run; the scaling ratio, and the Dask path's overhead per unit.

    python benchmarks/sweep.py [--seeds N]

Every backend is warmed first (untimed units), so that no timing includes numba compiling the
kernels: local workers are forked from this warmed process, and the Dask workers each run warm-up
unit before the timed sweep.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

import distributed

from okbc.experiments.sweep import Sweep, learn_unit, run_sweep


def fixed_sweep(seeds: int) -> Sweep:
    return Sweep(
        base={
            "task": "mountain_car",
            "basis": "kernel_clustering",
            "episodes": 20,
            "settings": {"max_steps": 2000},
        },
        grid={"sigma0": [0.03, 0.05], "eta": [0.05, 0.1]},
        seeds=seeds,
    )


def timed(sweep: Sweep, **backend) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_sweep(sweep, Path(out), stream=io.StringIO(), **backend)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=6, help="units per setting (4 settings)")
    args = parser.parse_args()
    sweep = fixed_sweep(args.seeds)
    units = len(sweep.units())
    warm_up = Sweep(base=sweep.base, points=[{"eta": 0.07}], seeds=4)
    timed(warm_up, workers=1)
    one = timed(sweep, workers=1)
    two = timed(sweep, workers=2)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=50
    ) as cluster:
        with distributed.Client(cluster) as client:  # one warm-up unit on every worker
            unit = warm_up.units()[0]
            client.run(learn_unit, unit.experiment.to_dict(), unit.run)
        dask = timed(sweep, scheduler=cluster.scheduler_address)
    print(f"fixed sweep: {units} units (Mountain Car, kernel clustering, 20 episodes each)\n")
    print(f"{'backend':<28}{'seconds':>9}{'units/s':>9}")
    for name, seconds in (
        ("local, 1 worker", one),
        ("local, 2 workers", two),
        ("Dask LocalCluster, 2 workers", dask),
    ):
        print(f"{name:<28}{seconds:>9.2f}{units / seconds:>9.2f}")
    print(f"\nscaling, 2 local workers vs 1: {one / two:.2f}x")
    print(
        f"Dask vs 2 local workers: {dask / two:.2f}x the time, "
        f"{(dask - two) / units * 1000:+.0f} ms per unit"
    )


if __name__ == "__main__":
    main()
