"""Bases: features phi(s, a) for linear Q-functions (the contract: :mod:`okbc.bases.base`)."""

from okbc.bases.base import Basis
from okbc.bases.fourier import Fourier
from okbc.bases.kernel_clustering import KernelClustering

# The registry the CLI, configs, ``okbc info``, figures and contract tests read.
BASES: dict[str, type[Basis]] = {cls.name: cls for cls in (KernelClustering, Fourier)}

__all__ = ["BASES", "Basis", "Fourier", "KernelClustering"]
