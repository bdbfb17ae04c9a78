r"""SARSA(lambda) (Sutton & Barto 2018, Section 12.7) with a linear Q-function: the paper's learner.

    agent = SarsaLambda(env, basis=KernelClustering())
    agent.learn(episodes=100)
    action, _ = agent.predict(obs)

Per transition (Eqs. 6-7 of the paper), with per-feature step multipliers ``scale`` (Fourier's
$1/\lVert c \rVert$, 1 otherwise):

$$\delta = r + \gamma Q(s', a') - Q(s, a) \qquad (r - Q(s, a) \text{ at a terminal state})$$

$$e \leftarrow \gamma \lambda e + \phi(s, a)$$

(accumulating traces; ``traces="replacing"`` keeps the larger of the two in magnitude, per
feature), and

$$w \leftarrow w + \alpha\, \delta\, \mathrm{scale} \odot e$$

with $\alpha / \phi^\top \phi$ in place of $\alpha$ under ``normalize_alpha``.

With ``alpha_bound``, alpha adapts (Dabney & Barto, "Adaptive Step-Size for Online Temporal
Difference Learning", AAAI 2012): after the trace update and before the weights',

$$\alpha \leftarrow \min\Big(\alpha, 1 \Big/ \Big|\sum_f \mathrm{scale}_f\, e_f \big(\gamma
\phi_f(s', a') - \phi_f(s, a)\big)\Big|\Big)$$

The sum is how the TD error of (s, a) changes per unit of step: delta becomes
delta (1 + alpha sum), so a larger alpha would overshoot the target (and, with the sum above
0, amplify the error). alpha only shrinks, from ``alpha`` (Dabney & Barto start at 1), across
episodes: it is saved with the agent.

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
    clear_traces,
    constant_exploration,
    next_value,
    q_value,
    step_size,
    trace_rows,
    traces_are_dense,
    untrace,
)
from okbc.agents.base import LinearAgent, check_basis, resolve_alpha, resolve_normalize_alpha
from okbc.bases import Basis
from okbc.bases.base import grow_rows
from okbc.validation import check_bool, check_choice, check_in_range

TRACES = ("accumulating", "replacing")
BOUND_START = 1.0  # alpha_bound's first alpha unless given one (Dabney & Barto's)


@njit(cache=True)
def begin(arrays, settings):
    e, traced, _ = arrays  # alpha keeps its bound across episodes
    clear_traces(e, traced)


@njit(cache=True)
def update(arrays, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q_next,
           q_is_current, n, reward, terminated, settings):  # fmt: skip
    e, traced, current_alpha = arrays
    p = settings[0]
    if terminated:
        target = reward
    else:
        target = reward + p.gamma * next_value(
            phi_next, active_next, w, a_next, q_next, q_is_current
        )
    delta = target - q_value(phi_s, active_s, w, a)
    decay = p.gamma * p.lam
    dense = traces_are_dense(traced, n)
    if not dense:
        trace_rows(e, traced, phi_s, active_s, a)
    if p.alpha_bound:
        bound_alpha(e, traced, dense, n, scale, phi_s, a, phi_next, a_next, terminated, decay,
                    current_alpha, p)  # fmt: skip
        step = current_alpha[0] * delta
        if dense:
            for f in range(n):
                w[f] += step * scale[f] * e[f]
            return delta
        k = 1
        while k <= traced[0]:
            w[traced[k]] += step * scale[traced[k]] * e[traced[k]]
            k = untrace(e, traced, k)
        return delta
    step = step_size(settings, phi_s, active_s, a) * delta
    if dense:
        for f in range(n):
            e[f] = trace(e[f], phi_s[f, a], decay, p.replacing)
            w[f] += step * scale[f] * e[f]
        return delta
    k = 1
    while k <= traced[0]:
        f = traced[k]
        e[f] = trace(e[f], phi_s[f, a], decay, p.replacing)
        w[f] += step * scale[f] * e[f]
        k = untrace(e, traced, k)
    return delta


@njit(cache=True, inline="always")
def trace(e_f, feature, decay, replacing):
    """A feature's new trace (Eq. 7)."""
    decayed = decay * e_f
    if replacing:
        return feature if abs(feature) >= abs(decayed) else decayed
    return decayed + feature


@njit(cache=True)
def bound_alpha(e, traced, dense, n, scale, phi_s, a, phi_next, a_next, terminated, decay,
                current_alpha, p):  # fmt: skip
    """Update the traces of every listed feature, then lower ``current_alpha`` to Dabney &
    Barto's bound (module docstring) if it is above it."""
    count = n if dense else traced[0]
    slope = 0.0
    for k in range(count):
        f = k if dense else traced[k + 1]
        e[f] = trace(e[f], phi_s[f, a], decay, p.replacing)
        following = 0.0 if terminated else p.gamma * phi_next[f, a_next]
        slope += scale[f] * e[f] * (following - phi_s[f, a])
    if abs(slope) * current_alpha[0] > 1.0:
        current_alpha[0] = 1.0 / abs(slope)


@njit(cache=True)
def grow(arrays, capacity, settings):
    e, traced, current_alpha = arrays
    return grow_rows(e, capacity, 0.0), grow_rows(traced, capacity + 1, 0), current_alpha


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
    traces : {"accumulating", "replacing"} or None, default None
        How a visited feature's trace is set; ``None`` takes the basis's ``default_traces``
        ("replacing" for the bases of binary features: tile coding, adaptive tile coding and
        iFDD+, whose coarse features stay active for many steps).
    normalize_alpha : bool or None, default None
        Step alpha / phi(s, a)^T phi(s, a) instead of alpha (normalised LMS); ``None`` takes
        the basis's ``default_normalize_alpha`` (True for StateClustering only).
    alpha_bound : bool, default False
        Adapt alpha by Dabney & Barto's bound (module docstring), starting from ``alpha``
        (``None``: 1.0, theirs); not with ``normalize_alpha``.
    prior_value : float, "max_return" or "max_reward", default 0.0
        Q where nothing has been learned (:class:`~okbc.agents.base.LinearAgent`):
        ``"max_return"`` (gamma = 1) the highest return-to-go seen so far, ``"max_reward"``
        (gamma < 1) R-max's bound, the highest reward seen / (1 - gamma).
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
        ("alpha_bound", np.bool_),
    )
    array_names = ("e", "traced", "current_alpha")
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
        traces: str | None = None,
        normalize_alpha: bool | None = None,
        alpha_bound: bool = False,
        prior_value: float | str = 0.0,
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        self.alpha_bound = check_bool("alpha_bound", alpha_bound)
        bounded_default = alpha_bound and alpha is None
        self.alpha = BOUND_START if bounded_default else resolve_alpha(alpha, basis)
        self.lam = check_in_range("lam", lam, 0.0, 1.0)
        self.epsilon = check_in_range("epsilon", epsilon, 0.0, 1.0)
        self.traces = check_choice(
            "traces", check_basis(basis).default_traces if traces is None else traces, TRACES
        )
        self.normalize_alpha = (
            False if alpha_bound and normalize_alpha is None
            else resolve_normalize_alpha(normalize_alpha, basis)
        )  # fmt: skip
        if self.alpha_bound and self.normalize_alpha:
            raise ValueError(
                "alpha_bound adapts alpha itself: it takes normalize_alpha=False (or None)"
            )
        super().__init__(env, basis, gamma=gamma, seed=seed, path=path, prior_value=prior_value)

    def learner_settings(self) -> dict:
        return {
            "alpha": self.alpha,
            "lam": self.lam,
            "epsilon": self.epsilon,
            "replacing": self.traces == "replacing",
            "normalize_alpha": self.normalize_alpha,
            "alpha_bound": self.alpha_bound,
        }

    def new_arrays(self, capacity: int) -> dict[str, np.ndarray]:
        return {
            "e": np.zeros(capacity),
            "traced": np.zeros(capacity + 1, dtype=np.int64),
            "current_alpha": np.array([self.alpha]),
        }

    def check_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        current = arrays["current_alpha"][0]
        if not 0.0 < current <= self.alpha:
            raise ValueError(f"current_alpha={current!r} must be in (0, alpha={self.alpha}]")

    @property
    def current_alpha(self) -> float:
        """The step size the next update uses: ``alpha``, or with ``alpha_bound`` where the
        bound has brought it."""
        return float(self.arrays["current_alpha"][0]) if self.alpha_bound else self.alpha
