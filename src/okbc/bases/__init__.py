"""Bases: features phi(s, a) for linear Q-functions (the contract: :mod:`okbc.bases.base`)."""

from okbc.bases.base import Basis
from okbc.bases.fourier import Fourier
from okbc.bases.kernel_clustering import KernelClustering

BASES: dict[str, type[Basis]] = {"kernel_clustering": KernelClustering, "fourier": Fourier}

__all__ = ["BASES", "Basis", "Fourier", "KernelClustering"]
