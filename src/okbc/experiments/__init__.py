"""Experiments: runs of an agent on a task, in parallel, on disk and resumable.

The names below are imported on first use (PEP 562), so that ``okbc.experiments.config``, which
the command line needs to parse its arguments, does not bring scipy and the runner with it.
"""

import importlib

_WHERE = {
    "Experiment": "okbc.experiments.config",
    "Results": "okbc.experiments.results",
    "load_results": "okbc.experiments.results",
    "run_experiment": "okbc.experiments.runner",
}

__all__ = ["Experiment", "Results", "load_results", "run_experiment"]


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f"module 'okbc.experiments' has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)
