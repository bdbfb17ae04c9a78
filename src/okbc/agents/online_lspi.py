r"""Online least-squares policy iteration (Buşoniu, Ernst, De Schutter & Babuška, ADPRL 2010).

LSTD-Q's statistics are updated at every transition, for the greedy policy
$h(s') = \mathrm{argmax}_{a'}\, Q(s', a')$ of the current weights (LSTD-Q evaluates that policy
off-policy), with $\phi(s', \cdot) = 0$ at a terminal $s'$:

$$A \leftarrow A + \phi(s, a) \big(\phi(s, a) - \gamma \phi(s', h(s'))\big)^\top, \qquad
b \leftarrow b + \phi(s, a)\, r$$

and every ``solve_every`` transitions the weights are the regularised solution
$w = (A + \delta I)^{-1} b$ ($\delta$ = ``regularization``; policy improvement: the next greedy
actions use them).
Actions are epsilon-greedy with epsilon = ``epsilon`` * ``epsilon_decay`` ** transitions, the
exponential decay of Buşoniu et al.; ties are broken at random.

The learner keeps ``(A + regularization I)^-1`` itself (``inverse``), updated by the
Sherman-Morrison formula at each transition (recursive LSTD, Bradtke & Barto 1996): O(n^2)
per transition for n features and O(n^2) per solve, instead of O(n^3) per solve, with 8 n^2
bytes. That is
still quadratic, so the learner limits the basis to ``max_features`` (1024 by default: 8 MB,
about 2 ms per transition for a dense basis): a growing basis stops creating features
there (``KernelClustering``'s ``max_clusters``), and a fixed basis with more is refused.

With a growing basis, A and b grow with it: a new feature's rows and columns of A start at
zero (its block of the inverse at 1 / regularization), as if it had been zero at every earlier
transition, so the regulariser holds its weight at 0 until transitions that see it accumulate;
earlier transitions keep counting, evaluated for the greedy policy of their time. The weight a
growing basis gives a new feature (``new_weight``) lasts until the next solve.

That is exact for a basis that only adds features where none was active (a feature created at
an uncovered state was 0 at the earlier ones), but not for one whose features move: the
paper's clusters move and widen at every visit, and A keeps each transition's features as they
were. So the learner remembers its latest ``window`` transitions (their scaled states) and,
every ``relearn_every`` transitions, if the basis has since changed a feature that existed
before (a move, or a discovery that deactivates parents), relearns from them: A and b afresh
over the window with the current features, for the greedy policy of the current weights, then
solved (one policy evaluation of offline LSPI over the window); older transitions are dropped.
A relearning costs, per remembered transition, the features of its two states and one update,
about what the transition cost the first time: with ``window`` = ``relearn_every`` (and
features moving all the time, as the clusters' do) about twice the cost per step. The
benchmark measured 58,600 -> 25,600 steps per second for the paper's clustering on Mountain
Car; rows whose features only grow did not change at all.
Measured with the paper's clustering (sigma0 0.06) on Mountain Car (RL-Glue), 40 episodes, 16
seeds, relearning against none: with the benchmark's 128 features, where the clusters run out
and the winners keep moving to cover new states, the median steps per episode went from 332 to
309 (regularization 0.1) and 475 to 454 (1.0), over the last 10 episodes from 376 to 214 and
481 to 268, and the runs above 1,000 from 3 to 1 and 5 to 2; with 1,024 features, where the
clusters settle, from 249 to 305 and 290 to 334 (the last 10: 237 to 240, 302 to 266). The
default is the first case's; ``window=0`` is the second's. Forgetting old transitions by a
factor instead (A <- beta A, on an explicit A) was tried first: better on some seeds,
worse on others.

Defaults on a task it was not tuned on: on a 2-D navigation (``tests/navigation.py``, 60
episodes) its defaults stay above 100 steps per episode with five of okbc's eight bases, where
both SARSA learners' defaults learn it with every basis (``tests/test_defaults_learn.py``); its
defaults (epsilon's decay, the relearning window) are the benchmark's Mountain Car choices.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from okbc._jit import njit
from okbc.agents._kernels import LearnerKernels, q_value
from okbc.agents.base import LinearAgent
from okbc.bases import Basis
from okbc.bases.base import copy_into, grow_rows
from okbc.validation import (
    MAX_SQUARABLE,
    MIN_SQUARABLE,
    check_counts,
    check_in_range,
    check_int,
    check_memory,
)

# The inverse takes 8 n^2 bytes: 2 GiB at 16,384 features.
MAX_LSPI_FEATURES = 1 << 14
# Relearning costs one update per remembered transition.
MAX_WINDOW = 1 << 20


@njit(cache=True)
def begin(arrays, settings):
    pass  # LSTD-Q(0): no traces


@njit(cache=True)
def greedy(phi, active, w, q, q_is_current):
    """(argmax_a Q(s, a), its value); the first of equals. Q(s, .) is read from ``q`` when it
    is current (the same sums, to the bit), else summed again."""
    best_action = 0
    best = q[0] if q_is_current else q_value(phi, active, w, 0)
    for a in range(1, phi.shape[1]):
        value = q[a] if q_is_current else q_value(phi, active, w, a)
        if value > best:
            best_action, best = a, value
    return best_action, best


@njit(cache=True)
def update(arrays, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q_values_next,
           q_is_current, n, reward, terminated, settings):  # fmt: skip
    inverse, b, transitions = arrays[:3]
    p = settings[0]
    delta = accumulate(
        inverse, b, w, phi_s, active_s, a, phi_next, active_next, q_values_next, q_is_current, n,
        reward, terminated, p.gamma,
    )  # fmt: skip
    transitions[0] += 1
    if transitions[0] % p.solve_every == 0:
        solve(inverse, b, n, w)
    return delta


@njit(cache=True)
def times_sparse(inverse, rows, k, phi, a, n):
    """inverse[:n, :n] times the vector that is phi[rows[m], a] at rows[m] (m < k) and 0
    elsewhere. Four rows at a time: four independent sums, each in the order of m (the same
    bits as one row at a time), where one sum's chain of additions bounds the speed."""
    product = np.empty(n)
    i = 0
    while i + 4 <= n:
        t0 = t1 = t2 = t3 = 0.0
        for m in range(k):
            j = rows[m]
            x = phi[j, a]
            t0 += inverse[i, j] * x
            t1 += inverse[i + 1, j] * x
            t2 += inverse[i + 2, j] * x
            t3 += inverse[i + 3, j] * x
        product[i], product[i + 1], product[i + 2], product[i + 3] = t0, t1, t2, t3
        i += 4
    for r in range(i, n):
        total = 0.0
        for m in range(k):
            total += inverse[r, rows[m]] * phi[rows[m], a]
        product[r] = total
    return product


@njit(cache=True)
def accumulate(inverse, b, w, phi_s, active_s, a, phi_next, active_next, q_values_next,
               q_is_current, n, reward, terminated, gamma):  # fmt: skip
    """Add one transition to A^-1 (Sherman-Morrison) and b; returns its TD error."""
    q = q_value(phi_s, active_s, w, a)
    h, q_next = (
        (0, 0.0) if terminated else greedy(phi_next, active_next, w, q_values_next, q_is_current)
    )
    delta = reward + gamma * q_next - q
    # A += u v^T, u = phi(s, a), v = u - gamma phi(s', h(s')): A^-1 by Sherman-Morrison
    u_rows = np.empty(active_s[0], dtype=np.int64)  # the features where u is not zero
    k = 0
    for m in range(1, active_s[0] + 1):
        j = active_s[m]
        if phi_s[j, a] != 0.0:
            u_rows[k] = j
            k += 1
    inverse_u = times_sparse(inverse, u_rows, k, phi_s, a, n)  # A^-1 u
    v_inverse = np.zeros(n)  # v^T A^-1, over the rows where v may be non-zero, ascending
    count_s, count_next = active_s[0], 0 if terminated else active_next[0]
    m_s = m_next = 1
    while m_s <= count_s or m_next <= count_next:
        row_s = active_s[m_s] if m_s <= count_s else n
        row_next = active_next[m_next] if m_next <= count_next else n
        i = min(row_s, row_next)
        m_s += row_s == i
        m_next += row_next == i
        v = phi_s[i, a] if terminated else phi_s[i, a] - gamma * phi_next[i, h]
        if v != 0.0:
            for j in range(n):
                v_inverse[j] += v * inverse[i, j]
    denominator = 1.0
    for m in range(k):
        denominator += v_inverse[u_rows[m]] * phi_s[u_rows[m], a]
    for i in range(n):
        c = inverse_u[i] / denominator
        if c != 0.0:
            for j in range(n):
                inverse[i, j] -= c * v_inverse[j]
    for m in range(k):
        b[u_rows[m]] += phi_s[u_rows[m], a] * reward
    return delta


@njit(cache=True)
def solve(inverse, b, n, w):
    """w = (A + regularization I)^-1 b, over the n features in use."""
    for i in range(n):
        total = 0.0
        for j in range(n):
            total += inverse[i, j] * b[j]
        w[i] = total


@njit(cache=True)
def grow(arrays, capacity, settings):
    inverse, b = arrays[:2]
    grown = copy_into(np.zeros((capacity, capacity)), inverse)
    for i in range(inverse.shape[0], capacity):  # a new feature's block of A + delta I is delta
        grown[i, i] = 1.0 / settings[0].regularization
    return (grown, grow_rows(b, capacity, 0.0)) + arrays[2:]  # noqa: RUF005 (numba: no *)


@njit(cache=True)
def remember(arrays, s, a, reward, s_next, terminated, changed, settings):
    """Keep the transition in the window (the oldest gives way); every ``relearn_every``
    transitions, if the basis has changed since the last relearning, relearn from the window."""
    transitions, states, actions, rewards, next_states, ends, stale = arrays[2:]
    p = settings[0]
    if p.window == 0:
        return 0
    i = (transitions[0] - 1) % p.window  # update() has counted this transition
    states[i], actions[i], rewards[i], next_states[i], ends[i] = s, a, reward, s_next, terminated
    stale[0] = stale[0] or changed
    if transitions[0] % p.relearn_every != 0 or not stale[0]:
        return 0
    stale[0] = False
    return min(transitions[0], p.window)


@njit(cache=True)
def recall(arrays, k, count):
    transitions, states, actions, rewards, next_states, ends = arrays[2:8]
    i = (transitions[0] - count + k) % states.shape[0]
    return states[i], actions[i], rewards[i], next_states[i], ends[i]


@njit(cache=True)
def relearn(arrays, w, k, count, phi_s, active_s, a, phi_next, active_next, n, reward,
            terminated, settings):  # fmt: skip
    """LSTD-Q afresh over the window: A and b of its transitions with today's features, for the
    greedy policy of today's weights (one policy evaluation of offline LSPI), then solved."""
    inverse, b = arrays[:2]
    p = settings[0]
    if k == 0:
        for i in range(n):
            b[i] = 0.0
            for j in range(n):
                inverse[i, j] = 0.0
            inverse[i, i] = 1.0 / p.regularization
    accumulate(
        inverse, b, w, phi_s, active_s, a, phi_next, active_next, phi_s[0], False, n, reward,
        terminated, p.gamma,
    )  # fmt: skip
    if k == count - 1:
        solve(inverse, b, n, w)


@njit(cache=True)
def exploration(arrays, settings):
    p = settings[0]
    return p.epsilon * p.epsilon_decay ** arrays[2][0]


class OnlineLSPI(LinearAgent):
    """Online LSPI: LSTD-Q statistics at every transition, weights solved every few.

    ``env``, ``basis``, ``gamma`` (default 1.0, the paper's), ``seed`` and ``path``: as for
    :class:`~okbc.agents.base.LinearAgent`.

    Parameters
    ----------
    epsilon : float in [0, 1], default 0.1
        Exploration at the first transition.
    epsilon_decay : float in (0, 1], default 0.9999
        Exploration is multiplied by this at every transition (1: constant).
    solve_every : int >= 1, default 20
        Transitions between two solves of the weights (Buşoniu et al.'s K_theta).
    regularization : float in [3e-154, 7e153], default 1.0
        delta of w = (A + delta I)^-1 b; keeps the system solvable before features are seen
        (0.001 left Fourier on Mountain Car stuck at about 1,800 steps per episode).
    window : int in [0, 2^20], default 1000
        Transitions remembered for relearning (0: never relearn, the statistics keep every
        transition as its features were).
    relearn_every : int >= 1, default 1000
        Transitions between two relearnings; one happens only if existing features changed.
    max_features : int in [1, 16384], default 1024
        The most features the basis may have (the inverse takes 8 max_features^2 bytes: 2 GiB
        at the limit, and each step then costs about half a second).
    """

    name = "online_lspi"
    title = "online LSPI"
    kernels = LearnerKernels(begin, update, grow, exploration, remember, recall, relearn)
    settings_fields = (
        ("epsilon", np.float64),
        ("epsilon_decay", np.float64),
        ("solve_every", np.int64),
        ("regularization", np.float64),
        ("window", np.int64),
        ("relearn_every", np.int64),
    )
    # The window: the latest transitions (scaled states), a ring indexed by the transition count.
    array_names = (
        "inverse", "b", "transitions", "window_states", "window_actions", "window_rewards",
        "window_next_states", "window_terminated", "basis_changed",
    )  # fmt: skip

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        gamma: float = 1.0,
        epsilon: float = 0.1,
        epsilon_decay: float = 0.9999,
        solve_every: int = 20,
        regularization: float = 1.0,
        window: int = 1000,
        relearn_every: int = 1000,
        max_features: int = 1024,
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        self.epsilon = check_in_range("epsilon", epsilon, 0.0, 1.0)
        self.epsilon_decay = check_in_range("epsilon_decay", epsilon_decay, 0.0, 1.0, low_open=True)
        self.solve_every = check_int("solve_every", solve_every, 1)
        # A^-1 starts at I / regularization and Sherman-Morrison multiplies its entries
        # together: their squares must be normal floats.
        self.regularization = check_in_range(
            "regularization", regularization, MIN_SQUARABLE, MAX_SQUARABLE
        )
        self.window = check_int("window", window, 0, MAX_WINDOW)
        self.relearn_every = check_int("relearn_every", relearn_every, 1)
        self.max_features = check_int("max_features", max_features, 1, MAX_LSPI_FEATURES)
        super().__init__(env, basis, gamma=gamma, seed=seed, path=path)

    def feature_limit(self) -> int:
        return self.max_features

    def learner_settings(self) -> dict:
        return {
            "epsilon": self.epsilon,
            "epsilon_decay": self.epsilon_decay,
            "solve_every": self.solve_every,
            "regularization": self.regularization,
            "window": self.window,
            "relearn_every": self.relearn_every,
        }

    def new_arrays(self, capacity: int) -> dict[str, np.ndarray]:
        check_memory(
            f"online LSPI's inverse at {capacity:,} features", 8 * capacity**2,
            "choose a smaller basis or max_features",
        )  # fmt: skip
        return {
            "inverse": np.eye(capacity) / self.regularization,
            "b": np.zeros(capacity),
            "transitions": np.zeros(1, dtype=np.int64),
            "window_states": np.zeros((self.window, self.basis.n_dims)),
            "window_actions": np.zeros(self.window, dtype=np.int64),
            "window_rewards": np.zeros(self.window),
            "window_next_states": np.zeros((self.window, self.basis.n_dims)),
            "window_terminated": np.zeros(self.window, dtype=np.bool_),
            "basis_changed": np.zeros(1, dtype=np.bool_),
        }

    def check_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        check_counts("transitions", arrays["transitions"])
        actions = arrays["window_actions"]
        bad = (actions < 0) | (actions >= self.basis.n_actions)
        if bad.any():
            raise ValueError(
                f"window_actions holds {actions[bad][0]}; actions are 0 to "
                f"{self.basis.n_actions - 1}"
            )
