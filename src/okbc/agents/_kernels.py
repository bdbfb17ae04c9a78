"""SARSA(lambda) with a (possibly growing) linear basis, as numba kernels.

Both of the agent's paths are built from the same three kernels, so the same transitions give
the same numbers on both:

* :func:`begin_episode` - features of the first state, the first action, its clustering visit;
* :func:`transition` - one environment transition: next features and action (Algorithm 1,
  lines 3-4), the basis's visit (lines 5-12) and the TD update (line 13, Eqs. 6-7);
* :func:`run_episode` - the compiled path: a whole episode, task dynamics included.

The generic path calls the first two from Python around ``env.step``. Arguments named
``features``, ``refresh``, ``observe`` and ``grow`` are a basis's kernels (see
:mod:`okbc.bases.base`); ``phi`` arrays are feature matrices of shape (capacity, n_actions).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from okbc._rng import integer, uniform
from okbc.bases.base import reserve, scale_state

NEW_WEIGHT_CODES = {"zero": 0, "random": 1, "q": 2}
STATUS_OK, STATUS_DIVERGED = 0, 1


class Settings(NamedTuple):
    alpha: float
    gamma: float
    lam: float
    epsilon: float
    replacing: bool
    new_weight: int  # NEW_WEIGHT_CODES
    new_weight_scale: float
    cluster_first: bool  # Algorithm 1's order: cluster x_{t+1}, then the TD update


@njit(cache=True)
def q_values(phi, n, w, q):
    """Q(s, a) = phi(s, a)^T w for every action (Eq. 5)."""
    q[:] = 0.0
    for f in range(n):
        for a in range(q.shape[0]):
            q[a] += phi[f, a] * w[f]


@njit(cache=True)
def q_value(phi, n, w, a):
    total = 0.0
    for f in range(n):
        total += phi[f, a] * w[f]
    return total


@njit(cache=True)
def select_action(q, epsilon, rng):
    """Greedy in Q (Algorithm 1, line 4) with ties broken at random; epsilon-greedy if > 0."""
    n_actions = q.shape[0]
    if epsilon > 0.0 and uniform(rng) < epsilon:
        return integer(rng, n_actions)
    best = q.max()
    ties = 0
    for a in range(n_actions):
        if q[a] == best:
            ties += 1
    if ties == 1:
        return q.argmax()
    pick = integer(rng, ties)
    for a in range(n_actions):
        if q[a] == best:
            if pick == 0:
                return a
            pick -= 1
    return n_actions - 1  # unreachable


@njit(cache=True)
def visit(refresh, observe, basis, n, s, a, phi_s, q_sa, w, settings, rng, s_prev, phi_prev):
    """Let the basis learn from x = (s, a) (Algorithm 1, lines 5-12); returns the new size.

    A created feature gets its weight (line 8); the one feature that changed is recomputed in
    ``phi_s`` and, when ``phi_prev`` is given (Algorithm 1's order), in ``phi_prev`` at
    ``s_prev``, so that the TD update sees the basis after the visit.
    """
    n_new, changed = observe(basis, n, s, a, phi_s)
    if changed < 0:
        return n
    if n_new > n:
        if settings.new_weight == 1:
            w[changed] = settings.new_weight_scale * (2.0 * uniform(rng) - 1.0)
        elif settings.new_weight == 2:
            w[changed] = q_sa
        else:
            w[changed] = 0.0
    refresh(basis, changed, s, phi_s)
    if phi_prev is not None:
        refresh(basis, changed, s_prev, phi_prev)
    return n_new


@njit(cache=True)
def td_update(phi_s, a, n, w, e, scale, target, settings):
    """delta = target - Q(s, a) (Eq. 6); e = gamma lambda e + phi(s, a); w += alpha delta e (Eq. 7).

    ``target`` is r + gamma Q(s', a'), or r alone at a terminal state. Replacing traces keep,
    per feature, whichever of the decayed trace and the new feature value is larger in
    magnitude: the classic replacing trace for binary features.
    """
    delta = target - q_value(phi_s, n, w, a)
    decay = settings.gamma * settings.lam
    step = settings.alpha * delta
    for f in range(n):
        trace = decay * e[f]
        feature = phi_s[f, a]
        if settings.replacing:
            e[f] = feature if abs(feature) >= abs(trace) else trace
        else:
            e[f] = trace + feature
        w[f] += step * scale[f] * e[f]
    return delta


@njit(cache=True)
def begin_episode(features, refresh, observe, basis, n, w, e, phi_s, q, s, settings, rng):
    """Clear the traces, choose the first action and cluster the first pair; returns (a, n)."""
    e[:] = 0.0
    features(basis, n, s, phi_s)
    q_values(phi_s, n, w, q)
    a = select_action(q, settings.epsilon, rng)
    n = visit(refresh, observe, basis, n, s, a, phi_s, q[a], w, settings, rng, s, None)
    return a, n


@njit(cache=True)
def transition(
    features, refresh, observe, basis, n, w, e, scale, phi_s, phi_next, q,
    s, a, reward, s_next, terminated, truncated, settings, rng,
):  # fmt: skip
    """Learn from (s, a, r, s'); returns (a', n, delta). ``phi_next`` receives phi(s', .).

    Terminated: no bootstrap. Truncated: bootstrap from Q(s', a'), then clear the traces.
    """
    if terminated:
        delta = td_update(phi_s, a, n, w, e, scale, reward, settings)
        return -1, n, delta
    features(basis, n, s_next, phi_next)
    q_values(phi_next, n, w, q)
    a_next = select_action(q, settings.epsilon, rng)
    if settings.cluster_first:
        n = visit(refresh, observe, basis, n, s_next, a_next, phi_next, q[a_next], w, settings,
                  rng, s, phi_s)  # fmt: skip
        target = reward + settings.gamma * q_value(phi_next, n, w, a_next)
        delta = td_update(phi_s, a, n, w, e, scale, target, settings)
    else:
        target = reward + settings.gamma * q[a_next]
        delta = td_update(phi_s, a, n, w, e, scale, target, settings)
        n = visit(refresh, observe, basis, n, s_next, a_next, phi_next, q[a_next], w, settings,
                  rng, s_next, None)  # fmt: skip
    if truncated:
        e[:] = 0.0
    return a_next, n, delta


@njit(cache=True)
def needs_room(n, capacity, max_features):
    return n == capacity and capacity < max_features


@njit(cache=True)
def new_capacity(capacity, max_features):
    return min(2 * capacity, max_features)


@njit
def run_episode(
    task_step, task_observe, features, refresh, observe, grow, basis, n, max_features,
    w, e, scale, phi_s, phi_next, q, lo, width, state, obs, max_steps, settings, rng,
):  # fmt: skip
    """A whole episode inside numba, from the task's ``state`` with first observation ``obs``.

    Returns (steps, return, status, n, basis, w, e, scale, phi_s, phi_next, state): the arrays
    are new objects when the basis grew. ``max_steps`` < 0: no cap.
    """
    s = scale_state(obs, lo, width)
    if needs_room(n, w.shape[0], max_features):
        basis, w, e, scale, phi_s, phi_next = reserve(
            grow, basis, w, e, scale, phi_s, phi_next, new_capacity(w.shape[0], max_features)
        )
    a, n = begin_episode(features, refresh, observe, basis, n, w, e, phi_s, q, s, settings, rng)
    steps, total = 0, 0.0
    while True:
        state, reward, terminated = task_step(state, a)
        steps += 1
        total += reward
        truncated = not terminated and max_steps >= 0 and steps >= max_steps
        s_next = scale_state(task_observe(state), lo, width)
        if needs_room(n, w.shape[0], max_features):
            basis, w, e, scale, phi_s, phi_next = reserve(
                grow, basis, w, e, scale, phi_s, phi_next, new_capacity(w.shape[0], max_features)
            )
        a, n, delta = transition(features, refresh, observe, basis, n, w, e, scale, phi_s,
                                 phi_next, q, s, a, reward, s_next, terminated, truncated,
                                 settings, rng)  # fmt: skip
        if not math.isfinite(delta):
            return steps, total, STATUS_DIVERGED, n, basis, w, e, scale, phi_s, phi_next, state
        if terminated or truncated:
            return steps, total, STATUS_OK, n, basis, w, e, scale, phi_s, phi_next, state
        s = s_next
        phi_s, phi_next = phi_next, phi_s
