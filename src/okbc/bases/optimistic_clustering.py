"""Optimistic state clustering: okbc's state clustering with a prior at Q = 0, one setting for
every task.

:class:`~okbc.bases.state_clustering.StateClustering` needed a per-task regime: raw kernels,
whose zero weights make unvisited states look better than visited ones (the optimism Mountain
Car's greedy agent explores with), or normalised kernels, whose new centres inherit their
neighbours' values (the continuity Acrobot and Cart-Pole need). This basis is normalised
kernels with a prior of kernel mass m0 at Q = 0 beside the centres:

    Q(s, a) = sum_j w_{j,a} K_j(s) / (m0 + sum_j K_j(s))

Where no centre covers s, Q is 0 (optimistic when rewards are below 0); where centres cover it
with a mass well above m0, Q is their weighted mean; in between the optimism fades as visits add
centres. Its ingredients, each a StateClustering option (the evidence:
``docs/results/online_basis/second-attempt.md``, tuning seeds only):

* ``prior_mass`` = 2: without it (m0 = 0) the normalised kernels lose Mountain Car (AUC
  159-1,239 over the benchmark's α grid); with it one setting serves all three tasks;
* ``k_min`` = 0.8: denser centres than state clustering's 0.5 (a visited state further than
  0.67 widths from every centre becomes one), which raised Cart-Pole's AUC from about 560
  to 620-680 at no cost elsewhere;
* one level of width 0.05, normalised, new weights Q(s, a) (Q stays continuous where a centre
  is created), centres that stay where they were created;
* the learner's α ÷ φᵀφ with α = 0.25 (the default step below), so an update moves Q(s, a) by
  a quarter of the TD error however many centres overlap at s.
"""

from __future__ import annotations

from okbc.bases.state_clustering import StateClustering


class OptimisticClustering(StateClustering):
    """State clustering with a prior at Q = 0 and the defaults above (module docstring).

    Parameters
    ----------
    width, levels, k_min, eta, normalized, new_weight
        As :class:`~okbc.bases.state_clustering.StateClustering` takes them, with this basis's
        defaults: width 0.05, one level, k_min 0.8, eta 0, normalised, continuous new weights.
    max_centres, state_bounds, initial_capacity, prior_mass
        Likewise: no cap, the observation space's bounds, 16 centres up front, prior mass 2.
    """

    default_alpha = 0.25  # with alpha / phi^T phi: a quarter of the TD error per update
    default_normalize_alpha = True
    name = "optimistic_clustering"
    title = "optimistic state clustering"

    def __init__(
        self,
        width: float | list[float] = 0.05,
        levels: int = 1,
        k_min: float = 0.8,
        eta: float = 0.0,
        normalized: bool = True,
        new_weight: str = "continuous",
        max_centres: int | None = None,
        state_bounds=None,
        initial_capacity: int = 16,
        prior_mass: float = 2.0,
    ) -> None:
        super().__init__(
            width, levels, k_min, eta, normalized, new_weight, max_centres, state_bounds,
            initial_capacity, prior_mass,
        )  # fmt: skip
