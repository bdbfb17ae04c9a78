"""The benchmark report's aggregate (rliable's stratified bootstraps): okbc's evaluation of
rliable's statistics against rliable's own, side by side in one run, and what the whole
aggregate costs with each.

rliable's bootstraps call their statistic once per resample: the IQM and mean (``reps``
resamples per method and block), the performance profile (``reps`` per method) and the
probability of improvement (``improvement_reps`` per pair). rliable's IQM is scipy's
``trim_mean``, its probability of improvement scipy's ``mannwhitneyu`` per task; each call
pays scipy's argument checks, which on (50 runs x 4 tasks) cost far more than the numbers.

    python benchmarks/report_statistics.py [--methods 30] [--runs 50] [--reps 300]

Prints per-call times (median of repeats), their ratio, and ``aggregate()`` end to end with
okbc's statistics and with rliable's (the same resamples, pairs drawn once either way; the
earlier code drew every ordered pair: twice the probability of improvement's calls).
"""

from __future__ import annotations

import argparse
import contextlib
import time
from unittest import mock

import numpy as np
from rliable import library as rly
from rliable import metrics

from okbc.experiments.benchmark import aggregate


def per_call(function, *args, repeats: int = 200) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function(*args)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", type=int, default=30)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--reps", type=int, default=300)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    tasks = aggregate.AGGREGATE_TASKS
    x, y = (np.round(rng.normal(0.8, 0.3, size=(args.runs, len(tasks))), 3) for _ in range(2))

    print(f"per call, ({args.runs} runs x {len(tasks)} tasks):")
    rows = [
        ("IQM", metrics.aggregate_iqm, aggregate.iqm, (x,)),
        (
            "performance profile",
            lambda s: rly.score_distributions(s, aggregate.PROFILE_TAUS),
            aggregate.score_distribution,
            (x,),
        ),
        (
            "probability of improvement",
            metrics.probability_of_improvement,
            aggregate.probability_of_improvement,
            (x, y),
        ),
    ]
    for name, theirs, ours, inputs in rows:
        t_theirs, t_ours = per_call(theirs, *inputs), per_call(ours, *inputs)
        print(
            f"  {name:28s} rliable {t_theirs * 1e6:8.1f} us   okbc {t_ours * 1e6:7.1f} us   "
            f"ratio {t_theirs / t_ours:5.1f}x"
        )

    per_run = {
        t: {f"m{i}": rng.normal(0.5 + 0.01 * i, 0.3, size=args.runs) for i in range(args.methods)}
        for t in tasks
    }
    ends = {t: {"random": 0.0, "best": 1.0} for t in tasks}
    reps, improvement_reps = args.reps, max(args.reps // 4, 1)  # the report's 2,000 and 500
    rliables = {
        "iqm": metrics.aggregate_iqm,
        "score_distribution": lambda s: rly.score_distributions(s, aggregate.PROFILE_TAUS),
        "probability_of_improvement": metrics.probability_of_improvement,
    }
    seconds, intervals = {}, {}
    for label, patches in (("okbc", {}), ("rliable", rliables)):
        with mock.patch.multiple(aggregate, **patches) if patches else contextlib.nullcontext():
            start = time.perf_counter()
            result = aggregate.aggregate(
                per_run, ends, per_run, reps=reps, improvement_reps=improvement_reps
            )
            seconds[label] = time.perf_counter() - start
        intervals[label] = result["methods"]["m0"]["iqm_ci"]
    print(
        f"aggregate(): {args.methods} methods, both blocks, {reps} and {improvement_reps} "
        f"resamples: okbc {seconds['okbc']:.1f} s, rliable's statistics "
        f"{seconds['rliable']:.1f} s, ratio {seconds['rliable'] / seconds['okbc']:.1f}x; "
        f"the same intervals: {np.allclose(intervals['okbc'], intervals['rliable'])}"
    )


if __name__ == "__main__":
    main()
