"""SARSA(lambda) (Sutton & Barto 2018, Section 12.7) with a linear Q-function: the paper's learner.

    agent = SarsaLambda(env, basis=KernelClustering())
    agent.learn(episodes=100)
    action, _ = agent.predict(obs)

Per transition (Eqs. 6-7 of the paper), with per-feature step multipliers ``scale`` (Fourier's
1/||c||, 1 otherwise)::

    delta = r + gamma Q(s', a') - Q(s, a)          (r - Q(s, a) at a terminal state)
    e     = gamma lambda e + phi(s, a)              (accumulating; "replacing": the larger of
                                                     the two in magnitude, per feature)
    w    += alpha delta scale * e                 (alpha / phi^T phi with normalize_alpha)

Only the features on the trace list (those whose trace is not 0) are updated, in any order:
each feature's e and w are its own, so the result is the full update's, bit for bit, at the
cost of the features the episode has touched (traces reach exactly 0 some 7,000 steps after a
feature's last visit with gamma lambda = 0.9).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from okbc._jit import njit
from okbc.agents._kernels import (
    LearnerKernels,
    constant_exploration,
    next_value,
    q_value,
    step_size,
    trace_rows,
    traces_are_dense,
    untrace,
)
from okbc.agents.base import LinearAgent, resolve_alpha, resolve_normalize_alpha
from okbc.bases import Basis
from okbc.bases.base import grow_rows
from okbc.validation import check_choice, check_in_range

TRACES = ("accumulating", "replacing")


@njit(cache=True)
def begin(arrays, settings):
    e, traced = arrays
    e[:] = 0.0
    traced[0] = 0


@njit(cache=True)
def update(arrays, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q_next,
           q_is_current, n, reward, terminated, settings):  # fmt: skip
    e, traced = arrays
    p = settings[0]
    if terminated:
        target = reward
    else:
        target = reward + p.gamma * next_value(
            phi_next, active_next, w, a_next, q_next, q_is_current
        )
    delta = target - q_value(phi_s, active_s, w, a)
    decay = p.gamma * p.lam
    step = step_size(settings, phi_s, active_s, a) * delta
    if traces_are_dense(traced, n):
        for f in range(n):
            learn_feature(e, w, scale, phi_s[f, a], f, decay, step, p.replacing)
        return delta
    trace_rows(e, traced, phi_s, active_s, a)
    k = 1
    while k <= traced[0]:
        f = traced[k]
        learn_feature(e, w, scale, phi_s[f, a], f, decay, step, p.replacing)
        k = untrace(e, traced, k)
    return delta


@njit(cache=True, inline="always")
def learn_feature(e, w, scale, feature, f, decay, step, replacing):
    """Feature f's trace and weight (Eq. 7)."""
    trace = decay * e[f]
    if replacing:
        e[f] = feature if abs(feature) >= abs(trace) else trace
    else:
        e[f] = trace + feature
    w[f] += step * scale[f] * e[f]


@njit(cache=True)
def grow(arrays, capacity, settings):
    e, traced = arrays
    return grow_rows(e, capacity, 0.0), grow_rows(traced, capacity + 1, 0)


class SarsaLambda(LinearAgent):
    """SARSA(lambda) with a linear Q-function over ``basis``.

    ``env``, ``basis``, ``gamma`` (default 1.0, the paper's), ``seed`` and ``path``: as for
    :class:`~okbc.agents.base.LinearAgent`.

    Parameters
    ----------
    alpha : float > 0 or None, default None
        Step size; ``None`` takes the basis's ``default_alpha`` (0.05 for KernelClustering,
        the paper's; 0.01 for Fourier, RL-Library's Fourier agent's).
    lam : float in [0, 1], default 0.9
        Trace decay (the paper: 0.9).
    epsilon : float in [0, 1], default 0.0
        Exploration; 0 is Algorithm 1's greedy policy. Ties are always broken at random.
    traces : {"accumulating", "replacing"}, default "accumulating"
        How a visited feature's trace is set.
    normalize_alpha : bool or None, default None
        Step alpha / phi(s, a)^T phi(s, a) instead of alpha (normalised LMS); ``None`` takes
        the basis's ``default_normalize_alpha`` (True for StateClustering only).
    """

    name = "sarsa_lambda"
    title = "SARSA(λ)"
    kernels = LearnerKernels(begin, update, grow, constant_exploration)
    settings_fields = (
        ("alpha", np.float64),
        ("lam", np.float64),
        ("epsilon", np.float64),
        ("replacing", np.bool_),
        ("normalize_alpha", np.bool_),
    )
    array_names = ("e", "traced")
    scratch_names = ("traced",)

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        alpha: float | None = None,
        gamma: float = 1.0,
        lam: float = 0.9,
        epsilon: float = 0.0,
        traces: str = "accumulating",
        normalize_alpha: bool | None = None,
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        self.alpha = resolve_alpha(alpha, basis)
        self.lam = check_in_range("lam", lam, 0.0, 1.0)
        self.epsilon = check_in_range("epsilon", epsilon, 0.0, 1.0)
        self.traces = check_choice("traces", traces, TRACES)
        self.normalize_alpha = resolve_normalize_alpha(normalize_alpha, basis)
        super().__init__(env, basis, gamma=gamma, seed=seed, path=path)

    def learner_settings(self) -> dict:
        return {
            "alpha": self.alpha,
            "lam": self.lam,
            "epsilon": self.epsilon,
            "replacing": self.traces == "replacing",
            "normalize_alpha": self.normalize_alpha,
        }

    def new_arrays(self, capacity: int) -> dict[str, np.ndarray]:
        return {"e": np.zeros(capacity), "traced": np.zeros(capacity + 1, dtype=np.int64)}
