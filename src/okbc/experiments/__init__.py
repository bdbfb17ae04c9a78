"""Experiments: runs of an agent on a task, in parallel, on disk and resumable."""

from okbc.experiments.config import Experiment
from okbc.experiments.results import Results, load_results
from okbc.experiments.runner import run_experiment

__all__ = ["Experiment", "Results", "load_results", "run_experiment"]
