"""SARSA(lambda) with a (possibly growing) linear basis, as numba kernels.

Both of the agent's paths are built from the same kernels, so the same transitions give the
same numbers on both:

* :func:`begin_episode` - features of the first state, the first action, its clustering visit;
* :func:`transition` - one environment transition: next features and action (Algorithm 1,
  lines 3-4), the basis's visit (lines 5-12) and the TD update (line 13, Eqs. 6-7);
* :func:`make_room` - the one place where capacity grows: the basis, the weights, the traces,
  the step sizes and the feature buffers, together, by doubling;
* :func:`run_episode` - the compiled path: a whole episode, the task's dynamics included.

The generic path calls the first three from Python around ``env.step``.

Those four are templates over a basis's kernels ``features``, ``refresh``, ``observe`` and
``grow`` (:mod:`okbc.bases.base`) and a task's ``task_step`` and ``task_observe``
(:mod:`okbc.envs._base`): :func:`specialize` compiles a copy of them in which these names are
one basis's kernels and one task's functions. Calls to globals compile to direct calls, and
the generic path's per-step calls from Python pass only arrays and numbers (a function passed
as an argument costs microseconds of dispatch per call). ``phi`` arrays have shape
(capacity, n_actions).
"""

from __future__ import annotations

import functools
import math
import types
from types import SimpleNamespace

import numpy as np
from numba import njit

from okbc._rng import integer, uniform
from okbc.bases.base import grow_rows, scale_state

NEW_WEIGHT_CODES = {"zero": 0, "random": 1, "q": 2}
STATUS_OK, STATUS_DIVERGED = 0, 1


# The agent's constants, as a one-element structured array: numba reads its fields by name, and
# calls from Python type it at array speed (a NamedTuple costs microseconds per call).
SETTINGS = np.dtype(
    [
        ("alpha", np.float64),
        ("gamma", np.float64),
        ("lam", np.float64),
        ("epsilon", np.float64),
        ("replacing", np.bool_),
        ("new_weight", np.int64),  # NEW_WEIGHT_CODES
        ("new_weight_scale", np.float64),
        ("cluster_first", np.bool_),  # Algorithm 1's order: cluster x_{t+1}, then the TD update
    ]
)


def make_settings(**values) -> np.ndarray:
    missing = set(SETTINGS.names) - set(values)
    if missing:
        raise TypeError(f"missing settings: {sorted(missing)}")
    settings = np.zeros(1, dtype=SETTINGS)
    for name, value in values.items():
        settings[name] = value
    return settings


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


def visit(basis, n, s, a, phi_s, q_sa, w, settings, rng, s_prev, phi_prev):
    """Let the basis learn from x = (s, a) (Algorithm 1, lines 5-12); returns the new size.

    A created feature gets its weight (line 8); the one feature that changed is recomputed in
    ``phi_s`` and, when ``phi_prev`` is given (Algorithm 1's order), in ``phi_prev`` at
    ``s_prev``, so that the TD update sees the basis after the visit.
    """
    n_new, changed = observe(basis, n, s, a, phi_s)
    if changed < 0:
        return n
    if n_new > n:
        p = settings[0]
        if p.new_weight == 1:
            w[changed] = p.new_weight_scale * (2.0 * uniform(rng) - 1.0)
        elif p.new_weight == 2:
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
    p = settings[0]
    delta = target - q_value(phi_s, n, w, a)
    decay = p.gamma * p.lam
    step = p.alpha * delta
    for f in range(n):
        trace = decay * e[f]
        feature = phi_s[f, a]
        if p.replacing:
            e[f] = feature if abs(feature) >= abs(trace) else trace
        else:
            e[f] = trace + feature
        w[f] += step * scale[f] * e[f]
    return delta


def begin_episode(basis, n, w, e, phi_s, q, s, settings, rng):
    """Clear the traces, choose the first action and cluster the first pair; returns (a, n)."""
    e[:] = 0.0
    features(basis, n, s, phi_s)
    q_values(phi_s, n, w, q)
    a = select_action(q, settings[0].epsilon, rng)
    n = visit(basis, n, s, a, phi_s, q[a], w, settings, rng, s, None)
    return a, n


def transition(
    basis,
    n,
    w,
    e,
    scale,
    phi_s,
    phi_next,
    q,
    s,
    a,
    reward,
    s_next,
    terminated,
    truncated,
    settings,
    rng,
):
    """Learn from (s, a, r, s'); returns (a', n, delta). ``phi_next`` receives phi(s', .).

    Terminated: no bootstrap. Truncated: bootstrap from Q(s', a'), then clear the traces.
    """
    if terminated:
        delta = td_update(phi_s, a, n, w, e, scale, reward, settings)
        return -1, n, delta
    features(basis, n, s_next, phi_next)
    q_values(phi_next, n, w, q)
    p = settings[0]
    a_next = select_action(q, p.epsilon, rng)
    if p.cluster_first:
        n = visit(basis, n, s_next, a_next, phi_next, q[a_next], w, settings, rng, s, phi_s)
        target = reward + p.gamma * q_value(phi_next, n, w, a_next)
        delta = td_update(phi_s, a, n, w, e, scale, target, settings)
    else:
        target = reward + p.gamma * q[a_next]
        delta = td_update(phi_s, a, n, w, e, scale, target, settings)
        n = visit(basis, n, s_next, a_next, phi_next, q[a_next], w, settings, rng, s_next, None)
    if truncated:
        e[:] = 0.0
    return a_next, n, delta


@njit(cache=True)
def is_full(n, capacity, max_features):
    """True when the basis may grow and has no room left for a new feature."""
    return n == capacity < max_features


def make_room(basis, max_features, w, e, scale, phi_s, phi_next):
    """Double the capacity of the basis and, with it, of the agent's arrays.

    Returns the new (basis, w, e, scale, phi_s, phi_next); the caller asks :func:`is_full` first.
    """
    capacity = min(2 * w.shape[0], max_features)
    return (
        grow(basis, capacity),
        grow_rows(w, capacity, 0.0),
        grow_rows(e, capacity, 0.0),
        grow_rows(scale, capacity, 1.0),
        grow_rows(phi_s, capacity, 0.0),
        grow_rows(phi_next, capacity, 0.0),
    )


def run_episode(
    basis,
    n,
    max_features,
    w,
    e,
    scale,
    phi_s,
    phi_next,
    q,
    lo,
    width,
    state,
    obs,
    max_steps,
    settings,
    rng,
):
    """A whole episode inside numba, from the task's ``state`` with first observation ``obs``.

    Returns (steps, return, status, n, basis, w, e, scale, phi_s, phi_next, state): the arrays
    are new objects when the basis grew. ``max_steps`` < 0: no cap.
    """
    s = scale_state(obs, lo, width)
    if is_full(n, w.shape[0], max_features):
        basis, w, e, scale, phi_s, phi_next = make_room(
            basis, max_features, w, e, scale, phi_s, phi_next
        )
    a, n = begin_episode(basis, n, w, e, phi_s, q, s, settings, rng)
    steps, total = 0, 0.0
    while True:
        state, reward, terminated = task_step(state, a)
        steps += 1
        total += reward
        truncated = not terminated and max_steps >= 0 and steps >= max_steps
        s_next = scale_state(task_observe(state), lo, width)
        if is_full(n, w.shape[0], max_features):
            basis, w, e, scale, phi_s, phi_next = make_room(
                basis, max_features, w, e, scale, phi_s, phi_next
            )
        a, n, delta = transition(
            basis,
            n,
            w,
            e,
            scale,
            phi_s,
            phi_next,
            q,
            s,
            a,
            reward,
            s_next,
            terminated,
            truncated,
            settings,
            rng,
        )
        if not math.isfinite(delta):
            return steps, total, STATUS_DIVERGED, n, basis, w, e, scale, phi_s, phi_next, state
        if terminated or truncated:
            return steps, total, STATUS_OK, n, basis, w, e, scale, phi_s, phi_next, state
        s = s_next
        phi_s, phi_next = phi_next, phi_s


def _unbound(*args):
    raise RuntimeError("a kernel template was called unspecialized: use specialize(basis.kernels)")


# The basis's kernels and the task's functions, bound by specialize(); here only so that the
# templates read as plain code.
features = refresh = observe = grow = task_step = task_observe = _unbound
_TEMPLATES = (visit, begin_episode, transition, make_room, run_episode)


@functools.cache
def specialize(basis_kernels, task=None) -> SimpleNamespace:
    """The templates compiled for one basis's ``kernels`` and, for ``.run_episode``, one task's
    ``(step, observe)``: ``.begin_episode``, ``.transition``, ``.make_room``, ``.run_episode``
    (each compiled on its first call, once per process)."""
    namespace = dict(globals())
    namespace.update(zip(("features", "refresh", "observe", "grow"), basis_kernels, strict=True))
    if task is not None:
        namespace.update(task_step=task[0], task_observe=task[1])
    for template in _TEMPLATES:
        copy = types.FunctionType(template.__code__, namespace, template.__name__)
        # Inlined into run_episode: a call that passes arrays costs reference counting per array.
        namespace[template.__name__] = njit(inline="always")(copy)
    return SimpleNamespace(**{t.__name__: namespace[t.__name__] for t in _TEMPLATES})
