r"""True online SARSA(lambda) (van Seijen, Mahmood, Pilarski, Machado & Sutton, JMLR 2016).

Dutch traces and the Q_old correction make the online updates equal, at every step, to the
forward view's lambda-return; the modern default for linear control (Sutton & Barto 2018,
Section 12.8). Per transition, with $Q = w^\top \phi(s, a)$, $Q' = w^\top \phi(s', a')$ (0 at a
terminal state) and per-feature step sizes $\alpha_i = \alpha\, \mathrm{scale}_i$ (Fourier's
$1/\lVert c \rVert$, else 1):

$$\delta = r + \gamma Q' - Q$$

$$e \leftarrow \gamma\lambda e + \phi - \gamma\lambda \Big(\sum_j \alpha_j e_j \phi_j\Big) \phi$$

$$w_i \leftarrow w_i + \alpha_i (\delta + Q - Q_{old})\, e_i - \alpha_i (Q - Q_{old})\, \phi_i,
\qquad Q_{old} \leftarrow Q'$$

This is the paper's Algorithm with a vector step size moved out of the trace (e here is the
paper's trace divided by the step sizes), computed as
``w_i += alpha_i delta e_i + alpha_i (Q - Q_old)(e_i - phi_i)``: with lambda = 0 the trace is
phi exactly and the update is SARSA(0)'s, bit for bit. Traces and Q_old start at 0 in every
episode; a feature the basis creates starts with trace 0, and after the basis changes Q_old
still holds the value computed before the change.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from okbc._jit import njit
from okbc.agents._kernels import (
    LearnerKernels,
    clear_traces,
    constant_exploration,
    next_value,
    trace_rows,
    traces_are_dense,
    untrace,
)
from okbc.agents.base import LinearAgent, resolve_alpha, resolve_normalize_alpha
from okbc.bases import Basis
from okbc.bases.base import every_row, grow_rows
from okbc.validation import check_in_range


@njit(cache=True)
def begin(arrays, settings):
    e, q_old, traced = arrays
    clear_traces(e, traced)
    q_old[0] = 0.0


@njit(cache=True)
def update(arrays, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q_values_next,
           q_is_current, n, reward, terminated, settings):  # fmt: skip
    e, q_old, traced = arrays
    p = settings[0]
    q, norm, dot = active_sums(e, w, scale, phi_s, active_s, a)
    q_next = (
        0.0
        if terminated
        else next_value(phi_next, active_next, w, a_next, q_values_next, q_is_current)
    )
    target = reward if terminated else reward + p.gamma * q_next
    delta = target - q
    decay = p.gamma * p.lam
    alpha = p.alpha
    if p.normalize_alpha and norm > 0.0:  # step_size's normalised step
        alpha = p.alpha / norm
    dutch = decay * alpha * dot
    step = alpha * delta
    correction = alpha * (q - q_old[0])
    q_old[0] = q_next
    if traces_are_dense(traced, n):
        for f in range(n):
            learn_feature(e, w, scale, phi_s[f, a], f, decay, dutch, step, correction)
        return delta
    trace_rows(e, traced, phi_s, active_s, a)
    k = 1
    while k <= traced[0]:
        f = traced[k]
        learn_feature(e, w, scale, phi_s[f, a], f, decay, dutch, step, correction)
        k = untrace(e, traced, k)
    return delta


@njit(cache=True)
def active_sums(e, w, scale, phi_s, active_s, a):
    """Q(s, a) = phi^T w, phi^T phi (the normalised step's) and sum_j scale_j e_j phi_j (the
    traces before this step) in one pass over the active rows: each sum adds the terms
    :func:`~okbc.agents._kernels.q_value` and :func:`~okbc.agents._kernels.step_size` add, in
    their order, so the same bits as three passes."""
    q = norm = dot = 0.0
    dense = every_row(active_s)
    for k in range(active_s[0]):
        f = k if dense else active_s[k + 1]
        feature = phi_s[f, a]
        q += feature * w[f]
        norm += feature * feature
        dot += scale[f] * e[f] * feature
    return q, norm, dot


@njit(cache=True, inline="always")
def learn_feature(e, w, scale, feature, f, decay, dutch, step, correction):
    """Feature f's dutch trace and weight."""
    e[f] = decay * e[f] + feature - dutch * feature
    w[f] += step * scale[f] * e[f] + correction * scale[f] * (e[f] - feature)


@njit(cache=True)
def grow(arrays, capacity, settings):
    e, q_old, traced = arrays
    return grow_rows(e, capacity, 0.0), q_old, grow_rows(traced, capacity + 1, 0)


class TrueOnlineSarsaLambda(LinearAgent):
    """True online SARSA(lambda) with dutch traces, over ``basis``.

    ``env``, ``basis``, ``gamma`` (default 1.0, the paper's), ``seed`` and ``path``: as for
    :class:`~okbc.agents.base.LinearAgent`.

    Parameters
    ----------
    alpha : float > 0 or None, default None
        Step size; ``None`` takes the basis's ``default_alpha``.
    lam : float in [0, 1], default 0.9
        Trace decay; 0 gives SARSA(0).
    epsilon : float in [0, 1], default 0.0
        Exploration; ties are always broken at random.
    normalize_alpha : bool or None, default None
        Step alpha_t = alpha / phi(s, a)^T phi(s, a) instead of alpha (normalised LMS), in the
        trace's correction as in the weights; ``None`` takes the basis's
        ``default_normalize_alpha`` (True for StateClustering only).
    prior_value : float, "max_return" or "max_reward", default 0.0
        Q where nothing has been learned (:class:`~okbc.agents.base.LinearAgent`):
        ``"max_return"`` (gamma = 1) the highest return-to-go seen so far, ``"max_reward"``
        (gamma < 1) R-max's bound, the highest reward seen / (1 - gamma).
    """

    name = "true_online_sarsa_lambda"
    title = "true online SARSA(λ)"
    kernels = LearnerKernels(begin, update, grow, constant_exploration)
    settings_fields = (
        ("alpha", np.float64),
        ("lam", np.float64),
        ("epsilon", np.float64),
        ("normalize_alpha", np.bool_),
    )
    array_names = ("e", "q_old", "traced")
    scratch_names = ("traced",)
    trace_names = ("e",)

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        alpha: float | None = None,
        gamma: float = 1.0,
        lam: float = 0.9,
        epsilon: float = 0.0,
        normalize_alpha: bool | None = None,
        prior_value: float | str = 0.0,
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        self.alpha = resolve_alpha(alpha, basis)
        self.lam = check_in_range("lam", lam, 0.0, 1.0)
        self.epsilon = check_in_range("epsilon", epsilon, 0.0, 1.0)
        self.normalize_alpha = resolve_normalize_alpha(normalize_alpha, basis)
        super().__init__(env, basis, gamma=gamma, seed=seed, path=path, prior_value=prior_value)

    def learner_settings(self) -> dict:
        return {
            "alpha": self.alpha,
            "lam": self.lam,
            "epsilon": self.epsilon,
            "normalize_alpha": self.normalize_alpha,
        }

    def new_arrays(self, capacity: int) -> dict[str, np.ndarray]:
        return {
            "e": np.zeros(capacity),
            "q_old": np.zeros(1),
            "traced": np.zeros(capacity + 1, dtype=np.int64),
        }
