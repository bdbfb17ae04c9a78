"""What the benchmark runs: the protocol and its seeds, the tasks, the methods (each with
the same tuning budget) and the external check; every unit is one of these experiments."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from okbc.envs import TASKS as TASK_CLASSES
from okbc.experiments.config import Experiment
from okbc.experiments.sweep import Unit

REPORT_SEED = 0


TUNING_SEED = 1000  # spawns seeds disjoint from the report seeds'


# The confirmation block: each chosen setting again, on seeds disjoint from both and from every
# committed development sweep's (docs/results/sigma0 chose sigma0's default on seed 2000's).
CONFIRMATION_SEED = 3000


# A run collapsed when its AUC is this many times the task's best mean (a third of it where
# longer is better): the tail a mean and its interval hide.
COLLAPSE_FACTOR = 3.0


CRITERION = "best bound of the tuning mean's bootstrap 95% interval on the bad side"


@dataclasses.dataclass(frozen=True)
class Protocol:
    name: str
    tuning_runs: int
    report_runs: int
    confirmation_runs: int = 0  # 0: no confirmation block
    max_episodes: int | None = None  # None: each task's own
    settings_per_method: int | None = None  # None: the whole grid; else evenly spaced ones
    # rliable's stratified bootstrap resamples across tasks: of the IQM, the mean and the
    # profiles, and per pair of methods of the probability of improvement (240 pairs at 2,000
    # took about 13 minutes)
    bootstrap_reps: int = 2000
    improvement_reps: int = 500

    def grid(self, m: Method) -> list[dict]:
        """The settings of ``m`` that this protocol tries."""
        grid = m.settings_grid()
        if self.settings_per_method is None or self.settings_per_method >= len(grid):
            return grid
        picks = np.linspace(0, len(grid) - 1, self.settings_per_method).round().astype(int)
        return [grid[i] for i in picks]


# Twenty report runs and five tuning runs were too few for tasks whose runs collapse now and
# then: four of the first edition's findings did not hold on fresh seeds. The third edition's
# confirmation block is as large as the report block: 20 runs could not resolve the margins
# fifty fresh runs showed (Mountain Car's 7 steps between the best two).
FULL = Protocol("full", tuning_runs=10, report_runs=50, confirmation_runs=50)


# The short check: every task and method, 2 settings each, a few runs of at most 20 episodes.
SHORT = Protocol(
    "short", tuning_runs=2, report_runs=3, confirmation_runs=2, max_episodes=20,
    settings_per_method=2,
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Task:
    key: str
    task: str
    variant: str
    episodes: int
    settings: dict
    title: str
    basis_settings: dict = dataclasses.field(default_factory=dict)  # per basis name
    tuned_on: str | None = None  # another task whose tuning chooses this one's settings
    # what ranks: steps per episode (the benchmark's), or the return per episode (the any-task
    # suite's, higher is better), with the return a diverged run's missing episodes count as
    score: str = "steps"
    failure_return: float | None = None

    def __post_init__(self) -> None:
        if self.score not in ("steps", "return"):
            raise ValueError(f"score must be 'steps' or 'return', got {self.score!r}")
        if (self.score == "return") != (self.failure_return is not None):
            raise ValueError("a task scored by return states its failure_return, and only it")

    @property
    def higher_is_better(self) -> bool:
        return self.score == "return" or TASK_CLASSES[self.task].longer_is_better


# 4-d tasks hash their tiles: 8 exact tilings of 8^4 tiles would be 460,000 dense features.
HASHED_TILES = {"tile_coding": {"memory_size": 4096}}


# Sutton & Barto's tile coder scales position by 0.5 - (-1.2) (the goal's, not the bound's
# 0.6) and velocity by 0.07 - (-0.07): okbc's tiles over the env's bounds are 0.1 wider.
SUTTON_BARTO_BOUNDS = {"tile_coding": {"state_bounds": [[-1.2, 0.5], [-0.07, 0.07]]}}


# Cart-Pole's episodes stop at 1,000 steps: a balanced pole counts as 1,000, and a run that
# balances from its tenth episode costs 100,000 steps, not a million.
CARTPOLE_CAP = 1000


# Acrobot runs 60 episodes, not the reproduction's 150, for the budget: a setting stuck at the
# 10,000-step cap costs 600,000 steps per run, and the 4-d bases run at 15-80k steps per second.
TASKS = (
    Task("mountain_car", "mountain_car", "rlglue", 100, {}, "Mountain Car (RL-Glue)"),
    Task(
        "mountain_car_sb",
        "mountain_car",
        "gymnasium",
        50,
        {"time_limit": 10_000},
        "Mountain Car, Sutton & Barto's protocol (Gymnasium, random start, no 200-step limit)",
        SUTTON_BARTO_BOUNDS,
    ),
    Task("acrobot", "acrobot", "rlglue", 60, {}, "Acrobot (RL-Glue)", HASHED_TILES),
    Task(
        "cartpole_rlglue_reward",
        "cartpole",
        "rlglue",
        100,
        {"reward": "rlglue", "max_steps": CARTPOLE_CAP},
        "Cart-Pole, RL-Library's reward (0 per step, -1 on failure)",
        HASHED_TILES,
    ),
    Task(
        "cartpole",
        "cartpole",
        "rlglue",
        100,
        {"max_steps": CARTPOLE_CAP},
        "Cart-Pole, +1 per step (the paper's reward; settings chosen with RL-Library's)",
        HASHED_TILES,
        tuned_on="cartpole_rlglue_reward",
    ),
)


MOUNTAIN_CAR = ("mountain_car", "mountain_car_sb")


@dataclasses.dataclass(frozen=True)
class Method:
    key: str
    basis: str
    learner: str
    title: str
    settings: dict  # fixed
    # two axes, every combination tried; an axis whose values are dicts sets several settings
    # at once (one knob that is a combination of settings)
    grid: dict
    tasks: tuple[str, ...] | None = None  # None: every task
    # which basis the reports call it: its basis's name unless that basis is configured as
    # another method (state clustering as rlpy's local Gaussians)
    family: str = ""
    # the tuned method whose defaults this method is (its fixed settings, no grid), and
    # whether it is ranked among the methods (a generated defaults row is not: it stands
    # beside its tuned row)
    defaults_of: str = ""
    ranked: bool = True

    @property
    def tuned(self) -> bool:
        """Whether it has a grid; without one it runs its basis's and learner's defaults on
        every task (one setting: its tuning runs only measure it)."""
        return bool(self.grid)

    def __post_init__(self) -> None:
        if not self.family:
            object.__setattr__(self, "family", self.basis)

    def settings_grid(self) -> list[dict]:
        grid = []
        for values in itertools.product(*self.grid.values()):
            setting = {}
            for key, value in zip(self.grid, values, strict=True):
                setting.update(value if isinstance(value, dict) else {key: value})
            grid.append(setting)
        return grid


SARSA, TRUE_ONLINE, LSPI = "sarsa_lambda", "true_online_sarsa_lambda", "online_lspi"


REGULARIZATION = [0.01, 0.1, 1.0, 10.0, 100.0]


LSPI_FEATURES = {"max_features": 128}  # O(n^2) per step: 128 features, about 10 µs


# Per basis: five step sizes a factor of about 2 apart (the learners' alpha, per-weight where a
# basis scales it) around the basis's usual values, times two values of its main knob.
GRIDS = {
    "kernel_clustering": {"alpha": [0.01, 0.02, 0.05, 0.1, 0.2], "sigma0": [0.03, 0.06]},
    "fourier_2009": {"alpha": [0.001, 0.002, 0.005, 0.01, 0.02], "order": [2, 3]},
    "fourier": {"alpha": [0.0025, 0.005, 0.01, 0.02, 0.04], "order": [2, 3]},
    "tile_coding": {"alpha": [0.075, 0.15, 0.3, 0.6, 1.2], "n_tiles": [4, 8]},
    "rbf": {"alpha": [0.005, 0.01, 0.02, 0.05, 0.1], "n_centers": [3, 5]},
    # okbc's own basis: its knob is which kernels, each with the levels it was designed with
    # (docs/results/online_basis/first-attempt.md): raw Gaussians at three resolutions, new
    # centres at 0 (optimistic), or normalised ones at one, new centres at Q (continuous)
    "state_clustering": {
        "alpha": [0.0625, 0.125, 0.25, 0.5, 1.0],
        "kernels": [{"normalized": False, "levels": 3}, {"normalized": True, "levels": 1}],
    },
    # okbc's second: its step and its prior's mass, around its defaults (0.25 and 2)
    "optimistic_clustering": {
        "alpha": [0.0625, 0.125, 0.25, 0.5, 1.0],
        "prior_mass": [1.0, 2.0],
    },
    # The field's online bases, all with alpha / phi^T phi or one active feature per action.
    # iFDD+'s threshold, in the TD error's units: 0.05 finds conjunctions within episodes (what
    # Cart-Pole's rare non-zero errors need), 100 hardly any on the -1-per-step tasks (where
    # early, optimistic errors make every pair look relevant): both ends of what worked in
    # about 210 development runs on seeds 7000-7002 (docs/results/BENCHMARK.md).
    "ifdd": {"alpha": [0.0625, 0.125, 0.25, 0.5, 1.0], "discovery_threshold": [0.05, 100.0]},
    "adaptive_tiles": {"alpha": [0.0625, 0.125, 0.25, 0.5, 1.0], "patience": [10, 50]},
    # rlpy's NonparametricLocalBases: its knob is the resolution (width = range / resolution)
    "local_gaussians": {
        "alpha": [0.0625, 0.125, 0.25, 0.5, 1.0],
        "resolution": [{"width": 1 / (5 * math.sqrt(2))}, {"width": 1 / (10 * math.sqrt(2))}],
    },
}


# Stated, not left to the defaults: units are keyed by the settings they were given.
SC_SETTINGS = {"width": 0.05, "k_min": 0.5}


# 10 bins: 20 (rlpy's default) learned slower in development runs. The count starts at 0:
# relevance |Σδ| / √visits, the 2013 paper's, not rlpy's √(visits + 1) (count_start=1).
IFDD_SETTINGS = {"bins": 10, "count_start": 0}


# StateClustering as rlpy's NonparametricLocalBases (tests/test_state_clustering.py): one
# level of raw Gaussians placed where every feature is below max_similarity (rlpy's default
# 0.9), fixed, new weights 0
LOCAL_GAUSSIANS = {"levels": 1, "eta": 0.0, "normalized": False, "new_weight": "zero", "k_min": 0.9}


def _lspi_grid(basis: str) -> dict:
    knob = {k: v for k, v in GRIDS[basis].items() if k != "alpha"}
    return {"regularization": REGULARIZATION, **knob}


METHODS = (
    Method(
        "kc_sarsa",
        "kernel_clustering",
        SARSA,
        "kernel clustering, SARSA(λ) (the paper's)",
        {},
        GRIDS["kernel_clustering"],
    ),
    Method(
        "kc_true_online",
        "kernel_clustering",
        TRUE_ONLINE,
        "kernel clustering, true online SARSA(λ)",
        {},
        GRIDS["kernel_clustering"],
    ),
    Method(
        "kc_lspi",
        "kernel_clustering",
        LSPI,
        "kernel clustering, online LSPI",
        LSPI_FEATURES,
        _lspi_grid("kernel_clustering"),
        MOUNTAIN_CAR,
    ),
    Method(
        "fourier_2009_sarsa",
        "fourier",
        SARSA,
        "Fourier, RL-Library's 2009 agent (unscaled α, ε = 0.01)",
        {"step_scaling": "none", "epsilon": 0.01},
        GRIDS["fourier_2009"],
    ),
    Method("fourier_sarsa", "fourier", SARSA, "Fourier α÷‖c‖, SARSA(λ)", {}, GRIDS["fourier"]),
    Method(
        "fourier_true_online",
        "fourier",
        TRUE_ONLINE,
        "Fourier α÷‖c‖, true online SARSA(λ)",
        {},
        GRIDS["fourier"],
    ),
    Method(
        "fourier_lspi",
        "fourier",
        LSPI,
        "Fourier, online LSPI",
        LSPI_FEATURES,
        _lspi_grid("fourier"),
        MOUNTAIN_CAR,
    ),
    Method(
        "tile_sarsa",
        "tile_coding",
        SARSA,
        "tile coding, SARSA(λ), replacing traces",
        {"traces": "replacing"},
        GRIDS["tile_coding"],
    ),
    Method(
        "tile_true_online",
        "tile_coding",
        TRUE_ONLINE,
        "tile coding, true online SARSA(λ)",
        {},
        GRIDS["tile_coding"],
    ),
    Method("rbf_sarsa", "rbf", SARSA, "RBF, SARSA(λ)", {}, GRIDS["rbf"]),
    Method("rbf_true_online", "rbf", TRUE_ONLINE, "RBF, true online SARSA(λ)", {}, GRIDS["rbf"]),
    Method(
        "rbf_lspi", "rbf", LSPI, "RBF, online LSPI", LSPI_FEATURES, _lspi_grid("rbf"), MOUNTAIN_CAR
    ),
    Method(
        "sc_true_online",
        "state_clustering",
        TRUE_ONLINE,
        "state clustering (okbc's), true online SARSA(λ), α÷φᵀφ",
        SC_SETTINGS,
        GRIDS["state_clustering"],
    ),
    Method(
        "sc_lspi",
        "state_clustering",
        LSPI,
        "state clustering (okbc's), online LSPI",
        {**SC_SETTINGS, **LSPI_FEATURES},
        _lspi_grid("state_clustering"),
        MOUNTAIN_CAR,
    ),
    # okbc's second online basis: its defaults everywhere (one setting, chosen in development
    # on tuning seeds), and tuned per task as every rival is
    Method(
        "oc_true_online",
        "optimistic_clustering",
        TRUE_ONLINE,
        "optimistic state clustering (okbc's), true online SARSA(λ), α÷φᵀφ, its defaults",
        {},
        {},
        defaults_of="oc_tuned_true_online",
    ),
    Method(
        "oc_tuned_true_online",
        "optimistic_clustering",
        TRUE_ONLINE,
        "optimistic state clustering (okbc's), true online SARSA(λ), α÷φᵀφ, tuned",
        {},
        GRIDS["optimistic_clustering"],
    ),
)


# The field's online bases: (key prefix, basis, title, fixed settings, family: the key of its
# grid in GRIDS), each with both SARSA learners everywhere and online LSPI where it runs.
FIELD_BASES = (
    ("ifdd", "ifdd", "iFDD+", IFDD_SETTINGS, "ifdd"),
    ("atc", "adaptive_tiles", "adaptive tile coding", {}, "adaptive_tiles"),
    ("local_gaussians", "state_clustering", "local Gaussians (rlpy's)", LOCAL_GAUSSIANS,
     "local_gaussians"),
)  # fmt: skip


def field_methods(key: str, basis: str, title: str, fixed: dict, grid: str) -> tuple:
    normalized = {**fixed, "normalize_alpha": True}
    binary = basis != "state_clustering"  # SARSA(λ) with replacing traces, as tile coding's
    sarsa_settings = {**normalized, "traces": "replacing"} if binary else normalized
    sarsa = "SARSA(λ), " + ("replacing traces, " if binary else "") + "α÷φᵀφ"
    true_online = "true online SARSA(λ), α÷φᵀφ"
    return (
        Method(
            f"{key}_sarsa",
            basis,
            SARSA,
            f"{title}, {sarsa}",
            sarsa_settings,
            GRIDS[grid],
            family=grid,
        ),
        Method(
            f"{key}_true_online",
            basis,
            TRUE_ONLINE,
            f"{title}, {true_online}",
            normalized,
            GRIDS[grid],
            family=grid,
        ),
        Method(
            f"{key}_lspi",
            basis,
            LSPI,
            f"{title}, online LSPI",
            {**fixed, **LSPI_FEATURES},
            _lspi_grid(grid),
            MOUNTAIN_CAR,
            family=grid,
        ),
    )


# Local Gaussians with SARSA(λ) left out, as state clustering's is: in 4-d rlpy's
# max_similarity of 0.9 makes thousands of centres, 10-25 s per Acrobot run.
METHODS += tuple(
    m for field in FIELD_BASES for m in field_methods(*field) if m.key != "local_gaussians_sarsa"
)


def defaults_row(m: Method) -> Method:
    """``m`` without its grid: its fixed settings (what makes it the method, such as the 2009
    agent's unscaled step) and its basis's and learner's defaults for the rest."""
    return dataclasses.replace(
        m, key=f"{m.key}_defaults", title=f"{m.title}: defaults", grid={}, defaults_of=m.key,
        ranked=False,
    )  # fmt: skip


# What a user gets without tuning: every tuned method's defaults, beside it (optimistic state
# clustering's are a ranked method of their own above).
METHODS += tuple(
    defaults_row(m)
    for m in METHODS
    if m.tuned and not any(other.defaults_of == m.key for other in METHODS)
)


# okbc's recommended agent: one setting, none chosen (okbc.make_agent, its own family).
MAKE_AGENT = Method(
    "make_agent", "auto", SARSA, "okbc.make_agent (no setting)", {}, {}, family="make_agent"
)
METHODS += (MAKE_AGENT,)


# The aggregate's 0 on every task: a uniform random policy (epsilon = 1 picks every action
# uniformly; what it learns meanwhile never acts), scored as every method is, on the same seeds.
RANDOM_POLICY = Method(
    "random_policy",
    "tile_coding",
    SARSA,
    "uniform random policy",
    {"epsilon": 1.0, "traces": "replacing"},
    {},
    ranked=False,
)


# The online bases side by side (BENCHMARK.md's section), by family: the paper's, okbc's, the
# field's.
ONLINE_BASES = {
    "kernel_clustering": "kernel clustering (the paper's)",
    "state_clustering": "state clustering (okbc's)",
    "optimistic_clustering": "optimistic state clustering (okbc's)",
    **{family: title for _, _, title, _, family in FIELD_BASES},
}


# okbc's newest basis, whose methods the report compares with the best of every other family
NEW_BASIS = "optimistic_clustering"


# Runs that shaped a method beyond its grid, which the report states.
DEVELOPMENT = (
    "iFDD+'s grid (its two thresholds and 10 bins) and adaptive tile coding's two patience "
    "values were chosen from 214 and 54 development runs with true online SARSA(λ) on seeds "
    "7000-7002 (adaptive tile coding's with okbc's earlier split rule; it now runs Whiteson et "
    "al.'s, whose trigger, choice of tile and halves were compared with it in 80 runs on seeds "
    "7000-7004), the local Gaussians' two resolutions from 24, state clustering's design "
    "from about 500 tuning-seed runs (online_basis/first-attempt.md), optimistic state "
    "clustering's design and defaults from 1,170 (online_basis/second-attempt.md), and online "
    "LSPI's relearning window "
    "(its default, used by every online LSPI row) from about 400 runs with kernel clustering "
    "and 40 with the other online bases on Mountain Car (RL-Glue), on agent seeds 0-15 and "
    "7000-7006, against the grid's runs per method, and okbc.make_agent's ingredients from "
    "about 150 runs of it (and 50 of references, to see that okbc's own tasks are learnable) "
    "on seeds 7000-7001 of the any-task suite's tasks; the verdicts here count only the "
    "grid's runs"
)
# Per method key, else per family: what its row says of that development.
DEVELOPED = {
    "state_clustering": "its design: about 500 tuning-seed runs",
    "optimistic_clustering": "its design and defaults: 1,170 tuning-seed runs",
    "ifdd": "its grid: 214 runs",
    "adaptive_tiles": "its grid: 54 runs",
    "local_gaussians": "its grid: 24 runs",
    "kc_lspi": "LSPI's relearning: about 400 runs",
    "make_agent": "its design: about 150 runs of it and 50 of references on seeds 7000-7001",
}


NOT_RUN = (
    "online LSPI on Acrobot and Cart-Pole (its O(n²) per step: their Fourier O(3) has 768 "
    "features and RBF 5 per dimension 1,875, 2-60 ms per step) and with tile coding anywhere "
    "(8 tilings have 840-2,376 features on Mountain Car)"
)


# Sutton & Barto (2018), Fig. 12.10: Sarsa(lambda) with replacing traces, 8 tilings of 8x8,
# w = 0, epsilon = 0; mean steps over the first 50 episodes, about 178 at best
# (lambda about 0.9-0.96, alpha x 8 about 1.15-1.3).
SUTTON_BARTO = Method(
    "sutton_barto_check",
    "tile_coding",
    SARSA,
    "tile coding 8×8, SARSA(λ) replacing, α = 1.2 ÷ 8, λ = 0.9 (Sutton & Barto's)",
    {"traces": "replacing", "alpha": 1.2, "lam": 0.9, "n_tiles": 8, "n_tilings": 8},
    {},
    ("mountain_car_sb",),
)


SUTTON_BARTO_FIRST_50 = 178.0


PAPER_METHOD = "kc_sarsa"


@dataclasses.dataclass(frozen=True)
class Suite:
    """What a benchmark runs: tasks, methods, a protocol, the external check, and the random
    policy whose score is every task's 0."""

    protocol: Protocol
    tasks: tuple[Task, ...] = TASKS
    methods: tuple[Method, ...] = METHODS
    check: Method | None = SUTTON_BARTO
    random_policy: Method = RANDOM_POLICY

    def __post_init__(self) -> None:
        budgets = {m.key: len(self.protocol.grid(m)) for m in self.methods if m.tuned}
        if len(set(budgets.values())) > 1:
            raise ValueError(f"every tuned method needs the same tuning budget, got {budgets}")

    @property
    def budget(self) -> int:
        """Settings tried per tuned method (one, its defaults, per untuned method)."""
        return len(self.protocol.grid(next(m for m in self.methods if m.tuned)))

    @property
    def references(self) -> tuple[str, ...]:
        """The methods whose best per task is that task's 1: every tuned one (every family x
        learner with the benchmark's grid), so a method added untuned, or failing, moves no
        method's score."""
        return tuple(m.key for m in self.methods if m.tuned)

    def pairs(self, methods=None) -> list[tuple[Task, Method]]:
        """(task, method) for every method that runs on the task."""
        methods = self.methods if methods is None else methods
        return [(t, m) for t in self.tasks for m in methods if m.tasks is None or t.key in m.tasks]

    def task(self, key: str) -> Task:
        return next(t for t in self.tasks if t.key == key)

    def method(self, key: str) -> Method:
        known = (*self.methods, self.check, self.random_policy)
        return next(m for m in known if m is not None and m.key == key)

    def definition(self) -> dict[str, Any]:
        """What a benchmark folder is for: nothing beyond being one. Every unit is keyed by
        its content (task, method, setting, seed, run) and sealed with the code that made it,
        so one folder serves any suite and protocol: each reuses the units they share (20
        report runs are the first 20 of 50) and runs the rest."""
        return {}


def experiment(
    task: Task, m: Method, setting: dict, runs: int, seed: int, protocol: Protocol
) -> Experiment:
    episodes = min(task.episodes, protocol.max_episodes or task.episodes)
    settings = {**task.settings, **task.basis_settings.get(m.basis, {}), **m.settings, **setting}
    return Experiment(
        task=task.task,
        basis=m.basis,
        learner=m.learner,
        variant=task.variant,
        settings=settings,
        episodes=episodes,
        runs=runs,
        seed=seed,
        label=m.title,
    )


def units_of(exp: Experiment) -> list[Unit]:
    return [Unit(exp, run) for run in range(exp.runs)]
