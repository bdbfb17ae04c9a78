"""Bases: features phi(s, a) for linear Q-functions (the contract: :mod:`okbc.bases.base`)."""

from okbc.bases.adaptive_tiles import AdaptiveTiles
from okbc.bases.base import Basis, FixedBasis, UnitBasis
from okbc.bases.fourier import Fourier
from okbc.bases.ifdd import IFDD
from okbc.bases.kernel_clustering import KernelClustering
from okbc.bases.optimistic_clustering import OptimisticClustering
from okbc.bases.rbf import RBF
from okbc.bases.state_clustering import StateClustering
from okbc.bases.tile_coding import TileCoding

# The registry the CLI, configs, ``okbc info``, figures and contract tests read.
BASES: dict[str, type[Basis]] = {
    KernelClustering.name: KernelClustering,
    Fourier.name: Fourier,
    TileCoding.name: TileCoding,
    RBF.name: RBF,
    StateClustering.name: StateClustering,
    IFDD.name: IFDD,
    AdaptiveTiles.name: AdaptiveTiles,
    OptimisticClustering.name: OptimisticClustering,
}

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
