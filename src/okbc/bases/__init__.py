"""Bases: features phi(s, a) for linear Q-functions (the contract: :mod:`okbc.bases.base`)."""

from okbc._registry import BASES  # the registry the CLI, configs, okbc info and tests read
from okbc.bases.adaptive_tiles import AdaptiveTiles
from okbc.bases.base import Basis, FixedBasis, UnitBasis
from okbc.bases.fourier import Fourier
from okbc.bases.ifdd import IFDD
from okbc.bases.kernel_clustering import KernelClustering
from okbc.bases.optimistic_clustering import OptimisticClustering
from okbc.bases.rbf import RBF
from okbc.bases.state_clustering import StateClustering
from okbc.bases.tile_coding import TileCoding

__all__ = [
    "BASES",
    "IFDD",
    "RBF",
    "AdaptiveTiles",
    "Basis",
    "FixedBasis",
    "Fourier",
    "KernelClustering",
    "OptimisticClustering",
    "StateClustering",
    "TileCoding",
    "UnitBasis",
]
