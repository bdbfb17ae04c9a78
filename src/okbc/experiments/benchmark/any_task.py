"""The any-task suite: ``okbc.make_agent``, with no setting, against every method tuned per task,
on the benchmark's tasks and on tasks none of okbc's methods was developed on
(``okbc benchmark --suite any-task``; ANY_TASK.md and ANY_TASK.json).

**Tasks** (:data:`TASKS`): the benchmark's five; Gymnasium's CartPole-v1 (unbounded velocities,
+1 a step), MountainCar-v0 with a 5,000-step limit and Acrobot-v1 (its 6-d observation);
Acrobot (RL-Glue) with rewards times 100 and the pendulum with rewards shifted by +17 a step
(every reward positive: a shift, not a scaling, since its rewards are not constant);
okbc's own Puddle World (a return that is not a step count), discrete pendulum (a regulation)
and Navigation among 6 coordinates, 4 of them drifting noise. Every task is scored by its
return per episode (higher is better), over all episodes; a diverged run's missing episodes
count as the task's worst return.

**Methods**: every tuned method of the benchmark (each family x learner, the benchmark's grid
and tuning budget, tuned on this task's own tuning seeds: the references), ``make_agent`` (one
setting, none chosen), make_agent with each ingredient removed (the ablation, unranked), and
the uniform random policy. Per task, 0 is the random policy's mean and 1 the best reference's
(:func:`okbc.experiments.benchmark.rows.task_ends`); make_agent's normalised score has a
bootstrap interval over its report runs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

import okbc
from okbc._io import atomic_write_text
from okbc.agents.recommended import ABLATIONS
from okbc.envs.pendulum import MAX_SPEED, TORQUES
from okbc.envs.puddle_world import PUDDLE_COST, PUDDLE_RADIUS
from okbc.experiments.benchmark.protocol import (
    DEVELOPED,
    HASHED_TILES,
    MAKE_AGENT,
    METHODS,
    RANDOM_POLICY,
    REPORT_SEED,
    SARSA,
    TUNING_SEED,
    Method,
    Protocol,
    Suite,
    Task,
)
from okbc.experiments.benchmark.protocol import TASKS as BENCHMARK_TASKS
from okbc.experiments.benchmark.report import _wall_time_text, setting_text
from okbc.experiments.benchmark.rows import normalised, task_ends
from okbc.experiments.runner import source_revision
from okbc.experiments.statistics import decimals_for, interval_text, iqm, mean_interval

GOAL = 0.9  # make_agent's normalised score the issue asks for on every task
RLGLUE_CAP = 10_000  # okbc.envs.RLGLUE_MAX_STEPS, the RL-Glue tasks' step cap
WORST_PENDULUM_STEP = -(np.pi**2 + 0.1 * MAX_SPEED**2 + 0.001 * max(TORQUES) ** 2)
# Pendulum's rewards lie in [WORST_PENDULUM_STEP, 0]: shifted past its worst, all are positive, so
# that Q = 0 is pessimistic everywhere. It has no terminal state, so a shift keeps every policy's
# ranking (unlike a constant reward per step shifted, which only scales, or changes the task).
PENDULUM_SHIFT = 17.0
WORST_PUDDLE_STEP = -1.0 - PUDDLE_COST * 2 * PUDDLE_RADIUS  # in both puddles at their axes


def _by_return(task: Task, failure_return: float) -> Task:
    """A benchmark task scored by its return, tuned on itself."""
    return dataclasses.replace(task, score="return", failure_return=failure_return, tuned_on=None)


_BENCHMARK_FAILURES = {  # the worst return per episode: every step of the cap at its reward
    "mountain_car": -RLGLUE_CAP,
    "mountain_car_sb": -10_000.0,  # its time limit
    "acrobot": -RLGLUE_CAP,
    "cartpole_rlglue_reward": -1.0,  # 0 a step, -1 on failure
    "cartpole": 0.0,
}


TASKS = (
    *(_by_return(t, _BENCHMARK_FAILURES[t.key]) for t in BENCHMARK_TASKS),
    Task("cartpole_v1", "cartpole", "gymnasium", 100, {}, "CartPole-v1 (Gymnasium's)",
         HASHED_TILES, score="return", failure_return=0.0),
    Task("mountain_car_v0_5000", "mountain_car", "gymnasium", 100, {"time_limit": 5000},
         "MountainCar-v0 with a 5,000-step limit", score="return", failure_return=-5000.0),
    Task("acrobot_v1", "acrobot", "gymnasium", 60, {}, "Acrobot-v1 (Gymnasium's, 6-d)",
         HASHED_TILES, score="return", failure_return=-500.0),
    Task("acrobot_x100", "acrobot", "rlglue", 60, {"reward_scale": 100.0},
         "Acrobot (RL-Glue), rewards times 100", HASHED_TILES, score="return",
         failure_return=-100.0 * RLGLUE_CAP),
    Task("pendulum_plus_17", "pendulum", "okbc", 100, {"reward_shift": PENDULUM_SHIFT},
         f"Pendulum, rewards shifted by +{PENDULUM_SHIFT:g} a step (every one positive)",
         score="return", failure_return=200 * (WORST_PENDULUM_STEP + PENDULUM_SHIFT)),
    Task("puddle_world", "puddle_world", "okbc", 100, {}, "Puddle World (okbc's)",
         score="return", failure_return=1000 * WORST_PUDDLE_STEP),
    Task("pendulum", "pendulum", "okbc", 100, {}, "Pendulum swing-up, three torques (okbc's)",
         score="return", failure_return=200 * WORST_PENDULUM_STEP),
    Task("navigation_6d", "navigation", "okbc", 100, {},
         "Navigation, 2 of 6 coordinates moved (okbc's)",
         HASHED_TILES, score="return", failure_return=-1000.0),
)  # fmt: skip


ABLATION_METHODS = tuple(
    Method(f"make_agent_without_{k}", "auto", SARSA, f"make_agent, {why}", {"ablation": k}, {},
           ranked=False)
    for k, why in ABLATIONS.items()
)  # fmt: skip
# The references: every tuned method of the benchmark (its defaults rows are the benchmark's).
REFERENCES = tuple(m for m in METHODS if m.tuned)

ANY_TASK_FULL = Protocol("any-task", tuning_runs=10, report_runs=20)
ANY_TASK_SHORT = Protocol(
    "any-task-short", tuning_runs=2, report_runs=3, max_episodes=10, settings_per_method=2
)


def suite(full: bool) -> Suite:
    return Suite(
        ANY_TASK_FULL if full else ANY_TASK_SHORT,
        tasks=TASKS,
        methods=(*REFERENCES, MAKE_AGENT, *ABLATION_METHODS),
        check=None,
        random_policy=RANDOM_POLICY,
    )


def task_numbers(task: Task, results: dict, suite: Suite) -> dict:
    """Per task: the fixed ends, make_agent's and each ablation's normalised score with its
    bootstrap interval, every reference's chosen setting and score."""
    ends = task_ends(task, {"report": results}, suite)

    def scored(key: str) -> dict:
        values = results[task.key, key].per_run_mean()
        mean, ci = mean_interval(values)
        score, score_ci = mean_interval(normalised(values, ends))
        return {"mean": mean, "ci": list(ci), "normalised": score, "normalised_ci": list(score_ci)}

    agents = [MAKE_AGENT, *ABLATION_METHODS]
    return {
        "ends": ends,
        "agents": {m.key: scored(m.key) for m in agents if (task.key, m.key) in results},
        "references": {k: scored(k) for k in suite.references if (task.key, k) in results},
    }


SCORE_DIGITS = 2  # a normalised score's decimals: the goal is 0.9


def _return_text(*scored: dict) -> list[str]:
    """Mean returns with their intervals, in one precision: three significant digits of the
    largest (Cart-Pole with RL-Library's reward returns -1 to 0 a run, Mountain Car -10,000
    to -100)."""
    digits = decimals_for(*(v for s in scored for v in (s["mean"], *s["ci"])))
    return [interval_text(s["mean"], s["ci"], digits) for s in scored]


def scaled_scores(suite: Suite, numbers: dict) -> tuple[dict[str, float], list[str]]:
    """make_agent's normalised score on each task with a scale (a tuned reference better than
    random: elsewhere a score means nothing), and the tasks where it meets the goal: those
    only, so a task without a scale is never met."""
    score = {
        t.key: numbers[t.key]["agents"][MAKE_AGENT.key]["normalised"]
        for t in suite.tasks
        if numbers[t.key]["ends"]["ahead"]
    }
    return score, [key for key, value in score.items() if value >= GOAL]


def _result_text(suite: Suite, numbers: dict, score: dict[str, float], met: list[str]) -> str:
    """The Result line, from :func:`scaled_scores`."""
    text = f"**Result.** make_agent reaches the goal of {GOAL} (its mean normalised score) on "
    text += f"{len(met)} of {len(suite.tasks)} tasks; "
    if score:
        values = np.array(list(score.values()))
        text += (
            f"across the {len(score)} tasks with a scale its IQM normalised score is "
            f"{iqm(values):.2f}, its lowest {values.min():.2f}."
        )
    else:
        text += "no task has a scale."
    return text + _misses_text(suite, numbers, met)


def _misses_text(suite: Suite, numbers: dict, met: list[str]) -> str:
    """Each task where make_agent misses the goal, by how much (worst first), and each whose
    scale is undefined (no tuned method beats random there)."""
    missed = [
        (numbers[t.key]["agents"][MAKE_AGENT.key], t)
        for t in suite.tasks
        if t.key not in met and numbers[t.key]["ends"]["ahead"]
    ]
    parts = [
        f"{t.title} {interval_text(a['normalised'], a['normalised_ci'], SCORE_DIGITS)}, "
        f"{GOAL - a['normalised']:.{SCORE_DIGITS}f} short"
        for a, t in sorted(missed, key=lambda at: at[0]["normalised"])
    ]
    unscaled = [t.title for t in suite.tasks if not numbers[t.key]["ends"]["ahead"]]
    text = " Misses: " + "; ".join(parts) + "." if parts else ""
    if unscaled:
        text += (
            " No score is defined on " + ", ".join(unscaled) + ": no tuned reference does "
            "better than the random policy there, so the goal is not met."
        )
    return text


def write_report(
    report_dir: Path, suite: Suite, blocks: dict, chosen: dict, invocations: list, learning
) -> Path:
    """ANY_TASK.md and ANY_TASK.json into ``report_dir`` (``okbc benchmark``'s writer for this
    suite: the same arguments as the benchmark's)."""
    report_dir.mkdir(parents=True, exist_ok=True)
    results = blocks["report"]
    protocol = suite.protocol
    numbers = {t.key: task_numbers(t, results, suite) for t in suite.tasks}
    for t in suite.tasks:
        for key, row in numbers[t.key]["references"].items():
            row["chosen"] = chosen[t.key, key]["setting"]
    score, met = scaled_scores(suite, numbers)
    revision = source_revision()
    short = protocol != ANY_TASK_FULL
    lines = [
        "# okbc.make_agent on any task",
        "",
        *(
            [
                f"**This is the short check** ({protocol.report_runs} report runs, at most "
                f"{protocol.max_episodes} episodes): it checks that everything runs; its "
                "numbers are not evidence. `okbc benchmark --suite any-task --full` is the "
                "study.",
                "",
            ]
            if short
            else []
        ),
        f"Generated by okbc {okbc.__version__} at revision `{revision}`. "
        + _wall_time_text(invocations, suite.protocol.name),
        "",
        "**Protocol.** Every task scored by its mean return per episode over all episodes (the "
        "area under the learning curve), higher is better. References: every family x learner "
        f"of the benchmark, each its grid ({suite.budget} settings) tuned on "
        f"{protocol.tuning_runs} runs from seed {TUNING_SEED} on this task, the chosen setting "
        f"run {protocol.report_runs} times from seed {REPORT_SEED}. make_agent and its "
        "ablations: one setting each, no tuning (their tuning runs only measure them and "
        "count for nothing); make_agent's own development, counted as the benchmark counts "
        f"it: {DEVELOPED[MAKE_AGENT.key]} of this suite's tasks, seeds no report draws. "
        "Normalised: 0 = a uniform random policy's mean, 1 = the best "
        "reference's; intervals are bootstrap 95% (BCa) over per-run means. A diverged run's "
        "missing episodes count as the task's worst return.",
        "",
        _result_text(suite, numbers, score, met),
        "",
        "| task | make_agent: return | normalised | best reference (its setting) | random |",
        "|---|---|---|---|---|",
    ]
    for t in suite.tasks:
        n = numbers[t.key]
        agent, ends = n["agents"][MAKE_AGENT.key], n["ends"]
        best = n["references"][ends["best_method"]]
        lines.append(
            f"| {t.title} | {_return_text(agent)[0]} | "
            f"{interval_text(agent['normalised'], agent['normalised_ci'], SCORE_DIGITS)} | "
            f"{suite.method(ends['best_method']).title}: {ends['best']:,.1f} "
            f"({setting_text(best['chosen'])}) | {ends['random']:,.1f} |"
        )
    lines += [
        "",
        "## Ablation: each ingredient removed",
        "",
        "Normalised scores (the same ends); the ingredient is what the row's name removes.",
        "",
        "| task | "
        + " | ".join(m.title.removeprefix("make_agent, ") for m in ABLATION_METHODS)
        + " |",
        "|---|" + "---|" * len(ABLATION_METHODS),
    ]
    for t in suite.tasks:
        agents = numbers[t.key]["agents"]
        lines.append(
            f"| {t.title} | "
            + " | ".join(
                interval_text(
                    agents[m.key]["normalised"], agents[m.key]["normalised_ci"], SCORE_DIGITS
                )
                if m.key in agents
                else "-"
                for m in ABLATION_METHODS
            )
            + " |"
        )
    lines += ["", "## Every reference per task", ""]
    for t in suite.tasks:
        refs = numbers[t.key]["references"]
        lines += [
            f"### {t.title}",
            "",
            "| method | chosen | return | normalised |",
            "|---|---|---|---|",
        ]
        ranked = sorted(refs.items(), key=lambda kv: -kv[1]["mean"])
        texts = _return_text(*(row for _, row in ranked))
        for (key, row), text in zip(ranked, texts, strict=True):
            lines.append(
                f"| {suite.method(key).title} | {setting_text(row['chosen'])} | {text} | "
                f"{row['normalised']:.{SCORE_DIGITS}f} |"
            )
        lines.append("")
    path = report_dir / "ANY_TASK.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    data = {
        "revision": revision,
        "protocol": dataclasses.asdict(protocol),
        "goal": GOAL,
        "met": met,
        "iqm_normalised": float(iqm(np.array(list(score.values())))) if score else None,
        "tasks": numbers,
        "invocations": invocations,
    }
    atomic_write_text(report_dir / "ANY_TASK.json", json.dumps(data, indent=1) + "\n")
    return path
