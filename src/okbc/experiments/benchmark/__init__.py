"""``okbc benchmark``: every basis × learner, tuned alike, ranked with intervals on five tasks.

**Tasks** (:data:`TASKS`): the paper's three RL-Glue tasks from their fixed starts (Cart-Pole
twice: RL-Library's 0/-1 reward, and the paper's +1 reported separately), and Mountain Car on
Sutton & Barto's protocol (Gymnasium's dynamics and random start, no 200-step limit).

**Methods** (:data:`METHODS`): kernel clustering, O(k) Fourier (RL-Library's 2009 agent and the
alpha/||c|| form), tile coding and RBF, okbc's state clustering, and the field's online bases
(iFDD+, adaptive tile coding, rlpy's local Gaussians), with SARSA(lambda), true online
SARSA(lambda) and online LSPI where the pair is affordable, and ``okbc.make_agent`` with its
one setting (LSPI's O(n^2) per step: Mountain
Car only, n <= 128). "Online bases side by side" sets each online basis's best learner beside
the others'.

**Protocol, the same for every method** (the third edition's): ten settings each (five of the
learner's step size, or LSPI's regularisation, times two of the basis's main knob),
``tuning_runs`` runs each on tuning seeds that are never reported; the setting chosen by the
bound of its tuning mean's 95% interval on the bad side
(:func:`okbc.experiments.statistics.conservative_bound`); the chosen setting run
``report_runs`` times on the report seeds, then ``confirmation_runs`` times (as many) on
confirmation seeds, where every verdict is tested again (a finding is one both blocks give).
Every tuned method also runs with its defaults, unranked, beside its tuned row
(:func:`~okbc.experiments.benchmark.protocol.defaults_row`): what a user gets without tuning.
Scores are per-run means of steps per episode, over all episodes (the area under the learning
curve) and the last 10, with a diverged run's missing episodes at the task's step cap (0 on
Cart-Pole). Per task: the mean and the IQM with bootstrap intervals, the collapse rate with its
exact binomial interval (a method whose interval excludes 0 is marked wherever it is ranked),
and the smallest difference each block resolves at 80% power; verdicts rest on the mean.
Intervals, tests and the tuning criterion are :mod:`okbc.experiments.statistics`, as in
``okbc reproduce``. Across tasks, rliable's aggregates of scores normalised between fixed
ends: a uniform random policy (0) and the best tuned method (1), so that no method added to
the table moves another's score.

Every run is a unit of the sweep machinery (:func:`okbc.experiments.sweep.run_units`): saved as
it finishes under ``OUT/units``, resumed by running the same command again, local or on Dask.

One module per phase: :mod:`~okbc.experiments.benchmark.protocol` (what runs: tasks, methods,
grids, seeds), :mod:`~okbc.experiments.benchmark.run` (tuning, choice, report runs),
:mod:`~okbc.experiments.benchmark.rows` (the numbers and verdicts, per block),
:mod:`~okbc.experiments.benchmark.aggregate` (one answer across tasks, by rliable) and
:mod:`~okbc.experiments.benchmark.report` (BENCHMARK.md, BENCHMARK.json, figures).
"""

from okbc.experiments.benchmark.protocol import (
    CONFIRMATION_SEED,
    FULL,
    GRIDS,
    LOCAL_GAUSSIANS,
    MAKE_AGENT,
    METHODS,
    NEW_BASIS,
    ONLINE_BASES,
    RANDOM_POLICY,
    REPORT_SEED,
    SC_SETTINGS,
    SHORT,
    TASKS,
    TUNING_SEED,
    Method,
    Protocol,
    Suite,
    Task,
    defaults_row,
    experiment,
)
from okbc.experiments.benchmark.report import new_basis_section, setting_text
from okbc.experiments.benchmark.rows import (
    GOAL_TASKS,
    collapse_threshold,
    collapsed_count,
    grid_edges,
    normalised,
    task_ends,
    versus_best,
    versus_tuned,
)
from okbc.experiments.benchmark.run import benchmark, results_of

__all__ = [
    "CONFIRMATION_SEED",
    "FULL",
    "GOAL_TASKS",
    "GRIDS",
    "LOCAL_GAUSSIANS",
    "MAKE_AGENT",
    "METHODS",
    "NEW_BASIS",
    "ONLINE_BASES",
    "RANDOM_POLICY",
    "REPORT_SEED",
    "SC_SETTINGS",
    "SHORT",
    "TASKS",
    "TUNING_SEED",
    "Method",
    "Protocol",
    "Suite",
    "Task",
    "benchmark",
    "collapse_threshold",
    "collapsed_count",
    "defaults_row",
    "experiment",
    "grid_edges",
    "new_basis_section",
    "normalised",
    "results_of",
    "setting_text",
    "task_ends",
    "versus_best",
    "versus_tuned",
]
