"""The learner-agnostic episode, as numba templates over a task, a basis and a learner.

Both of an agent's paths are built from the same templates, so the same transitions give the
same numbers on both:

* :func:`begin_episode` - the learner's start of episode, features of the first state, the
  first action and the basis's visit to it;
* :func:`transition` - one environment transition: next features and action (Algorithm 1,
  lines 3-4), the basis's visit (lines 5-12), the learner's update (line 13), the basis's
  discovery from its TD error, and, for a learner that remembers transitions, relearning
  from them when the basis has changed (:func:`relearn`); before each update, the weights it
  may change enter the episode's journal (:func:`journal_weights`), which restores them after
  a divergence;
* :func:`make_room` - the one place where capacity grows: the basis, the weights, the step
  sizes, the learner's own arrays and the feature buffers, together, by doubling;
* :func:`run_episode` - the compiled path: a whole episode, the task's dynamics included.

The generic path calls the first three from Python around ``env.step``.

The templates call three families of kernels by name, bound by :func:`specialize`:

* the basis's :class:`okbc.bases.base.BasisKernels`: ``features``, ``refresh``, ``adapt``,
  ``grow``, ``discover``;
* the learner's :class:`LearnerKernels` (below): ``begin``, ``update``, ``grow``,
  ``exploration``, ``remember``, ``recall``, ``relearn``;
* the task's ``step`` and ``observe`` (:mod:`okbc.envs._base`), for ``run_episode`` only.

:func:`specialize` compiles a copy of the templates in which the first two families are one
basis's and one learner's functions, so every call is direct (a function passed as an
argument costs microseconds of dispatch per call). The task is not compiled in: every task has
the same ``step`` and ``observe`` signatures, so ``run_episode`` calls them through function
pointers (:func:`task_functions`, about 20 ns a step) and one compiled episode per basis and
learner serves every task and variant. ``phi`` arrays have shape
(capacity, n_actions); each travels with its ``active`` list of rows
(:mod:`okbc.bases.base`), and every sum over features runs over that list.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import math
import types
from pathlib import Path
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np
from numba.core import cgutils
from numba.core import types as nbtypes
from numba.core.errors import TypingError
from numba.experimental.function_type import _get_jit_address
from numba.extending import intrinsic

from okbc import _source
from okbc._jit import njit
from okbc._rng import integer, uniform
from okbc.bases.base import BasisKernels, every_row, grow_rows, scale_state

NEW_WEIGHT_CODES = {"zero": 0, "random": 1, "q": 2}
STATUS_OK, STATUS_DIVERGED = 0, 1

# What the templates read, whatever the learner: the first fields of every learner's settings
# (a one-element structured array: numba reads fields by name, and calls from Python type it at
# array speed; a NamedTuple costs microseconds per call).
COMMON_SETTINGS = (
    ("gamma", np.float64),
    ("new_weight", np.int64),  # NEW_WEIGHT_CODES: how a feature the basis creates starts
    ("new_weight_scale", np.float64),
    ("cluster_first", np.bool_),  # Algorithm 1's order: adapt the basis, then the update
    ("room", np.int64),  # the basis's room: rows one transition may create
    ("prior_value", np.float64),  # Q where no feature has learned: LinearAgent's prior_value
    ("rmax_prior", np.bool_),  # raise prior_value to reward / (1 - gamma) at every step
)

# Every task's compiled functions (okbc.envs._base): step(state, action) -> (state, reward,
# terminated) and observe(state) -> observation, states and observations float64[::1].
TASK_STATE = nbtypes.float64[::1]
TASK_STEP = nbtypes.FunctionType(
    nbtypes.Tuple((TASK_STATE, nbtypes.float64, nbtypes.boolean))(TASK_STATE, nbtypes.int64)
)
TASK_OBSERVE = nbtypes.FunctionType(TASK_STATE(TASK_STATE))


def _function_at(function_type):
    """A numba intrinsic that makes a first-class function of ``function_type`` from the
    address of a compiled function of that signature (numba's own calling convention, as
    :func:`task_functions` reads it). numba's own conversion of a function object costs about
    100 us per call from Python, every episode; an address is an int64 like any other."""

    @intrinsic
    def function_at(typingctx, address):
        def codegen(context, builder, signature, args):
            function = cgutils.create_struct_proxy(function_type)(context, builder)
            function.c_addr = cgutils.voidptr_t(None)
            function.py_addr = cgutils.voidptr_t(None)
            function.jit_addr = builder.inttoptr(args[0], cgutils.voidptr_t)
            return function._getvalue()

        return function_type(nbtypes.int64), codegen

    return function_at


step_at, observe_at = _function_at(TASK_STEP), _function_at(TASK_OBSERVE)


@functools.cache
def task_functions(step, observe) -> np.ndarray:
    """The addresses of a task's compiled ``step`` and ``observe`` (compiled for, or loaded
    from the disk cache at, the signatures every task has), for :func:`run_episode`. The
    dispatchers are module-level functions, so the code they point to stays loaded."""
    addresses = []
    for dispatcher, function_type in ((step, TASK_STEP), (observe, TASK_OBSERVE)):
        signature = function_type.signature
        contract = (
            "(okbc.envs._base: step -> (float64[::1] state, float reward, bool terminated), "
            "observe -> float64[::1])"
        )
        try:  # compiled for the arguments alone, so that the return type is numba's own
            dispatcher.compile(signature.args)
        except TypingError as exc:
            raise TypeError(
                f"a compiled task's {dispatcher.py_func.__qualname__} does not compile as "
                f"{signature} {contract}: {str(exc)[:300]}"
            ) from None
        returned = dispatcher.overloads[signature.args].signature.return_type
        if returned != signature.return_type:  # its bytes would be read as the wrong type
            raise TypeError(
                f"a compiled task's {dispatcher.py_func.__qualname__} does not compile as "
                f"{signature}: it returns {returned} {contract}"
            )
        addresses.append(_get_jit_address(dispatcher, signature))
    return np.array(addresses, dtype=np.int64)


# What one episode reports, filled by the templates on both paths: adding a metric is a field
# here and its line in record_step. The last three are for the agent's own checks, not records:
# which state dimensions left the basis's bounds (a bit each; dimensions 62 and up share the
# last), the lowest and highest scaled coordinate seen (the bounds scale to [0, 1]), and the
# least sum of the rewards before a step (0 before the first), so that the episode's highest
# return-to-go is its return less that sum.
EPISODE_RECORD = np.dtype(
    [
        ("steps", np.int64),
        ("return", np.float64),
        ("mean_abs_td_error", np.float64),
        ("truncated", np.bool_),  # ended by a time limit or step cap, not by the task
        ("outside_dims", np.int64),
        ("lowest", np.float64),
        ("highest", np.float64),
        ("lowest_prefix", np.float64),  # the least sum of the rewards before a step
    ]
)
CHECK_FIELDS = ("outside_dims", "lowest", "highest", "lowest_prefix")


@njit(cache=True)
def remember_nothing(arrays, s, a, reward, s_next, terminated, changed, settings):
    """``LearnerKernels.remember`` of a learner that keeps no transitions."""
    return 0


@njit(cache=True)
def recall_nothing(arrays, k, count):
    """``LearnerKernels.recall`` of a learner that keeps no transitions (never called)."""
    return np.empty(0), 0, 0.0, np.empty(0), False


@njit(cache=True)
def relearn_nothing(arrays, w, k, count, phi_s, active_s, a, phi_next, active_next, n, reward,
                    terminated, settings):  # fmt: skip
    """``LearnerKernels.relearn`` of a learner that keeps no transitions (never called)."""


class LearnerKernels(NamedTuple):
    """A learner's numba kernels; ``arrays`` is the learner's tuple of arrays, in the order its
    class declares them (``LinearAgent.arrays``), and ``settings`` its structured settings.

    ``begin(arrays, settings)``
        Start of an episode (clear the traces).
    ``update(arrays, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q_next,
    q_is_current, n, reward, terminated, settings)``
        Learn from (s, a, r, s', a'): change ``w[:n]`` (per-feature step multipliers
        ``scale``) and the learner's arrays; returns the TD error. ``phi_s[:, a]`` is
        phi(s, a), ``phi_next[:, a_next]`` is phi(s', a'), each non-zero only on its
        ``active`` rows; when ``terminated`` there is no s' (``a_next`` is -1) and nothing to
        bootstrap from. ``q_next`` holds Q(s', .) as the action was chosen by it, and
        ``q_is_current`` says whether it still is (the basis changed nothing since): then
        :func:`next_value` reads it instead of summing again.
    ``grow(arrays, capacity, settings) -> arrays``
        The same arrays with room for ``capacity`` features (new entries start as for a new
        feature: zero traces, zero statistics).
    ``exploration(arrays, settings) -> float``
        The probability of a random action now (epsilon-greedy; ties are always random).

    A learner whose statistics hold features from the time of each transition (online LSPI's
    A and b) may remember its latest transitions and relearn from them with the basis's
    current features; the others keep the defaults, which remember nothing:

    ``remember(arrays, s, a, reward, s_next, terminated, changed, settings) -> int``
        Called after each transition's update, with its scaled states and whether the basis
        changed features that existed before it; returns how many remembered transitions to
        relearn from now (0: none).
    ``recall(arrays, k, count) -> (s, a, reward, s_next, terminated)``
        The k-th of the latest ``count`` remembered transitions, oldest first.
    ``relearn(arrays, w, k, count, phi_s, active_s, a, phi_next, active_next, n, reward,
    terminated, settings)``
        Learn from the k-th of them, given its features now (``phi_next`` is not set when
        ``terminated``): k = 0 starts afresh, k = count - 1 ends (sets ``w``).
    """

    begin: Any
    update: Any
    grow: Any
    exploration: Any
    remember: Any = remember_nothing
    recall: Any = recall_nothing
    relearn: Any = relearn_nothing


def make_settings(fields: tuple, **values) -> np.ndarray:
    """A one-element structured array of ``fields`` holding ``values`` (all of them)."""
    dtype = np.dtype(list(fields))
    missing = set(dtype.names) - set(values)
    unknown = set(values) - set(dtype.names)
    if missing or unknown:
        raise TypeError(f"settings: missing {sorted(missing)}, unknown {sorted(unknown)}")
    settings = np.zeros(1, dtype=dtype)
    for name, value in values.items():
        settings[name] = value
    return settings


@njit(cache=True)
def q_value(phi, active, w, a):
    """Q(s, a) = phi(s, a)^T w, over the active rows in ascending order (the terms a sum over
    every row adds, in its order: the rows left out contribute exact zeros)."""
    total = 0.0
    dense = every_row(active)
    for k in range(active[0]):
        f = k if dense else active[k + 1]
        total += phi[f, a] * w[f]
    return total


@njit(cache=True)
def q_values(phi, active, w, q):
    """Q(s, a) for every action (Eq. 5), three actions per pass over the active rows with each
    sum in a register (accumulating in ``q`` goes through memory at every term); each sum adds
    the same terms in the same order as :func:`q_value`."""
    last = q.shape[0] - 1
    dense = every_row(active)
    for a0 in range(0, last + 1, 3):
        a1, a2 = min(a0 + 1, last), min(a0 + 2, last)  # repeats the last action at the end
        q0 = q1 = q2 = 0.0
        for k in range(active[0]):
            f = k if dense else active[k + 1]
            q0 += phi[f, a0] * w[f]
            q1 += phi[f, a1] * w[f]
            q2 += phi[f, a2] * w[f]
        q[a0], q[a1], q[a2] = q0, q1, q2


@njit(cache=True)
def next_value(phi_next, active_next, w, a_next, q_next, q_is_current):
    """Q(s', a'): read from ``q_next`` when it is current (:func:`q_values` summed the same
    terms in the same order: the same bits), else summed again."""
    if q_is_current:
        return q_next[a_next]
    return q_value(phi_next, active_next, w, a_next)


@njit(cache=True)
def step_size(settings, phi, active, a):
    """The learner's alpha, or with ``normalize_alpha`` alpha / phi(s, a)^T phi(s, a) (the
    normalised LMS step: the update moves Q(s, a) by the same fraction of the TD error whatever
    the features' norm, as a growing basis changes it)."""
    p = settings[0]
    if not p.normalize_alpha:
        return p.alpha
    norm = 0.0
    dense = every_row(active)
    for k in range(active[0]):
        f = k if dense else active[k + 1]
        norm += phi[f, a] * phi[f, a]
    return p.alpha / norm if norm > 0.0 else p.alpha


@njit(cache=True)
def trace_rows(e, traced, phi, active, a):
    """Put on the trace list ``traced`` (count first, as ``active``) every feature active for
    action ``a`` that is not on it. The list holds exactly the features whose trace is not 0,
    so these are the ones whose trace is 0; afterwards it holds every feature whose trace this
    step can change (the others decay from 0 to 0). Learners that keep one update only the
    listed features, and drop those whose trace became 0 (:func:`untrace`)."""
    count = traced[0]
    for k in range(1, active[0] + 1):
        f = active[k]
        if e[f] == 0.0 and phi[f, a] != 0.0:
            count += 1
            traced[count] = f
    traced[0] = count


@njit(cache=True)
def traces_are_dense(traced, n):
    """Whether the learner should update every feature, in order: once most features carry a
    trace (a dense basis's all do), a pass over all n costs less than the list's indirection.
    The list is then marked as holding every feature (count -1) until the episode ends."""
    if 2 * traced[0] > n:
        traced[0] = -1
    return traced[0] < 0


@njit(cache=True)
def untrace(e, traced, k):
    """Drop entry ``k`` of the trace list if its trace is 0; the next entry to visit (the
    order of the list is free: each feature's update is its own)."""
    if e[traced[k]] != 0.0:
        return k + 1
    traced[k] = traced[traced[0]]
    traced[0] -= 1
    return k


@njit(cache=True)
def clear_traces(e, traced):
    """Zero every trace and empty the trace list: only the listed features carry one (the
    list holds exactly them), so an episode's start costs what the last episode touched; a list
    marked as holding every feature (count -1) clears them all."""
    if traced[0] < 0:
        for f in range(e.shape[0]):
            e[f] = 0.0
    else:
        for k in range(1, traced[0] + 1):
            e[traced[k]] = 0.0
    traced[0] = 0


def new_journal(capacity: int) -> tuple:
    """An episode journal (:func:`journal_weights`) for ``capacity`` features, off until its
    count is set to 0; ``new_journal(0)`` is one that stays off."""
    return (
        np.full(capacity + 1, -1, dtype=np.int64),  # rows, count first
        np.zeros(capacity),  # values
        np.zeros(capacity, dtype=np.int64),  # marks
        np.zeros(1, dtype=np.int64),  # epoch
    )


@njit(cache=True)
def journal_weights(journal, w, active, n):
    """Before an update over ``active``'s rows, note the weights it may change for the first
    time this episode, so that a divergence restores them (:class:`LinearAgent`'s journal).

    ``journal`` is (rows, values, marks, epoch): ``rows`` lists the noted features (count
    first), ``values[f]`` holds w[f] as the episode found it, and ``marks[f] == epoch[0]`` says
    f is noted. Once most features are noted (a dense basis: at the first update), every
    weight is copied instead and the count is -1: the journal then holds all of w. A count of
    -1 at the start (a learner or basis the journal does not serve) turns it off.
    """
    rows, values, marks, epoch = journal
    if rows[0] < 0:
        return
    if 2 * (rows[0] + active[0]) > n:
        for f in range(n):
            if marks[f] != epoch[0]:
                values[f] = w[f]
        rows[0] = -1
        return
    for k in range(1, active[0] + 1):
        f = active[k]
        if marks[f] != epoch[0]:
            marks[f] = epoch[0]
            values[f] = w[f]
            rows[0] += 1
            rows[rows[0]] = f


@njit(cache=True)
def select_action(q, epsilon, rng):
    """Greedy in Q (Algorithm 1, line 4) with ties broken at random; epsilon-greedy if > 0."""
    n_actions = q.shape[0]
    if epsilon > 0.0 and uniform(rng) < epsilon:
        return integer(rng, n_actions)
    best, ties, first = q[0], 1, 0  # loops, not q.max(): a second of compiling saved
    for a in range(1, n_actions):
        if q[a] > best:
            best, ties, first = q[a], 1, a
        elif q[a] == best:
            ties += 1
    if ties == 1:
        return first
    pick = integer(rng, ties)
    for a in range(n_actions):
        if q[a] == best:
            if pick == 0:
                return a
            pick -= 1
    return n_actions - 1  # unreachable


@njit(cache=True)
def constant_exploration(arrays, settings):
    """``LearnerKernels.exploration`` for a learner with a fixed ``epsilon`` setting."""
    return settings[0].epsilon


@njit(cache=True)
def record_state(record, s):
    """Note in the record where the scaled state ``s`` lies outside [0, 1] (the bounds)."""
    r = record[0]
    for i in range(s.shape[0]):
        if s[i] < 0.0 or s[i] > 1.0:
            r.outside_dims |= np.int64(1) << min(i, 62)
            r.lowest = min(r.lowest, s[i])
            r.highest = max(r.highest, s[i])


@njit(cache=True)
def record_step(record, reward, delta):
    """Add one transition to the episode's record (:data:`EPISODE_RECORD`)."""
    r = record[0]
    r.steps += 1
    r.lowest_prefix = min(r.lowest_prefix, r["return"])
    r["return"] += reward
    r.mean_abs_td_error += (abs(delta) - r.mean_abs_td_error) / r.steps


def visit(
    basis, n, s, a, phi_s, active_s, q, w, delta, settings, rng, s_prev, phi_prev, active_prev
):
    """Let the basis adapt to x = (s, a) (Algorithm 1, lines 5-12); returns the new size,
    whether any feature changed or was created, and whether one of the existing ones changed.

    ``q`` holds Q(s, .) before the visit and ``delta`` the latest TD error (for a basis that
    grows where the error is). The features that changed are recomputed in ``phi_s`` and, when
    ``phi_prev`` is given (Algorithm 1's order), in ``phi_prev`` at ``s_prev``, so that the
    update sees the basis after the visit; each created feature gets its weight (line 8).
    """
    n_new, first, last = adapt(basis, n, s, a, phi_s, active_s, delta)
    if first == 0 and last == n_new > 1:  # all changed (normalised features): one pass
        features(basis, n_new, s, phi_s, active_s)
        if phi_prev is not None:
            features(basis, n_new, s_prev, phi_prev, active_prev)
    else:
        for f in range(first, last):
            refresh(basis, f, s, phi_s, active_s)
            if phi_prev is not None:
                refresh(basis, f, s_prev, phi_prev, active_prev)
    p = settings[0]
    for f in range(n, n_new):
        if p.new_weight == 1:
            w[f] = p.new_weight_scale * (2.0 * uniform(rng) - 1.0)
        elif p.new_weight == 2:
            w[f] = q[feature_action(phi_s, f, a)]
        else:
            w[f] = 0.0
    return n_new, first < last or n_new != n, first < min(last, n)


@njit(cache=True)
def feature_action(phi, f, a):
    """The action whose Q a new feature f starts from: the visited one where f is active for it
    (a feature of every action, as the paper's clusters), else the first action f serves (a
    feature of one action's block)."""
    if phi[f, a] != 0.0:
        return a
    for b in range(phi.shape[1]):
        if phi[f, b] != 0.0:
            return b
    return a


def begin_episode(basis, n, w, learner, phi_s, active_s, q, s, settings, rng):
    """Start the learner's episode, choose the first action, visit the first pair; (a, n)."""
    learner_begin(learner, settings)
    features(basis, n, s, phi_s, active_s)
    q_values(phi_s, active_s, w, q)
    a = select_action(q, learner_exploration(learner, settings), rng)
    n = visit(basis, n, s, a, phi_s, active_s, q, w, 0.0, settings, rng, s, None, None)[0]
    return a, n


def transition(
    basis,
    n,
    w,
    scale,
    learner,
    phi_s,
    active_s,
    phi_next,
    active_next,
    q,
    s,
    a,
    reward,
    s_next,
    terminated,
    last_delta,
    journal,
    record,
    settings,
    rng,
):
    """Learn from (s, a, r, s'); returns (a', n, delta). ``phi_next`` and ``active_next``
    receive phi(s', .).

    Terminated: no bootstrap. Truncated is not this function's business: it bootstraps from
    Q(s', a') like any other step, and the next episode's ``begin`` clears the traces. The
    basis adapts with the TD error of the previous transition when it goes first
    (``cluster_first``: ``last_delta``, 0 on the first), with this one's otherwise; after the
    update it discovers from this one's, at (s, a), and phi(s', .) is recomputed if it did.

    The learner learns Q - prior_value (:func:`learned_reward`); the record keeps the reward.
    """
    learned = learned_reward(reward, terminated, settings)
    if terminated:
        journal_weights(journal, w, active_s, n)
        delta = learner_update(
            learner, w, scale, phi_s, active_s, a, phi_next, active_next, -1, q, False, n,
            learned, True, settings,
        )  # fmt: skip
        n_new = discover(basis, n, s, a, phi_s, active_s, delta, w)
        count = learner_remember(learner, s, a, learned, s_next, True, n_new != n, settings)
        if count > 0:
            relearn(basis, n_new, w, learner, count, q, settings)
        record_step(record, reward, delta)
        return -1, n_new, delta
    record_state(record, s_next)  # a terminal state's features are never used: not checked
    features(basis, n, s_next, phi_next, active_next)
    q_values(phi_next, active_next, w, q)
    a_next = select_action(q, learner_exploration(learner, settings), rng)
    p = settings[0]
    if p.cluster_first:
        n, changed, moved = visit(
            basis, n, s_next, a_next, phi_next, active_next, q, w, last_delta, settings, rng,
            s, phi_s, active_s,
        )  # fmt: skip
        journal_weights(journal, w, active_s, n)
        delta = learner_update(
            learner, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q,
            not changed, n, learned, False, settings,
        )  # fmt: skip
    else:  # q is Q(s', .) of these features and weights: the update comes first
        journal_weights(journal, w, active_s, n)
        delta = learner_update(
            learner, w, scale, phi_s, active_s, a, phi_next, active_next, a_next, q, True, n,
            learned, False, settings,
        )  # fmt: skip
        n, _, moved = visit(
            basis, n, s_next, a_next, phi_next, active_next, q, w, delta, settings, rng,
            s_next, None, None,
        )  # fmt: skip
    n_new = discover(basis, n, s, a, phi_s, active_s, delta, w)
    if n_new != n:
        features(basis, n_new, s_next, phi_next, active_next)
    # A feature the visit creates is 0 at every earlier state it was not created for, as the
    # learner's statistics assume; one that moved, or a discovery (which may deactivate its
    # parents), changes features the statistics hold.
    count = learner_remember(learner, s, a, learned, s_next, False, moved or n_new != n, settings)
    if count > 0:
        relearn(basis, n_new, w, learner, count, q, settings)
    record_step(record, reward, delta)
    return a_next, n_new, delta


@njit(cache=True)
def learned_reward(reward, terminated, settings):
    """The reward the learner learns Q - prior_value from: with Q = prior_value + phi^T w,
    r + gamma Q(s') - Q(s) is (r - (1 - gamma) prior_value) + gamma phi'^T w - phi^T w, and at
    a terminal state (no Q(s')) r - prior_value - phi^T w. So zero weights say Q = prior_value
    wherever nothing was learned, for every basis and learner; prior_value = 0 learns from the
    reward itself, bit for bit. With ``rmax_prior`` the prior first rises to R-max's bound of
    this reward, r / (1 - gamma) (the value of receiving it at every step), in ``settings``
    itself: the agent reads it back after the episode."""
    p = settings[0]
    if p.rmax_prior:
        p.prior_value = max(p.prior_value, reward / (1.0 - p.gamma))
    if terminated:
        return reward - p.prior_value
    return reward - (1.0 - p.gamma) * p.prior_value


def relearn(basis, n, w, learner, count, q, settings):
    """Let the learner relearn from the latest ``count`` transitions it remembers, each with
    the basis's features as they are now (the statistics of a growing basis otherwise keep
    every transition's features as they were at its time). ``q`` is only read for its size."""
    capacity = w.shape[0]
    phi_s, phi_next = np.zeros((capacity, q.shape[0])), np.zeros((capacity, q.shape[0]))
    active_s, active_next = np.zeros(capacity + 1, np.int64), np.zeros(capacity + 1, np.int64)
    for k in range(count):
        s, a, reward, s_next, terminated = learner_recall(learner, k, count)
        features(basis, n, s, phi_s, active_s)
        if not terminated:
            features(basis, n, s_next, phi_next, active_next)
        learner_relearn(
            learner, w, k, count, phi_s, active_s, a, phi_next, active_next, n, reward,
            terminated, settings,
        )  # fmt: skip


@njit(cache=True)
def is_full(n, capacity, max_features, room):
    """True when the basis may grow and has fewer than ``room`` rows free (the most one
    transition may create)."""
    return n + room > capacity and capacity < max_features


def make_room(basis, max_features, w, scale, learner, phi_s, active_s, phi_next, active_next,
              settings):  # fmt: skip
    """Double the capacity of the basis and, with it, of every array the agent has.

    Returns the new (basis, w, scale, learner, phi_s, active_s, phi_next, active_next); the
    caller asks :func:`is_full` first.
    """
    capacity = min(2 * w.shape[0], max_features)
    return (
        basis_grow(basis, capacity),
        grow_rows(w, capacity, 0.0),
        grow_rows(scale, capacity, 1.0),
        learner_grow(learner, capacity, settings),
        grow_rows(phi_s, capacity, 0.0),
        grow_rows(active_s, capacity + 1, 0),
        grow_rows(phi_next, capacity, 0.0),
        grow_rows(active_next, capacity + 1, 0),
    )


def run_episode(
    task,
    basis,
    n,
    max_features,
    w,
    scale,
    learner,
    phi_s,
    active_s,
    phi_next,
    active_next,
    q,
    lo,
    span,
    state,
    obs,
    max_steps,
    rewards,
    journal,
    record,
    settings,
    rng,
):
    """A whole episode inside numba, from the task's ``state`` with first observation ``obs``;
    ``task`` holds the addresses of its ``step`` and ``observe`` (:func:`task_functions`), and
    ``rewards`` its (reward_scale, reward_shift): each reward r is reward_scale r + reward_shift,
    as the env's ``step`` makes it.

    Fills ``record``; returns (status, n, basis, w, scale, learner, phi_s, active_s, phi_next,
    active_next, state): the arrays are new objects when the basis grew. ``max_steps`` < 0: no
    cap.
    """
    task_step, task_observe = step_at(task[0]), observe_at(task[1])
    s = scale_state(obs, lo, span)
    if is_full(n, w.shape[0], max_features, settings[0].room):
        basis, w, scale, learner, phi_s, active_s, phi_next, active_next = make_room(
            basis, max_features, w, scale, learner, phi_s, active_s, phi_next, active_next,
            settings,
        )  # fmt: skip
    a, n = begin_episode(basis, n, w, learner, phi_s, active_s, q, s, settings, rng)
    delta = 0.0
    while True:
        state, reward, terminated = task_step(state, a)
        reward = reward * rewards[0] + rewards[1]
        s_next = scale_state(task_observe(state), lo, span)
        if is_full(n, w.shape[0], max_features, settings[0].room):
            basis, w, scale, learner, phi_s, active_s, phi_next, active_next = make_room(
                basis, max_features, w, scale, learner, phi_s, active_s, phi_next,
                active_next, settings,
            )  # fmt: skip
        a, n, delta = transition(
            basis,
            n,
            w,
            scale,
            learner,
            phi_s,
            active_s,
            phi_next,
            active_next,
            q,
            s,
            a,
            reward,
            s_next,
            terminated,
            delta,
            journal,
            record,
            settings,
            rng,
        )
        status = STATUS_OK if math.isfinite(delta) else STATUS_DIVERGED
        truncated = max_steps >= 0 and record[0].steps >= max_steps
        if status == STATUS_DIVERGED or terminated or truncated:
            record[0].truncated = truncated and not terminated
            return (
                status, n, basis, w, scale, learner, phi_s, active_s, phi_next, active_next,
                state,
            )  # fmt: skip
        s = s_next
        phi_s, phi_next = phi_next, phi_s
        active_s, active_next = active_next, active_s


@njit(inline="always", cache=True)
def relearn_never(basis, n, w, learner, count, q, settings):
    """``relearn`` of a learner that remembers nothing (``count`` is always 0): bound in its
    place so that such a learner does not compile the relearning template it never runs."""


def _unbound(*args):
    raise RuntimeError("a kernel template was called unspecialized: use specialize()")


# The kernels bound by specialize(); here only so that the templates read as plain code.
features = refresh = adapt = basis_grow = discover = _unbound
learner_begin = learner_update = learner_grow = learner_exploration = _unbound
learner_remember = learner_recall = learner_relearn = _unbound
_TEMPLATES = (visit, begin_episode, transition, relearn, make_room, run_episode)


@functools.cache
def specialize(basis: BasisKernels, learner: LearnerKernels) -> SimpleNamespace:
    """The templates compiled for one basis's and one learner's kernels: ``.begin_episode``,
    ``.transition``, ``.make_room``, ``.run_episode`` (each compiled on its first call, then
    cached on disk; ``run_episode`` serves every task).

    numba's disk cache tells functions apart by name and signature, and a specialised copy
    has its template's signature: each copy is named after the kernels it binds and okbc's
    source, so that two specialisations never share a cache entry and a change anywhere in
    okbc (numba only watches the copy's own file) compiles them afresh.
    """
    namespace = dict(globals())
    bound = dict(
        features=basis.features,
        refresh=basis.refresh,
        adapt=basis.adapt,
        basis_grow=basis.grow,
        discover=basis.discover,
    )
    bound.update({f"learner_{name}": kernel for name, kernel in learner._asdict().items()})
    namespace.update(bound)
    names = sorted(f"{k}={v.py_func.__module__}.{v.py_func.__qualname__}" for k, v in bound.items())
    # A basis or learner of the user's own, outside okbc, is inlined too: its module's code
    # names the copy as well, so that editing it compiles the copy afresh.
    files = {str(Path(inspect.getfile(v.py_func)).resolve()) for v in bound.values()}
    outside = sorted(files - _source.own_files())
    own_code = [_source.code_of(Path(f).read_text(encoding="utf-8")) for f in outside]
    key = hashlib.sha256("\n".join([_source.digest(), *names, *own_code]).encode()).hexdigest()[:16]
    for template in _TEMPLATES:
        if template is relearn and learner.remember is remember_nothing:
            namespace["relearn"] = relearn_never
            continue
        copy = types.FunctionType(template.__code__, namespace, template.__name__)
        copy.__qualname__ = f"{template.__name__}_{key}"
        # Inlined into run_episode: a call that passes arrays costs reference counting per array.
        namespace[template.__name__] = njit(inline="always", cache=True)(copy)
    return SimpleNamespace(**{t.__name__: namespace[t.__name__] for t in _TEMPLATES})
