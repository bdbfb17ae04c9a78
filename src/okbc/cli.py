"""The ``okbc`` command: a thin layer over :mod:`okbc.experiments` and :mod:`okbc.figures`."""

from __future__ import annotations

import argparse
import errno
import inspect
import os
import re
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np
from gymnasium.error import Error as GymnasiumError

# Only what parsing needs is imported here; each command imports the rest (scipy, matplotlib,
# the runner), so that `okbc --help` and argument errors answer at once.
from okbc._io import DisplayStream, read_toml
from okbc._registry import (
    AUTO,
    BASES,
    DEFAULT_LEARNER,
    ENV_IDS,
    LEARNERS,
    RLGLUE_MAX_STEPS,
    TASKS,
    VARIANTS,
)
from okbc.validation import check_int

if TYPE_CHECKING:
    from okbc.experiments.config import Experiment

SUITES = ("benchmark", "any-task")  # okbc benchmark --suite
# The experiment's fields that a config file or a flag may set (settings go in [settings]):
# Experiment's, less settings (tested; named here so that parsing imports no learner).
EXPERIMENT_KEYS = ("task", "basis", "learner", "variant", "episodes", "runs", "seed", "label")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.command(args)
    except BrokenPipeError:  # `okbc info | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # for the exit's flush
        return 128 + signal.SIGPIPE
    except OSError as exc:
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        parser.exit(2, f"okbc: error: {exc}\n" + (DISK_FULL if full else ""))
    except (ValueError, TypeError, ImportError) as exc:
        parser.exit(2, f"okbc: error: {exc}\n")
    except GymnasiumError as exc:  # an env that cannot be made: a missing extra (Box2D), ...
        parser.exit(2, f"okbc: error: {type(exc).__name__}: {exc}\n")
    except RuntimeError as exc:
        from okbc.experiments.runner import UnfinishedResultsError

        if not isinstance(exc, UnfinishedResultsError):
            raise
        parser.exit(2, f"okbc: error: {exc}\n")
    except KeyboardInterrupt:
        parser.exit(130, INTERRUPTED)
    except SystemError as exc:  # a Ctrl-C inside numba-compiled code arrives wrapped in this
        if not _interrupted(exc):
            raise
        parser.exit(130, INTERRUPTED)


DISK_FULL = (
    "okbc: every run and unit that finished before the disk filled is kept, and the file "
    "named above was left as it was; free some space and run the same command again to "
    "resume\n"
)
INTERRUPTED = "okbc: interrupted; finished runs are saved: run the same command again to resume\n"


def _interrupted(exc: BaseException | None) -> bool:
    """Whether ``exc`` is, or was caused by, a KeyboardInterrupt."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="okbc",
        description="Online basis construction for reinforcement learning (Tziortziotis & "
        "Blekas 2012): run experiments, draw figures, reproduce the paper.",
    )
    commands = parser.add_subparsers(title="commands", required=True, metavar="COMMAND")

    run = commands.add_parser(
        "run",
        help="run an experiment (resumes an interrupted one)",
        description="Run `runs` independent runs of `episodes` episodes "
        "into --out; run again to resume.",
    )
    run.add_argument(
        "--config",
        type=Path,
        help=f"TOML file: {', '.join(EXPERIMENT_KEYS)} and a [settings] table; flags override it",
    )
    run.add_argument("--task", choices=sorted(TASKS))
    run.add_argument(
        "--variant", choices=VARIANTS, help="default: rlglue, or the task's one variant"
    )
    run.add_argument(
        "--env",
        metavar="GYM_ID",
        help="any registered Gymnasium id, okbc's or another package's, instead of --task "
        "(default basis: auto)",
    )
    run.add_argument(
        "--basis",
        choices=[*sorted(BASES), AUTO],
        help="default: kernel_clustering with --task, auto (okbc.make_agent's agent) with --env",
    )
    run.add_argument("--learner", choices=sorted(LEARNERS), help=f"default: {DEFAULT_LEARNER}")
    run.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a task, basis or learner setting (see `okbc info`); repeatable",
    )
    run.add_argument("--episodes", type=int)
    run.add_argument("--runs", type=int)
    run.add_argument("--seed", type=int)
    run.add_argument("--label", help="the method's name in figures")
    run.add_argument("--out", type=Path, help="results folder (default: results/<name>)")
    run.add_argument("--workers", type=int, help="processes (default: all cores)")
    _quiet(run)
    run.set_defaults(command=cmd_run)

    plot = commands.add_parser(
        "plot",
        help="draw figures from result folders",
        description="Learning curves and basis sizes of the given "
        "experiments (one panel per task), and Mountain Car's clusters.",
    )
    plot.add_argument("folders", nargs="+", type=Path, metavar="DIR")
    plot.add_argument("--out", type=Path, help="figures folder (default: DIR/figures of the first)")
    plot.add_argument(
        "--smooth", type=int, default=1, help="moving-average window in episodes, >= 1"
    )
    plot.set_defaults(command=cmd_plot)

    reproduce = _study(
        commands,
        "reproduce",
        "the paper's Figure 1 and its claims",
        "Run the paper's experiment and write REPORT.md and figures; --full adds the "
        "sensitivity study and each method at its best setting.",
        "REPORT.md",
    )
    reproduce.set_defaults(command=cmd_reproduce)

    bench = _study(
        commands,
        "benchmark",
        "every basis x learner, tuned alike, ranked",
        "Tune every method with the same budget on tuning seeds, run the chosen settings on "
        "report seeds, and write BENCHMARK.md, BENCHMARK.json and figures. The default is a "
        "short check (about 5 minutes); --full is the study. Run again to resume.",
        "BENCHMARK.md",
    )
    bench.add_argument(
        "--suite",
        choices=SUITES,
        default=SUITES[0],
        help="the benchmark's (default), or any-task: okbc.make_agent against every method "
        "tuned per task, on 13 tasks (ANY_TASK.md)",
    )
    bench.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run the units on this Dask scheduler (pip install 'okbc[dask]')",
    )
    bench.set_defaults(command=cmd_benchmark)

    sweep = commands.add_parser(
        "sweep",
        help="settings x seeds, locally or on a Dask cluster",
        description="Run every (setting, seed) work unit of a sweep "
        "file into --out; run again to complete an interrupted sweep. "
        "The file's format: okbc.experiments.sweep's docstring.",
    )
    sweep.add_argument("config", type=Path, metavar="CONFIG.toml")
    sweep.add_argument("--out", type=Path, help="results folder (default: results/<file name>)")
    sweep.add_argument("--workers", type=int, help="local processes (default: all cores)")
    sweep.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run the units on this Dask scheduler (pip install 'okbc[dask]')",
    )
    _quiet(sweep)
    sweep.set_defaults(command=cmd_sweep)

    info = commands.add_parser(
        "info", help="tasks, bases, learners and their settings with defaults"
    )
    info.set_defaults(command=cmd_info)

    cache = commands.add_parser(
        "cache",
        help="where okbc's compile cache is and how much of it is stale; prune or clear it",
        description="okbc's compiled kernels are cached on disk (numba's cache: __pycache__ "
        "beside okbc's modules, or NUMBA_CACHE_DIR). Each okbc version or edit compiles its "
        "episodes afresh and leaves the old ones behind: they are stale.",
    )
    what = cache.add_mutually_exclusive_group()
    what.add_argument("--prune", action="store_true", help="delete the stale entries")
    what.add_argument(
        "--clear",
        action="store_true",
        help="delete every entry (the next run compiles everything again: minutes)",
    )
    cache.set_defaults(command=cmd_cache)

    archive = commands.add_parser(
        "archive",
        help="a sweep's or benchmark's finished units as archives to commit or copy, and back",
        description="pack adds a part to ARCHIVE holding the units of RESULTS that earlier "
        "parts lack (a running command's folder may be packed: only finished units are read); "
        "unpack restores every part into RESULTS, which the same sweep or benchmark command "
        "then resumes from. Files RESULTS has are never replaced.",
    )
    action = archive.add_subparsers(title="actions", required=True, metavar="ACTION")
    pack = action.add_parser("pack", help="add the new units of RESULTS to ARCHIVE")
    pack.add_argument(
        "results", type=Path, metavar="RESULTS", help="a sweep's or benchmark's results folder"
    )
    pack.add_argument(
        "archive",
        type=Path,
        metavar="ARCHIVE",
        help="a folder of archive parts (part-001.tar.xz and its manifest, ...)",
    )
    _quiet(pack)
    pack.set_defaults(command=cmd_archive_pack)
    unpack = action.add_parser("unpack", help="restore ARCHIVE into RESULTS")
    unpack.add_argument(
        "archive",
        type=Path,
        metavar="ARCHIVE",
        help="a folder of archive parts (part-001.tar.xz and its manifest, ...)",
    )
    unpack.add_argument(
        "results", type=Path, metavar="RESULTS", help="a sweep's or benchmark's results folder"
    )
    _quiet(unpack)
    unpack.set_defaults(command=cmd_archive_unpack)
    return parser


def _study(
    commands, name: str, help: str, description: str, report: str
) -> argparse.ArgumentParser:
    """A study's command: --full, --out, --report and --workers."""
    study = commands.add_parser(name, help=help, description=description)
    study.add_argument("--full", action="store_true")
    study.add_argument("--out", type=Path, help=f"results folder (default: results/{name}[-full])")
    study.add_argument(
        "--report", type=Path, help=f"where {report} and figures/ go (default: --out)"
    )
    study.add_argument("--workers", type=int, help="local processes (default: all cores)")
    _quiet(study)
    return study


def _quiet(command) -> None:
    command.add_argument(
        "--quiet", action="store_true", help="no progress display (errors and results only)"
    )


def _stream(args: argparse.Namespace) -> TextIO | None:
    """Where progress goes: stderr, or nowhere with --quiet."""
    return None if args.quiet else DisplayStream(sys.stderr)  # a display never fails the work


def experiment_from_args(args: argparse.Namespace) -> Experiment:
    from okbc.experiments.config import Experiment, parse_assignments

    config: dict = {}
    if args.config is not None:
        config = read_toml(args.config)
        unknown = sorted(set(config) - {*EXPERIMENT_KEYS, "settings"})
        if unknown:
            raise ValueError(
                f"{args.config}: unknown key {unknown[0]!r}; allowed: "
                f"{', '.join((*EXPERIMENT_KEYS, 'settings'))}"
            )
    for key in EXPERIMENT_KEYS:
        if getattr(args, key) is not None:
            config[key] = getattr(args, key)
    config["settings"] = {**config.get("settings", {}), **parse_assignments(args.settings)}
    if args.env is not None:
        if args.task is not None or args.variant is not None:
            raise ValueError(
                "--env names the task and its variant: give it without --task or --variant"
            )
        own = {env_id: key for key, env_id in ENV_IDS.items()}
        config["task"], variant = own.get(args.env, (args.env, None))
        config["variant"] = variant
        config.setdefault("basis", AUTO)
    if "task" not in config:
        raise ValueError("no task: give --task, --env or a config file with task = ...")
    config.setdefault("basis", "kernel_clustering")
    return Experiment.from_dict(config)


def cmd_run(args: argparse.Namespace) -> int:
    exp = experiment_from_args(args)  # refused here, before any work, if anything is off
    from okbc.experiments.results import Results
    from okbc.experiments.runner import run_experiment
    from okbc.experiments.sweep import FINAL_EPISODES

    out = args.out or Path("results") / exp.name
    records = run_experiment(exp, out, args.workers, _stream(args))
    result = Results(exp, records, out, {})  # no second read
    steps = result.scored()  # a diverged run's missing episodes count as failures
    diverged = (
        f"; {result.diverged_runs} of {steps.shape[0]} runs diverged (counted as failures "
        f"at {result.failure_steps:,.0f} steps per episode)"
        if result.diverged_runs
        else ""
    )
    window = min(FINAL_EPISODES, exp.episodes)
    returns = result.records["return"]
    whole = ~np.isnan(returns).any(axis=1)  # a diverged run's return has no failure value
    returned = (
        f"; mean return per episode {returns[whole].mean():,.1f}, last {window} "
        f"{returns[whole, -window:].mean():,.1f}"
        + (f" (the {whole.sum()} runs that did not diverge)" if not whole.all() else "")
        if whole.any()
        else ""
    )
    print(
        f"{exp.name}: mean steps per episode {steps.mean():,.1f}, last {window} episodes "
        f"{steps[:, -window:].mean():,.1f} over {steps.shape[0]} runs{diverged}{returned}; "
        f"results in {out}"
    )
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from okbc.experiments.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.config)  # refused here, before any work, if anything is off
    out = args.out or Path("results") / args.config.stem
    summary = run_sweep(sweep, out, args.workers, args.scheduler, _stream(args))
    print(f"{len(sweep.units())} units done; summary in {summary}")
    return 0


def plot_sweep(folder: Path, out: Path) -> list[Path]:
    from okbc import figures
    from okbc.experiments.sweep import FINAL_EPISODES, load_sweep_folder, sensitivity_table

    sweep, rows = load_sweep_folder(folder)
    written = []
    final = f"last {min(FINAL_EPISODES, sweep.units()[0].experiment.episodes)} episodes"
    for score, what in (("mean_steps", "all episodes"), ("final_steps", final)):
        table = sensitivity_table(sweep, rows, score)
        written += figures.sensitivity(
            table,
            out / f"sensitivity_{score}",
            ylabel=f"mean steps per episode ({what})",
            title=f"{folder.name}: mean over {sweep.seeds} seeds, 95% confidence intervals",
        )
    return written


def cmd_plot(args: argparse.Namespace) -> int:
    from okbc import figures
    from okbc.experiments.results import load_results
    from okbc.experiments.runner import agent_file

    check_int("--smooth", args.smooth, 1)
    out = args.out or args.folders[0] / "figures"
    sweeps = [f for f in args.folders if (f / "sweep.json").exists()]
    written = [path for folder in sweeps for path in plot_sweep(folder, out)]
    results = [load_results(folder) for folder in args.folders if folder not in sweeps]
    if not results:
        print("\n".join(str(p) for p in written))
        return 0
    written += figures.learning_curves(results, out / "learning_curves", window=args.smooth)
    written += figures.basis_sizes(results, out / "basis_size")
    for result in results:
        exp = result.experiment
        if exp.task == "mountain_car" and hasattr(BASES.get(exp.basis), "centroids"):
            agent = agent_file(result.folder, 0)
            written += figures.mountain_car_clusters(agent, out / f"clusters-{result.folder.name}")
    print("\n".join(str(p) for p in written))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from okbc.experiments.reproduce import reproduce

    out = args.out or Path("results") / ("reproduce-full" if args.full else "reproduce")
    reproduce(out, args.report, full=args.full, workers=args.workers, stream=_stream(args))
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from okbc.experiments.benchmark import any_task, benchmark

    name = "benchmark" if args.suite == SUITES[0] else args.suite
    out = args.out or Path("results") / (f"{name}-full" if args.full else name)
    if args.suite == SUITES[0]:
        benchmark(out, args.report, args.full, args.workers, args.scheduler, _stream(args))
    else:
        suite = any_task.suite(args.full)
        benchmark(
            out, args.report, args.full, args.workers, args.scheduler, _stream(args), suite,
            any_task.write_report,
        )  # fmt: skip
    return 0


def parameter_docs(cls) -> dict[str, str]:
    """name -> first sentence of its description, from the numpydoc "Parameters" sections of
    the class and its bases."""
    docs, name = {}, None
    lines = [
        line
        for c in reversed(cls.__mro__)
        for line in (inspect.getdoc(c) or "").splitlines()
        if c.__module__.startswith("okbc")
    ]
    for line in lines:
        match = re.match(r"^(\w+) : ", line)
        if match:
            name = match.group(1)
            docs[name] = ""
        elif name and line.startswith("    "):
            docs[name] = (docs[name] + " " + line.strip()).strip()
    return {k: re.split(r"\.\s+(?=[A-Z`])", v)[0].rstrip(".") for k, v in docs.items()}


def _describe_parameters(cls) -> list[str]:
    from okbc.experiments.config import TIME_LIMIT, TIME_LIMIT_HELP, parameters

    docs = {TIME_LIMIT: TIME_LIMIT_HELP, **parameter_docs(cls)}
    lines = []
    for name, default in parameters(cls).items():
        meaning = docs.get(name, "")
        lines.append(f"    {name} = {default!r}" + (f"  -- {meaning}" if meaning else ""))
    return lines


def cmd_info(args: argparse.Namespace) -> int:
    lines = [f"Tasks (--task), variants (--variant): {' | '.join(VARIANTS)}"]
    for task, cls in TASKS.items():
        ids = ", ".join(ENV_IDS[task, v] for v in cls.variants)
        summary = inspect.getdoc(sys.modules[cls.__module__]).splitlines()[0]
        lines.append(f"  {task}: {summary}")
        lines.append(f"    ids: {ids}")
        lines += _describe_parameters(cls)
        lines.append(
            f"    (experiments use the registered ids: the RL-Glue ones cap episodes at "
            f"{RLGLUE_MAX_STEPS:,} steps)"
        )
        if cls.state_bounds is not None:
            lines.append(f"    (state_bounds default in experiments: {cls.state_bounds})")
    lines.append("\nBases (--basis), settings for --set:")
    for name, cls in BASES.items():
        lines.append(f"  {name}: {inspect.getdoc(cls).splitlines()[0]}")
        lines += _describe_parameters(cls)
    lines.append(
        f"  {AUTO}: okbc.make_agent's agent (optimistic state clustering, SARSA(lambda), every "
        "setting from the task): no basis or learner setting"
    )
    lines.append(f"\nLearners (--learner, default {DEFAULT_LEARNER}), settings for --set:")
    for name, cls in LEARNERS.items():
        lines.append(f"  {name}: {inspect.getdoc(cls).splitlines()[0]}")
        lines += _describe_parameters(cls)
    print("\n".join(lines))
    return 0


def cmd_cache(args: argparse.Namespace) -> int:
    from okbc import compile_cache

    def amount(paths: list[Path], size: int) -> str:
        return f"{len(paths):,} file{'' if len(paths) == 1 else 's'}, {size / 2**20:,.1f} MB"

    files = compile_cache.cache_files()
    folders = ", ".join(str(f) for f in files.folders) or "none yet"
    lines = [
        f"okbc's compile cache: {folders}",
        f"  in use: {amount(files.in_use, compile_cache.size(files.in_use))}",
        f"  stale:  {amount(files.stale, compile_cache.size(files.stale))} (other okbc versions' "
        "or Pythons', and episodes of bases or learners of your own)",
    ]
    if args.prune or args.clear:
        gone = files.stale + (files.in_use if args.clear else [])
        lines.append(f"deleted {amount(gone, compile_cache.remove(gone))}")
    print("\n".join(lines))
    return 0


def cmd_archive_pack(args: argparse.Namespace) -> int:
    from okbc.experiments import archive

    part = archive.pack(args.results, args.archive, _stream(args))
    if part is None:
        print(f"{args.archive} already holds every finished unit of {args.results}")
        return 0
    units = sum(archive.is_seal(name) for name in part.files)
    size = part.path.stat().st_size / 2**20
    print(f"{part.path}: {units:,} units, {len(part.files):,} files, {size:,.1f} MB")
    return 0


def cmd_archive_unpack(args: argparse.Namespace) -> int:
    from okbc.experiments import archive

    done = archive.unpack(args.archive, args.results, _stream(args))
    lines = [f"{args.results}: {done.written:,} files restored, {done.kept:,} there already"]
    if done.other_code:
        lines.append(
            f"{done.other_code:,} of its {done.units:,} units were made by other okbc code "
            "(another version, or edited learning code): the command that reads them will run "
            "them again"
        )
    if done.differing:
        lines.append(
            f"{len(done.differing):,} files differ from the archive's and were left as they "
            f"are (the command that reads them checks each): {', '.join(done.differing[:5])}"
            + (" ..." if len(done.differing) > 5 else "")
        )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
