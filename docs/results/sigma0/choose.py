"""Choose KernelClustering's default sigma0 from the two sweeps beside this file.

    okbc sweep docs/results/sigma0/mountain_car.toml --out results/sigma0-mountain_car
    okbc sweep docs/results/sigma0/acrobot.toml --out results/sigma0-acrobot
    python docs/results/sigma0/choose.py results/sigma0-mountain_car results/sigma0-acrobot

Criterion: per task, the upper bound of the bootstrap 95% interval of the mean steps per
episode over the 10 tuning seeds (diverged runs counted as failures); per value, the worst
over the two tasks of that bound divided by the task's best bound; the lowest wins.
"""

import csv
import sys
from pathlib import Path

import numpy as np

from okbc.experiments.statistics import mean_interval

folders = [Path(f) for f in sys.argv[1:]] or [
    Path(__file__).parent / "mountain_car-summary.csv",
    Path(__file__).parent / "acrobot-summary.csv",
]
bounds: dict[str, dict[str, float]] = {}
print("| task | sigma0 | mean steps per episode [95% CI] | diverged |")
print("|---|---|---|---|")
for folder in folders:
    path = folder / "summary.csv" if folder.is_dir() else folder
    task = folder.name if folder.is_dir() else path.name  # a sweep folder is named by its task
    rows = list(csv.DictReader(path.read_text().splitlines()))
    for value in sorted({r["sigma0"] for r in rows}, key=float):
        chosen = [r for r in rows if r["sigma0"] == value]
        mean, (low, high) = mean_interval(np.array([float(r["mean_steps"]) for r in chosen]))
        diverged = sum(r["diverged"] == "True" for r in chosen)
        bounds.setdefault(value, {})[task] = high
        print(f"| {task} | {value} | {mean:,.0f} [{low:,.0f}, {high:,.0f}] | {diverged} |")
best = {task: min(b[task] for b in bounds.values()) for task in next(iter(bounds.values()))}
worst = {v: max(b[t] / best[t] for t in b) for v, b in bounds.items()}
print("\nworst relative upper bound:", {v: round(w, 2) for v, w in worst.items()})
print("chosen sigma0:", min(worst, key=worst.get))
