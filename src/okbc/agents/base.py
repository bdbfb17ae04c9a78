"""The learner contract: what every okbc agent shares, and the little a learner declares.

An agent is a linear Q-function ``Q(s, a) = w . phi(s, a)`` over an okbc basis, learned by one
learner on two paths with one algorithm. The **compiled** path runs whole episodes inside numba
(task dynamics, basis and update); it serves okbc's own tasks, also behind ``gymnasium.make``'s
standard wrappers. The **generic** path steps any ``gymnasium.Env`` with a 1-D Box observation
and Discrete actions from Python and calls the same numba kernels, so the same transitions give
identical numbers on both (:mod:`okbc.agents._kernels`).

A learner is one module: its numba kernels (:class:`okbc.agents._kernels.LearnerKernels`) and a
:class:`LinearAgent` subclass that declares

* ``name``: its key in ``okbc.agents.LEARNERS``, and ``title``: its name in figures;
* ``kernels``: its ``LearnerKernels``;
* ``settings_fields``: the numba fields its kernels read (after ``COMMON_SETTINGS``), filled
  by ``learner_settings()``;
* ``array_names`` and ``new_arrays(capacity)``: its own arrays by name (traces, statistics),
  and ``scratch_names``, those of them that hold nothing to save (a trace list: rebuilt empty on
  load, never read from a file); ``check_arrays`` refuses values of a loaded file that its
  kernels may not be given (an index out of range); ``trace_names``, for a learner whose update
  changes only the weights and traces of the features on its trace list ``traced`` (which
  holds exactly those whose traces are not 0): its traces, cleared and restored through the
  list, and its weights journalled, so that over a fixed basis an episode costs what it touches;
* its constructor: its settings, validated there, stored under their own names (they are what
  ``get_params``, ``save`` and ``okbc info`` report).

Everything else - both episode paths, growth, snapshot and restore on divergence, save and
load, callbacks, ``predict`` - is here and iterates over the declared arrays.
"""

from __future__ import annotations

import inspect
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit
from numpy.typing import ArrayLike
from tqdm import tqdm

from okbc import _rng
from okbc._io import DisplayStream, atomic_savez
from okbc._warn import warn
from okbc.agents import _file
from okbc.agents import _kernels as K
from okbc.bases import BASES, Basis
from okbc.bases.base import FixedBasis, UnboundedSpaceError, scale_state
from okbc.envs import OkbcEnv
from okbc.envs._base import CompiledTask
from okbc.validation import MAX_COUNT, check_bool, check_choice, check_in_range, check_int

PATHS = ("auto", "compiled", "generic")
# The longest episode learn() runs unless told otherwise: an env with no time limit of its own
# would otherwise never end (the record's "truncated" says where the cap cut one).
MAX_EPISODE_STEPS = 100_000
# Each episode's record, by name: the learn() dict, the run CSVs and the figures use these keys.
EPISODE_KEYS = tuple(n for n in K.EPISODE_RECORD.names if n not in K.CHECK_FIELDS)
RECORD_KEYS = ("episode", *EPISODE_KEYS, "basis_size", "seconds")
# Constructor arguments that are not settings of the learner.
NOT_SETTINGS = frozenset({"self", "env", "basis", "seed", "path"})
# Wrappers that change nothing the agent sees, so the compiled path may look through them.
_TRANSPARENT_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)

Callback = Callable[[dict, "LinearAgent"], bool | None]


class DivergenceError(FloatingPointError):
    """The TD error became non-finite; the agent was restored to its state before the episode."""


def resolve_alpha(alpha: float | None, basis: Basis) -> float:
    """A step size in (0, inf), or the basis's default for ``None``."""
    check_basis(basis)
    if alpha is None:
        return basis.default_alpha
    return check_in_range("alpha", alpha, 0.0, np.inf, low_open=True, high_open=True)


def resolve_normalize_alpha(normalize_alpha: bool | None, basis: Basis) -> bool:
    """Whether the step is alpha / phi^T phi: as given, or the basis's default for ``None``."""
    if normalize_alpha is None:
        return check_basis(basis).default_normalize_alpha
    return check_bool("normalize_alpha", normalize_alpha)


RUNNING_PRIOR = "max_return"  # the highest return-to-go seen (gamma = 1)
RMAX_PRIOR = "max_reward"  # R-max's bound from the highest reward seen (gamma < 1)
RUNNING_PRIORS = (RUNNING_PRIOR, RMAX_PRIOR)
# float32's relative rounding: how far a float32 observation of a bound may lie beyond it
FLOAT32_EPS = float(np.finfo(np.float32).eps)


def resolve_prior_value(prior_value: float | str, gamma: float) -> float | str:
    """A finite prior value, ``"max_return"`` (with gamma = 1 only) or ``"max_reward"``
    (gamma < 1 only)."""
    if prior_value == RUNNING_PRIOR and gamma != 1.0:
        raise ValueError(
            f"prior_value='max_return' takes gamma=1 (the undiscounted return-to-go is its "
            f"bound), got gamma={gamma!r}; give 'max_reward' or a number instead"
        )
    if prior_value == RMAX_PRIOR and gamma == 1.0:
        raise ValueError(
            "prior_value='max_reward' takes gamma < 1 (its bound is the highest reward / "
            "(1 - gamma)), got gamma=1.0; give 'max_return' or a number instead"
        )
    if prior_value in RUNNING_PRIORS:
        return prior_value
    if isinstance(prior_value, str):
        raise ValueError(
            f"prior_value must be a number, 'max_return' or 'max_reward', got {prior_value!r}"
        )
    return check_in_range(
        "prior_value", prior_value, -np.inf, np.inf, low_open=True, high_open=True
    )


def check_basis(basis: object) -> Basis:
    if not isinstance(basis, Basis):
        names = ", ".join(cls.__name__ for cls in BASES.values())
        raise TypeError(f"basis must be an okbc basis ({names}), got {basis!r}")
    return basis


class LinearAgent:
    """Base class of okbc's learners (see the module docstring for what a subclass declares).

    Parameters shared by every learner
    ----------------------------------
    env : gymnasium.Env, str or None
        1-D Box observations, Discrete actions; a registered id is made with ``gym.make``.
        ``None`` only when loading for ``predict``.
    basis : okbc.bases.Basis
        The features; a growing basis grows the weights and the learner's arrays with it.
    gamma : float in [0, 1], default 1.0
        Discount (the paper: 1).
    seed : int or None
        Seeds the environment's first reset and the agent's own generator.
    path : {"auto", "compiled", "generic"}, default "auto"
        ``"auto"`` compiles whenever the environment allows it.
    prior_value : float, "max_return" or "max_reward", default 0.0 (a learner that takes it)
        Q where nothing has been learned: Q(s, a) = prior_value + phi(s, a)^T w, so zero
        weights mean the prior (the learner learns Q - prior_value, :func:`okbc.agents.
        _kernels.learned_reward`; greedy actions are the same for any prior over the same
        weights). A number is fixed; ``"max_return"`` is optimism relative to the returns seen:
        the highest return-to-go of any state of any episode so far, 0 before one is above 0
        (so with rewards below 0, as Q = 0 always was), raised after every episode, and with
        rewards scaled by c > 0 it scales by c. Needs gamma = 1 (the undiscounted
        return-to-go is the bound). ``"max_reward"`` (gamma < 1) is R-max's bound instead: the
        value of the highest reward seen so far received at every step, r_max / (1 - gamma),
        or 0 while that is below 0 (a terminal state's value), raised at every step (so from
        the first one); with the rewards shifted by c it shifts by c / (1 - gamma) once
        r_max + c > 0, which leaves the learned rewards r - (1 - gamma) prior_value as they
        were, less the highest reward so far.
    """

    name: ClassVar[str]
    title: ClassVar[str]  # its name in figures and reports
    kernels: ClassVar[K.LearnerKernels]
    settings_fields: ClassVar[tuple[tuple[str, Any], ...]]
    array_names: ClassVar[tuple[str, ...]]
    scratch_names: ClassVar[tuple[str, ...]] = ()
    trace_names: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        gamma: float = 1.0,
        seed: int | None = None,
        path: str = "auto",
        prior_value: float | str = 0.0,
    ) -> None:
        env = resolve_env(env)
        self.basis = check_basis(basis)
        self.gamma = check_in_range("gamma", gamma, 0.0, 1.0)
        self.prior_value = resolve_prior_value(prior_value, self.gamma)
        # The prior the next episode learns with (saved with the agent).
        self.current_prior = 0.0 if prior_value in RUNNING_PRIORS else self.prior_value
        self.path = check_choice("path", path, PATHS)
        if seed is not None:
            check_int("seed", seed, 0)
        self.seed = seed
        self.env = env
        self.episodes_done = 0
        self._steps_learned = 0  # in this process, for the basis's growth warning
        self._growth_warned = self._bounds_warned = False
        self._env_seeded = False
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._env_seed = int(seeds[0].generate_state(1)[0])
        self._rng = _rng.new_state(seeds[1])
        self._compiled = None
        self._predict_rng: np.random.Generator | None = None
        if env is not None:
            observation_space, n_actions = check_spaces(env)
            try:
                basis.bind(observation_space, n_actions)
            except UnboundedSpaceError as exc:
                hint = suggested_bounds(env, exc.dims)
                raise UnboundedSpaceError(f"{exc}{hint}", exc.dims) from None
            if self.feature_limit() is not None:
                basis.limit(self.feature_limit())
            self._compiled = self._resolve_path(env)
            self._allocate()

    # -- what a learner declares -----------------------------------------------------------

    def learner_settings(self) -> dict[str, Any]:
        """Values of ``settings_fields``, by name."""
        raise NotImplementedError

    def new_arrays(self, capacity: int) -> dict[str, np.ndarray]:
        """The learner's arrays (``array_names``) for ``capacity`` features, as at the start."""
        raise NotImplementedError

    def check_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Refuse (ValueError) saved learner arrays, of the right shapes and dtypes, whose
        values the kernels may not be given: an index out of range, a negative count."""

    def feature_limit(self) -> int | None:
        """The most features this learner accepts (the basis is limited to it), or None."""
        return None

    # -- set-up --------------------------------------------------------------------------------

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        """The learner's settings: its constructor's arguments, less env, basis, seed, path."""
        signature = inspect.signature(cls.__init__)
        return tuple(
            n
            for n, p in signature.parameters.items()
            if n not in NOT_SETTINGS and p.kind is p.POSITIONAL_OR_KEYWORD
        )

    def get_params(self) -> dict[str, Any]:
        """Every setting as it resolved (``alpha=None`` shows the basis's default), plus
        ``seed`` and ``path``: enough to build the same agent again."""
        params = {name: getattr(self, name) for name in self.parameter_names()}
        return {**params, "seed": self.seed, "path": self.path}

    def _allocate(self) -> None:
        cap = self.basis.capacity
        self._buffers(cap)
        self.w = np.zeros(cap)
        self.scale = self.basis.step_scale()
        self.arrays = self.new_arrays(cap)

    def _buffers(self, capacity: int) -> None:
        """The kernels and the scratch buffers of an agent whose arrays are set elsewhere."""
        self._episode = K.specialize(self.basis.kernels, self.kernels)
        self._new_features(capacity)
        self._q = np.zeros(self.basis.n_actions)
        # The weights' journal (K.journal_weights): the snapshot before each episode then
        # copies nothing of size capacity. Over a fixed basis only (a growing one replaces the
        # arrays as it grows, and its snapshot copies them anyway), for a learner that changes
        # only the weights it traces.
        self._journals = bool(self.trace_names) and isinstance(self.basis, FixedBasis)
        self._journal = K.new_journal(capacity if self._journals else 0)

    def _new_features(self, capacity: int) -> None:
        """Empty feature buffers: (phi_s, active_s, phi_next, active_next)."""
        m = self.basis.n_actions
        active = np.zeros(capacity + 1, dtype=np.int64)
        self._phi = (np.zeros((capacity, m)), active, np.zeros((capacity, m)), active.copy())

    def _resolve_path(self, env: gym.Env) -> CompiledTask | None:
        """The task's compiled functions and step cap, or ``None`` for the generic path."""
        task, why_not = compiled_task_of(env)
        if self.path == "compiled" and task is None:
            raise ValueError(f"path='compiled' is not possible for this environment: {why_not}")
        return None if self.path == "generic" else task

    @property
    def uses_compiled_path(self) -> bool:
        return self._compiled is not None

    @property
    def settings(self) -> np.ndarray:
        """The constants the numba kernels read: ``COMMON_SETTINGS`` and the learner's."""
        b = self.basis
        return K.make_settings(
            K.COMMON_SETTINGS + self.settings_fields,
            gamma=self.gamma,
            new_weight=K.NEW_WEIGHT_CODES[b.new_weight],
            new_weight_scale=b.new_weight_scale,
            cluster_first=b.update_order == "cluster_first",
            room=b.room,
            prior_value=self.current_prior,
            rmax_prior=self.prior_value == RMAX_PRIOR,
            **self.learner_settings(),
        )

    @property
    def _learner(self) -> tuple:
        return tuple(self.arrays[name] for name in self.array_names)

    @_learner.setter
    def _learner(self, arrays: tuple) -> None:
        self.arrays = dict(zip(self.array_names, arrays, strict=True))

    # -- learning ------------------------------------------------------------------------------

    def learn(
        self,
        episodes: int | None = None,
        callback: Callback | None = None,
        max_episode_steps: int | None = MAX_EPISODE_STEPS,
        progress_bar: bool = False,
        total_timesteps: int | None = None,
    ) -> dict[str, np.ndarray]:
        """Run up to ``episodes`` learning episodes, or episodes until ``total_timesteps``
        steps (Stable-Baselines3's budget: the last episode is cut there, as a truncation);
        give one of the two. Returns per-episode arrays.

        Keys (:data:`RECORD_KEYS`): ``episode`` (counting from 0 over the agent's life),
        ``steps``, ``return``, ``mean_abs_td_error``, ``truncated`` (the episode ended by a
        time limit or step cap, not by the task), ``basis_size`` (features after the episode)
        and ``seconds``. ``callback(record, agent)``, if given, is called after every episode
        with that episode's record (a dict of those keys); returning ``False`` stops learning
        there, as in Stable-Baselines3. ``max_episode_steps`` cuts an episode that is still
        running after that many steps (a truncation, as a ``TimeLimit`` would; the env's own
        limit applies too when it is shorter); ``None``: no cap beyond the env's own, so an env
        that never ends runs for ever. ``progress_bar`` shows a tqdm bar over the episodes, as
        in Stable-Baselines3.
        """
        if (episodes is None) == (total_timesteps is None):
            raise TypeError(
                "learn() takes episodes or total_timesteps, one of the two, got "
                f"episodes={episodes!r}, total_timesteps={total_timesteps!r}"
            )
        if total_timesteps is not None:
            check_int("total_timesteps", total_timesteps, 1, MAX_COUNT)
            episodes = total_timesteps  # at most one episode per step
        check_int("episodes", episodes, 1)
        if self.episodes_done + episodes > MAX_COUNT:
            raise ValueError(
                f"this agent has learned {self.episodes_done:,} episodes: {episodes:,} more "
                f"would pass okbc's limit on every saved count, 2**53 = {MAX_COUNT:,}"
            )
        if max_episode_steps is not None:
            check_int("max_episode_steps", max_episode_steps, 1)
        if self.env is None:
            raise RuntimeError("this agent has no environment: pass env= to load()")
        if callback is not None and not callable(callback):
            raise TypeError(f"callback must be callable(record, agent), got {callback!r}")
        check_bool("progress_bar", progress_bar)
        display = DisplayStream(sys.stderr) if progress_bar else None  # never fails learning
        unit = "episode" if total_timesteps is None else "step"
        total = episodes if total_timesteps is None else total_timesteps
        with tqdm(total=total, unit=unit, disable=not progress_bar, file=display) as bar:
            return self._learn(episodes, callback, max_episode_steps, bar, total_timesteps)

    def _learn(
        self, episodes, callback, max_episode_steps, bar, total_timesteps=None
    ) -> dict[str, np.ndarray]:
        settings = self.settings
        records: dict[str, list] = {k: [] for k in RECORD_KEYS}
        steps_left = total_timesteps
        for _ in range(episodes):
            if steps_left is not None:
                if steps_left <= 0:
                    break
                caps = [c for c in (max_episode_steps, steps_left) if c is not None]
                max_episode_steps = min(caps)
            snapshot = self._snapshot()
            start = time.perf_counter()
            obs = self._reset()
            record = np.zeros(1, dtype=K.EPISODE_RECORD)
            record["lowest"], record["highest"] = np.inf, -np.inf
            run = self._compiled_episode if self._compiled is not None else self._generic_episode
            diverged = run(obs, settings, record, max_episode_steps)
            if not diverged and not self._weights_finite(snapshot):
                diverged = True
            if diverged:
                self._restore(snapshot)
                settings_text = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
                raise DivergenceError(
                    f"the TD error became non-finite at step {record[0]['steps']} of episode "
                    f"{self.episodes_done} ({type(self).__name__}: {settings_text}; "
                    f"basis={self.basis!r}); the agent was restored to its state before that "
                    "episode. A smaller step size usually helps."
                )
            row = {
                "episode": self.episodes_done,
                **{k: record[0][k].item() for k in EPISODE_KEYS},
                "basis_size": self.basis.n_features,
                "seconds": time.perf_counter() - start,
            }
            for key in RECORD_KEYS:
                records[key].append(row[key])
            self._warn_of_bounds(record[0])
            if self.prior_value == RUNNING_PRIOR:
                best_to_go = record[0]["return"] - record[0]["lowest_prefix"]
                if best_to_go > self.current_prior:
                    self.current_prior = float(best_to_go)
                    settings = self.settings
            elif self.prior_value == RMAX_PRIOR:  # raised by the kernels at every step
                self.current_prior = float(settings[0]["prior_value"])
            self.episodes_done += 1
            if not bar.disable:  # a hidden bar's postfix is formatted for nothing
                bar.set_postfix(steps=row["steps"], features=row["basis_size"], refresh=False)
                bar.update(1 if steps_left is None else row["steps"])
            if steps_left is not None:
                steps_left -= row["steps"]
            self._warn_of_growth(row["steps"])
            if callback is not None and callback(row, self) is False:
                break
        return {k: np.array(v) for k, v in records.items()}

    def _warn_of_bounds(self, record) -> None:
        """Warn, once, that states left the bounds the basis scales by (features there are
        extrapolated or clipped: a basis with the wrong bounds learns little). A state at a
        bound as float32 rounds it (Gymnasium's Mountain Car at its wall: -1.2000000477
        against -1.2) is not outside."""
        if record["outside_dims"] == 0 or self._bounds_warned or self.basis.bounds_are_units:
            return
        b, mask = self.basis, int(record["outside_dims"])
        dims = [i for i in range(b.n_dims) if mask >> min(i, 62) & 1]
        # float32's rounding of either bound of a flagged dimension, scaled as the states are
        rounding = max(
            FLOAT32_EPS * max(abs(b.lo[i]), abs(b.lo[i] + b.span[i])) / b.span[i] for i in dims
        )
        if -rounding <= record["lowest"] and record["highest"] <= 1.0 + rounding:
            return
        self._bounds_warned = True
        bounds = [(float(f"{b.lo[i]:.6g}"), float(f"{b.lo[i] + b.span[i]:.6g}")) for i in dims[:4]]
        warn(
            f"states of episode {self.episodes_done} left the bounds the basis scales by in "
            f"dimension(s) {dims} (bounds {bounds}; scaled to [0, 1] they reached "
            f"{record['lowest']:.3g} to {record['highest']:.3g}); pass the basis "
            "state_bounds=[(low, high), ...] that cover the states the env produces"
        )

    def _warn_of_growth(self, steps: int) -> None:
        self._steps_learned += steps
        warning = self.basis.growth_warning(self._steps_learned)
        if warning is not None and not self._growth_warned:
            self._growth_warned = True
            warn(warning)

    def _reset(self) -> np.ndarray:
        if self._env_seeded:
            result = self.env.reset()
        else:
            result = self.env.reset(seed=self._env_seed)
            self._env_seeded = True
        if not (isinstance(result, tuple) and len(result) == 2 and isinstance(result[1], dict)):
            raise EnvOutputError(
                f"{self._env_name()}.reset() returned {result!r:.100}; okbc expects Gymnasium's "
                "(observation, info) (the old Gym API returned the observation alone)"
            )
        return self._checked(result[0], "reset()")

    def _step(self, action: int, where: str) -> tuple:
        """``env.step(action)``, refused unless it is Gymnasium's five values."""
        result = self.env.step(action)
        if not (isinstance(result, tuple) and len(result) == 5):
            got = f"{len(result)} values" if isinstance(result, tuple) else f"{result!r:.100}"
            raise EnvOutputError(
                f"{self._env_name()}.step() returned {got} at {where} of episode "
                f"{self.episodes_done}; okbc expects Gymnasium's (observation, reward, "
                "terminated, truncated, info) (the old Gym API returned 4 values)"
            )
        return result

    def _env_name(self) -> str:
        return self.env.spec.id if self.env.spec is not None else type(self.env).__name__

    def _checked(self, obs, where: str, reward=0.0) -> np.ndarray:
        """What the env returned, as the kernels need it: a finite float vector of the
        observation space's shape and a finite real reward; else an error naming the env, the
        step and the value (numba would broadcast a scalar, or fail on a wrong shape)."""
        try:
            array = np.asarray(obs, dtype=np.float64)
            reward_ok = isinstance(reward, int | float | np.number) and np.isfinite(reward)
        except (TypeError, ValueError):
            array, reward_ok = None, False
        shape = (self.basis.n_dims,)
        problem = (
            f"an observation {obs!r} that is not a vector of numbers"
            if array is None
            else f"an observation of shape {array.shape} where the space says {shape}: {obs!r}"
            if array.shape != shape
            else f"a non-finite observation {obs!r}"
            if not np.isfinite(array).all()
            else f"a reward {reward!r} that is not a finite number"
            if not reward_ok
            else None
        )
        if problem is not None:
            raise EnvOutputError(
                f"{self._env_name()} returned {problem}, at {where} of episode {self.episodes_done}"
            )
        return array

    def _compiled_episode(self, obs: np.ndarray, settings: np.ndarray, record, cap) -> bool:
        task, b = self._compiled, self.basis
        raw = self.env.unwrapped
        caps = [c for c in (task.max_steps, cap) if c is not None]
        max_steps = min(caps) if caps else -1
        status, n, b.state, self.w, self.scale, learner, *phi, state = self._episode.run_episode(
            K.task_functions(task.step, task.observe),
            b.state,
            b.n_features,
            b.max_features,
            self.w,
            self.scale,
            self._learner,
            *self._phi,
            self._q,
            b.lo,
            b.span,
            raw.state.copy(),
            obs,
            max_steps,
            np.array([raw.reward_scale, raw.reward_shift]),
            self._journal,
            record,
            settings,
            self._rng,
        )
        b.n_features = n
        self._learner = learner
        self._phi = tuple(phi)
        raw.state = state
        return status == K.STATUS_DIVERGED

    def _generic_episode(self, obs: np.ndarray, settings: np.ndarray, record, cap) -> bool:
        b, episode = self.basis, self._episode
        s = scale_state(obs, b.lo, b.span)
        self._make_room(settings)
        a, b.n_features = episode.begin_episode(
            b.state, b.n_features, self.w, self._learner, *self._phi[:2], self._q, s, settings,
            self._rng,
        )  # fmt: skip
        delta = 0.0
        while True:
            where = f"step {record[0]['steps'] + 1}"
            obs, reward, terminated, truncated, _ = self._step(int(a), where)
            s_next = scale_state(self._checked(obs, where, reward), b.lo, b.span)
            self._make_room(settings)
            phi_s, active_s, phi_next, active_next = self._phi
            a, b.n_features, delta = episode.transition(
                b.state,
                b.n_features,
                self.w,
                self.scale,
                self._learner,
                phi_s,
                active_s,
                phi_next,
                active_next,
                self._q,
                s,
                a,
                float(reward),
                s_next,
                bool(terminated),
                delta,
                self._journal,
                record,
                settings,
                self._rng,
            )
            if not np.isfinite(delta):
                return True
            truncated = bool(truncated) or (cap is not None and record[0]["steps"] >= cap)
            if terminated or truncated:
                record[0]["truncated"] = truncated and not terminated
                return False
            s = s_next
            self._phi = (phi_next, active_next, phi_s, active_s)

    def _make_room(self, settings: np.ndarray) -> None:
        b = self.basis
        if K.is_full(b.n_features, self.w.shape[0], b.max_features, b.room):
            b.state, self.w, self.scale, learner, *phi = self._episode.make_room(
                b.state, b.max_features, self.w, self.scale, self._learner, *self._phi, settings
            )
            self._learner = learner
            self._phi = tuple(phi)

    def _snapshot(self) -> dict[str, Any]:
        """What restores the agent after a divergence: copies of every array the agent learns,
        or, with the journal, of what the episode may change before it changes it (the weights,
        by the journal; the traces, by their list). ``scale`` is never written in place (it
        grows into a new array): a reference keeps it."""
        b = self.basis
        rows, _, _, epoch = self._journal
        rows[0] = 0 if self._journals else -1
        epoch[0] += 1
        if self._journals:
            listing = (*self.trace_names, "traced")
            learner = {k: v.copy() for k, v in self.arrays.items() if k not in listing}
            traced = self.arrays["traced"]
            listed = traced[1 : traced[0] + 1].copy() if traced[0] >= 0 else slice(None)
            traces = {k: self.arrays[k][listed].copy() for k in self.trace_names}
            learner["traced"] = traced[: max(traced[0], 0) + 1].copy()
        else:
            learner, listed, traces = {k: v.copy() for k, v in self.arrays.items()}, None, {}
        return {
            "basis": b.snapshot(),
            "n_features": b.n_features,
            "w": None if self._journals else self.w.copy(),
            "scale": self.scale,
            "learner": learner,
            "listed": listed,
            "traces": traces,
            "rng": self._rng.copy(),
        }

    def _touched(self) -> np.ndarray | slice:
        """The features whose weights the episode may have changed, by the journal."""
        rows = self._journal[0]
        return slice(None) if rows[0] < 0 else rows[1 : rows[0] + 1]

    def _weights_finite(self, snapshot: dict[str, Any]) -> bool:
        if snapshot["w"] is None:
            return bool(np.isfinite(self.w[self._touched()]).all())
        return bool(np.isfinite(self.w[: self.basis.n_features]).all())

    def _restore(self, snapshot: dict[str, Any]) -> None:
        self.basis.restore(snapshot["basis"], snapshot["n_features"])
        self.scale, self._rng = snapshot["scale"], snapshot["rng"]
        if snapshot["w"] is not None:
            self.w, self.arrays = snapshot["w"], snapshot["learner"]
        else:  # the journal: a fixed basis, arrays of the same capacity
            touched, values = self._touched(), self._journal[1]
            self.w[touched] = values[touched]
            for name in self.trace_names:  # 0 wherever the episode traced, then as they were
                trace = self.arrays[name]
                trace[touched] = 0.0
                trace[snapshot["listed"]] = snapshot["traces"][name]
            for name, saved in snapshot["learner"].items():
                self.arrays[name][: saved.shape[0]] = saved
        self._new_features(self.w.shape[0])

    # -- using what was learned ----------------------------------------------------------------

    def q_values(self, obs) -> np.ndarray:
        """Q(obs, a) for every action."""
        b = self.basis
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (b.n_dims,):
            raise ValueError(f"obs must have shape ({b.n_dims},), got {obs.shape}")
        phi, active = b.feature_matrix(scale_state(obs, b.lo, b.span))
        q = np.zeros(b.n_actions)
        K.q_values(phi, active, self.w, q)
        return q + self.current_prior

    def predict(self, obs: ArrayLike, deterministic: bool = True) -> tuple[int, None]:
        """The action for ``obs``, as ``(action, None)`` (Stable-Baselines3's signature).

        ``deterministic=True``: the greedy action (the first of equals). ``False``: a sample of
        the agent's exploration policy as it stands (epsilon-greedy with the learner's current
        epsilon, ties broken at random), drawn from a generator of its own (seeded by the
        agent's seed), so that predicting never changes what the agent learns.
        """
        check_bool("deterministic", deterministic)
        q = self.q_values(obs)
        if deterministic:
            return int(np.argmax(q)), None
        if self._predict_rng is None:
            self._predict_rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(3)[2])
        epsilon = float(self.kernels.exploration(self._learner, self.settings))
        if self._predict_rng.random() < epsilon:
            return int(self._predict_rng.integers(q.shape[0])), None
        return int(self._predict_rng.choice(np.flatnonzero(q == q.max()))), None

    # -- plain-data files ----------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the agent to one ``.npz`` (arrays, and its settings as JSON); no pickle."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz")
        b = self.basis
        meta = {
            "format": FILE_FORMAT,
            "learner": self.name,
            "params": self.get_params(),
            "basis": {"name": type(b).__name__, "params": b.get_params()},
            "n_features": b.n_features,
            "n_actions": b.n_actions,
            "lo": b.lo.tolist(),
            "high": (b.lo + b.span).tolist(),
            "episodes_done": self.episodes_done,
            "env_rng": self._env_rng_state(),
            "current_prior": self.current_prior,
        }
        atomic_savez(path, meta=np.array(json.dumps(meta)), **self._file_arrays())
        return path

    def _file_arrays(self) -> dict:
        """The arrays a saved file holds, by name."""
        return {
            **{f"basis.{k}": v for k, v in self.basis.arrays().items()},
            **{f"learner.{k}": v for k, v in self.arrays.items() if k not in self.scratch_names},
            "w": self.w,
            "scale": self.scale,
            "rng": self._rng,
        }

    def _file_layout(self) -> Callable[[int], _file.Layout]:
        """What a saved file of this (fresh, bound) agent holds at a given capacity: each
        array's shape and dtype. Each array is probed at two capacities, and only its shape is
        kept: an axis that doubles with the capacity is a capacity axis, the others are fixed
        (the state's dimensions, the actions). The learner's arrays are probed at capacities 1
        and 2, so probing allocates nothing of the size a file may declare (an online LSPI's
        inverse at 16,384 features is 2 GiB)."""
        b, start = self.basis, self.basis.capacity

        def basis_shapes(state: tuple) -> dict:
            now, b.state = b.state, state  # arrays() names the fields of b.state
            try:
                return {f"basis.{k}": shape for k, shape in b.array_shapes().items()}
            finally:
                b.state = now

        def own_shapes(capacity: int) -> dict:
            saved = (k for k in self.array_names if k not in self.scratch_names)
            learner = self.new_arrays(capacity)
            vector = ((capacity,), np.dtype(np.float64))
            return {
                **{f"learner.{k}": (learner[k].shape, learner[k].dtype) for k in saved},
                "w": vector,
                "scale": vector,
                "rng": (self._rng.shape, self._rng.dtype),
            }

        grows = b.max_features > start  # else the capacity never changes: nothing to probe
        at_start = basis_shapes(b.state)
        doubled = basis_shapes(b.kernels.grow(b.state, 2 * start)) if grows else at_start
        one, two = own_shapes(1), own_shapes(2)
        # name -> (capacity c, shape and dtype at c, shape at 2 c)
        probes = {name: (start, at_start[name], doubled[name][0]) for name in at_start}
        probes.update({name: (1, one[name], two[name][0]) for name in one})

        def layout(capacity: int) -> _file.Layout:
            shapes = {}
            for name, (probed, (shape_1, dtype), shape_2) in probes.items():
                shape = []
                for n1, n2 in zip(shape_1, shape_2, strict=True):
                    if n1 != n2 and n2 != 2 * n1:  # a saved array's axes: fixed, or capacity's
                        raise ValueError(f"array {name!r} does not grow with the capacity")
                    if n1 != n2 and n1 * capacity % probed:
                        raise ValueError(f"a capacity of {capacity} does not fit array {name!r}")
                    shape.append(n1 if n1 == n2 else n1 * capacity // probed)
                shapes[name] = (tuple(shape), dtype)
            return shapes

        return layout

    @classmethod
    def load(cls, path: str | os.PathLike, env: gym.Env | None = None) -> LinearAgent:
        """Read an agent written by :meth:`save`; pass ``env`` to go on learning.

        ``LinearAgent.load`` (or :func:`okbc.agents.load`) reads any learner's file; a
        learner's own ``load`` refuses another learner's.
        """
        from okbc.agents import LEARNERS  # the registry imports this module

        path, env = Path(path), resolve_env(env)
        with _file.AgentArchive(path) as archive:
            meta = archive.meta()
            learner_cls = LEARNERS.get(meta["learner"])
            if learner_cls is None or not issubclass(learner_cls, cls):
                raise AgentFileError(
                    f"{path} holds a {meta['learner']!r:.40} agent, not a {cls.__name__}; "
                    f"okbc.agents.load reads any of {sorted(LEARNERS)}"
                )
            basis_cls = {c.__name__: c for c in BASES.values()}.get(meta["basis"]["name"])
            if basis_cls is None:
                raise AgentFileError(f"{path}: unknown basis {meta['basis']['name']!r:.40}")
            bounds = np.array([meta["lo"], meta["high"]], dtype=np.float64).T
            space = spaces.Box(bounds[:, 0], bounds[:, 1], dtype=np.float64)
            if env is not None:
                observation_space, n_actions = check_spaces(env)
                if observation_space.shape != space.shape or n_actions != meta["n_actions"]:
                    raise ValueError(
                        f"{path} was saved for {space.shape[0]}-d observations and "
                        f"{meta['n_actions']} actions; this env has "
                        f"{observation_space.shape[0]} and {n_actions}"
                    )
            try:  # the classes check their own settings
                basis = basis_cls(**meta["basis"]["params"])
                agent = learner_cls(None, basis, **meta["params"])
                basis.bind(space, meta["n_actions"])
                if agent.feature_limit() is not None:
                    basis.limit(agent.feature_limit())
            except (TypeError, ValueError, OverflowError) as exc:
                raise AgentFileError(f"{path}: {exc}") from exc
            n, start = meta["n_features"], basis.capacity
            if n > basis.max_features:
                raise AgentFileError(
                    f"{path}: meta n_features={n} is more than this basis ever has "
                    f"({basis.max_features})"
                )
            # Capacity doubles only when the basis is full: never more than twice the features.
            largest = min(max(start, 2 * n), basis.max_features)
            arrays = archive.arrays(
                agent._file_layout(), (start, largest),
                lambda name, a: basis.trim_file_array(name[6:], a) if name[:6] == "basis." else a,
            )  # fmt: skip
        try:  # the basis and the learner check their arrays' values
            basis.set_state({k[6:]: v for k, v in arrays.items() if k.startswith("basis.")}, n)
            agent.check_arrays({k[8:]: v for k, v in arrays.items() if k.startswith("learner.")})
        except (TypeError, ValueError) as exc:
            raise AgentFileError(f"{path}: {exc}") from exc
        for name, saved in arrays.items():
            if saved.dtype.kind == "f" and not np.isfinite(saved).all():
                raise AgentFileError(f"{path}: array {name!r} holds non-finite values")
        if not (arrays["scale"] > 0).all():
            raise AgentFileError(f"{path}: array 'scale' must be positive")
        capacity = arrays["w"].shape[0]
        agent._buffers(capacity)
        agent.w, agent.scale, agent._rng = arrays["w"], arrays["scale"], arrays["rng"]
        # Only a learner with scratch arrays builds a fresh set (its saved ones are small:
        # online LSPI, whose inverse is not, has none).
        scratch = agent.new_arrays(capacity) if agent.scratch_names else {}
        agent.arrays = {
            k: scratch[k] if k in agent.scratch_names else arrays[f"learner.{k}"]
            for k in agent.array_names
        }
        if agent.trace_names:  # the list of the features whose saved traces are not 0
            traced = agent.arrays["traced"]
            nonzero = np.flatnonzero(np.any([agent.arrays[k] for k in agent.trace_names], axis=0))
            traced[0] = nonzero.size
            traced[1 : nonzero.size + 1] = nonzero
        agent.episodes_done = meta["episodes_done"]
        agent.current_prior = _file.current_prior(meta, agent.prior_value, path)
        agent.env = env
        agent._env_seeded = env is not None and meta["episodes_done"] > 0
        if env is not None:
            agent._compiled = agent._resolve_path(env)
            if meta.get("env_rng") is not None:
                _restore_env_rng(env, meta["env_rng"], path)
                agent._env_seeded = True
        return agent

    def _env_rng_state(self) -> dict | None:
        """The env's random generator, as plain data: starts drawn after a load continue the
        saved stream, so save -> load -> learn equals learning straight through. None before
        the first reset (the agent seeds the env then) or without an env."""
        if self.env is None or not self._env_seeded:
            return None
        return self.env.unwrapped.np_random.bit_generator.state

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}(basis={self.basis!r}, {args})"


_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def _restore_env_rng(env: gym.Env, state: object, path: Path) -> None:
    """Give ``env`` the random generator saved in ``state`` (refused unless numpy accepts it)."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in _BIT_GENERATORS:
        raise AgentFileError(
            f"{path}: meta env_rng must be the state of one of numpy's bit generators "
            f"({', '.join(_BIT_GENERATORS)}), got {state!r:.80}"
        )
    bit_generator = getattr(np.random, name)()
    try:
        bit_generator.state = state
    except (TypeError, ValueError, KeyError, IndexError, OverflowError) as exc:
        raise AgentFileError(f"{path}: meta env_rng is not a valid {name} state ({exc})") from exc
    env.unwrapped.np_random = np.random.Generator(bit_generator)


# Random-policy steps taken to suggest bounds for an unbounded observation space.
SAMPLED_STEPS = 2000


def random_states(env: gym.Env, steps: int, reset_seed: int, action_seed: int) -> np.ndarray:
    """The observations of ``env`` over ``steps`` uniform random actions from a reset with
    ``reset_seed`` (resetting at every episode's end), one row each."""
    obs, _ = env.reset(seed=reset_seed)
    env.action_space.seed(action_seed)
    seen = [np.asarray(obs, dtype=np.float64)]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        seen.append(np.asarray(obs, dtype=np.float64))
        if terminated or truncated:
            seen.append(np.asarray(env.reset()[0], dtype=np.float64))
    return np.array(seen)


def suggested_bounds(env: gym.Env, dims: list[int]) -> str:
    """A suggestion of ``state_bounds`` for ``env``'s unbounded dimensions ``dims``: the range
    of the states a uniform random policy reaches in a fresh copy of the env (made from its
    registered id, so the user's env is not stepped), widened by half; or "" where no copy
    can be made or stepped."""
    if env.spec is None:
        return ""
    try:
        probe = gym.make(env.spec)
        states = random_states(probe, SAMPLED_STEPS, 0, 0)
        probe.close()
    except Exception:  # any env may fail in its own way: the suggestion is only a help
        return ""
    low, high = states.min(axis=0), states.max(axis=0)
    margin = np.maximum((high - low) / 2, 1e-3)
    space = env.observation_space
    low = np.where(np.isfinite(space.low), space.low, low - margin)
    high = np.where(np.isfinite(space.high), space.high, high + margin)
    pairs = [(float(f"{a:.3g}"), float(f"{b:.3g}")) for a, b in zip(low, high, strict=True)]
    return (
        f"; for example state_bounds={pairs} (the range {SAMPLED_STEPS:,} random-policy steps "
        f"reached in dimension(s) {dims}, widened by half: a learned policy may go further)"
    )


def resolve_env(env: gym.Env | str | None) -> gym.Env | None:
    """``env``, made with ``gym.make`` if it is a registered id; a vector env or anything else
    that is not one ``gymnasium.Env`` is refused, saying what okbc takes."""
    if isinstance(env, str):
        return gym.make(env)
    if isinstance(env, gym.vector.VectorEnv):
        raise TypeError(
            f"okbc's agents learn from one environment, not a vector env ({type(env).__name__} "
            f"of {env.num_envs}): pass gym.make(id) or the id itself"
        )
    if env is not None and not all(hasattr(env, n) for n in ("reset", "step", "action_space")):
        raise TypeError(f"env must be a gymnasium.Env or a registered id, got {env!r:.80}")
    return env


def check_spaces(env: gym.Env) -> tuple[spaces.Box, int]:
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise TypeError(
            "okbc's agents support 1-D Box observation spaces and Discrete action spaces; "
            f"this env's observation space is {obs_space!r}"
        )
    if not isinstance(act_space, spaces.Discrete) or int(act_space.start) != 0:
        raise TypeError(
            "okbc's agents support 1-D Box observation spaces and Discrete action spaces "
            f"starting at 0; this env's action space is {act_space!r}"
        )
    return obs_space, int(act_space.n)


def compiled_task_of(env: gym.Env) -> tuple[CompiledTask | None, str | None]:
    """(CompiledTask with the effective step cap, None) or (None, why the env cannot compile)."""
    caps = []
    layer = env
    while isinstance(layer, gym.Wrapper):
        if not isinstance(layer, _TRANSPARENT_WRAPPERS):
            return None, f"it is wrapped in {type(layer).__name__}, which may change transitions"
        if isinstance(layer, TimeLimit):
            caps.append(layer._max_episode_steps)
        layer = layer.env
    if not isinstance(layer, OkbcEnv):
        return None, f"{type(layer).__name__} is not one of okbc's tasks"
    task = layer.compiled_task
    caps += [task.max_steps] if task.max_steps is not None else []
    return task._replace(max_steps=min(caps) if caps else None), None


AgentFileError = _file.AgentFileError
FILE_FORMAT = _file.FILE_FORMAT


class EnvOutputError(ValueError):
    """The env returned an observation or reward that the agent cannot learn from."""
