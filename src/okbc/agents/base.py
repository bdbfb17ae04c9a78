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
* ``array_names`` and ``new_arrays(capacity)``: its own arrays by name (traces, statistics);
* its constructor: its settings, validated there, stored under their own names (they are what
  ``get_params``, ``save`` and ``okbc info`` report).

Everything else - both episode paths, growth, snapshot and restore on divergence, save and
load, callbacks, ``predict`` - is here and iterates over the declared arrays.
"""

from __future__ import annotations

import inspect
import json
import os
import time
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

from okbc import _rng
from okbc._io import atomic_savez
from okbc.agents import _kernels as K
from okbc.bases import BASES, Basis
from okbc.bases.base import scale_state
from okbc.envs import OkbcEnv
from okbc.validation import check_bool, check_choice, check_in_range, check_int

PATHS = ("auto", "compiled", "generic")
FILE_FORMAT = "okbc.agent/1"
# Each episode's record, by name: the learn() dict, the run CSVs and the figures use these keys.
RECORD_KEYS = ("episode", *K.EPISODE_RECORD.names, "basis_size", "seconds")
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


def check_basis(basis: object) -> Basis:
    if not isinstance(basis, Basis):
        names = ", ".join(cls.__name__ for cls in BASES.values())
        raise TypeError(f"basis must be an okbc basis ({names}), got {basis!r}")
    return basis


class LinearAgent:
    """Base class of okbc's learners (see the module docstring for what a subclass declares).

    Parameters shared by every learner
    ----------------------------------
    env : gymnasium.Env or None
        1-D Box observations, Discrete actions. ``None`` only when loading for ``predict``.
    basis : okbc.bases.Basis
        The features; a growing basis grows the weights and the learner's arrays with it.
    gamma : float in [0, 1], default 1.0
        Discount (the paper: 1).
    seed : int or None
        Seeds the environment's first reset and the agent's own generator.
    path : {"auto", "compiled", "generic"}, default "auto"
        ``"auto"`` compiles whenever the environment allows it.
    """

    name: ClassVar[str]
    title: ClassVar[str]  # its name in figures and reports
    kernels: ClassVar[K.LearnerKernels]
    settings_fields: ClassVar[tuple[tuple[str, Any], ...]]
    array_names: ClassVar[tuple[str, ...]]

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        gamma: float = 1.0,
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        self.basis = check_basis(basis)
        self.gamma = check_in_range("gamma", gamma, 0.0, 1.0)
        self.path = check_choice("path", path, PATHS)
        if seed is not None:
            check_int("seed", seed, 0)
        self.seed = seed
        self.env = env
        self.episodes_done = 0
        self._steps_learned = 0  # in this process, for the basis's growth warning
        self._growth_warned = False
        self._env_seeded = False
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._env_seed = int(seeds[0].generate_state(1)[0])
        self._rng = _rng.new_state(seeds[1])
        self._compiled = None
        if env is not None:
            observation_space, n_actions = check_spaces(env)
            basis.bind(observation_space, n_actions)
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
        b = self.basis
        self._episode = K.specialize(b.kernels, self.kernels)
        cap = b.capacity
        self.w = np.zeros(cap)
        self.scale = b.step_scale()
        self.arrays = self.new_arrays(cap)
        self._phi = (np.zeros((cap, b.n_actions)), np.zeros((cap, b.n_actions)))
        self._q = np.zeros(b.n_actions)

    def _resolve_path(self, env: gym.Env):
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
            **self.learner_settings(),
        )

    @property
    def _learner(self) -> tuple:
        return tuple(self.arrays[name] for name in self.array_names)

    @_learner.setter
    def _learner(self, arrays: tuple) -> None:
        self.arrays = dict(zip(self.array_names, arrays, strict=True))

    # -- learning ------------------------------------------------------------------------------

    def learn(self, episodes: int, callback: Callback | None = None) -> dict[str, np.ndarray]:
        """Run up to ``episodes`` learning episodes; returns per-episode arrays.

        Keys (:data:`RECORD_KEYS`): ``episode`` (counting from 0 over the agent's life),
        ``steps``, ``return``, ``mean_abs_td_error``, ``basis_size`` (features after the
        episode) and ``seconds``. ``callback(record, agent)``, if given, is called after every
        episode with that episode's record (a dict of those keys); returning ``False`` stops
        learning there, as in Stable-Baselines3.
        """
        check_int("episodes", episodes, 1)
        if self.env is None:
            raise RuntimeError("this agent has no environment: pass env= to load()")
        if callback is not None and not callable(callback):
            raise TypeError(f"callback must be callable(record, agent), got {callback!r}")
        settings = self.settings
        records: dict[str, list] = {k: [] for k in RECORD_KEYS}
        for _ in range(episodes):
            snapshot = self._snapshot()
            start = time.perf_counter()
            obs = self._reset()
            record = np.zeros(1, dtype=K.EPISODE_RECORD)
            run = self._compiled_episode if self._compiled is not None else self._generic_episode
            diverged = run(obs, settings, record)
            if not diverged and not np.isfinite(self.w[: self.basis.n_features]).all():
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
                **{k: record[0][k].item() for k in K.EPISODE_RECORD.names},
                "basis_size": self.basis.n_features,
                "seconds": time.perf_counter() - start,
            }
            for key in RECORD_KEYS:
                records[key].append(row[key])
            self.episodes_done += 1
            self._warn_of_growth(row["steps"])
            if callback is not None and callback(row, self) is False:
                break
        return {k: np.array(v) for k, v in records.items()}

    def _warn_of_growth(self, steps: int) -> None:
        self._steps_learned += steps
        warning = self.basis.growth_warning(self._steps_learned)
        if warning is not None and not self._growth_warned:
            self._growth_warned = True
            warnings.warn(warning, RuntimeWarning, stacklevel=3)

    def _reset(self) -> np.ndarray:
        if self._env_seeded:
            obs, _ = self.env.reset()
        else:
            obs, _ = self.env.reset(seed=self._env_seed)
            self._env_seeded = True
        return self._checked(obs, "reset()")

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
            name = self.env.spec.id if self.env.spec is not None else type(self.env).__name__
            raise EnvOutputError(
                f"{name} returned {problem}, at {where} of episode {self.episodes_done}"
            )
        return array

    def _compiled_episode(self, obs: np.ndarray, settings: np.ndarray, record) -> bool:
        task, b = self._compiled, self.basis
        raw = self.env.unwrapped
        max_steps = -1 if task.max_steps is None else task.max_steps
        run_episode = K.specialize(b.kernels, self.kernels, (task.step, task.observe)).run_episode
        status, n, b.state, self.w, self.scale, learner, phi_s, phi_next, state = run_episode(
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
            record,
            settings,
            self._rng,
        )
        b.n_features = n
        self._learner = learner
        self._phi = (phi_s, phi_next)
        raw.state = state
        return status == K.STATUS_DIVERGED

    def _generic_episode(self, obs: np.ndarray, settings: np.ndarray, record) -> bool:
        b, episode, env = self.basis, self._episode, self.env
        s = scale_state(obs, b.lo, b.span)
        self._make_room(settings)
        a, b.n_features = episode.begin_episode(
            b.state, b.n_features, self.w, self._learner, self._phi[0], self._q, s, settings,
            self._rng,
        )  # fmt: skip
        delta = 0.0
        while True:
            obs, reward, terminated, truncated, _ = env.step(int(a))
            where = f"step {record[0]['steps'] + 1}"
            s_next = scale_state(self._checked(obs, where, reward), b.lo, b.span)
            self._make_room(settings)
            phi_s, phi_next = self._phi
            a, b.n_features, delta = episode.transition(
                b.state,
                b.n_features,
                self.w,
                self.scale,
                self._learner,
                phi_s,
                phi_next,
                self._q,
                s,
                a,
                float(reward),
                s_next,
                bool(terminated),
                delta,
                record,
                settings,
                self._rng,
            )
            if not np.isfinite(delta):
                return True
            if terminated or truncated:
                return False
            s = s_next
            self._phi = (phi_next, phi_s)

    def _make_room(self, settings: np.ndarray) -> None:
        b = self.basis
        if K.is_full(b.n_features, self.w.shape[0], b.max_features):
            b.state, self.w, self.scale, learner, *phi = self._episode.make_room(
                b.state, b.max_features, self.w, self.scale, self._learner, *self._phi, settings
            )
            self._learner = learner
            self._phi = tuple(phi)

    def _snapshot(self) -> dict[str, Any]:
        """Copies of every array the agent learns, to restore after a divergence."""
        b = self.basis
        return {
            "basis": {k: v.copy() for k, v in b.arrays().items()},
            "n_features": b.n_features,
            "w": self.w.copy(),
            "scale": self.scale.copy(),
            "learner": {k: v.copy() for k, v in self.arrays.items()},
            "rng": self._rng.copy(),
        }

    def _restore(self, snapshot: dict[str, Any]) -> None:
        self.basis.set_state(snapshot["basis"], snapshot["n_features"])
        self.w, self.scale, self._rng = snapshot["w"], snapshot["scale"], snapshot["rng"]
        self.arrays = snapshot["learner"]
        cap, m = self.w.shape[0], self.basis.n_actions
        self._phi = (np.zeros((cap, m)), np.zeros((cap, m)))

    # -- using what was learned ----------------------------------------------------------------

    def q_values(self, obs) -> np.ndarray:
        """Q(obs, a) for every action."""
        b = self.basis
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (b.n_dims,):
            raise ValueError(f"obs must have shape ({b.n_dims},), got {obs.shape}")
        phi = np.zeros((self.w.shape[0], b.n_actions))
        b.kernels.features(b.state, b.n_features, scale_state(obs, b.lo, b.span), phi)
        q = np.zeros(b.n_actions)
        K.q_values(phi, b.n_features, self.w, q)
        return q

    def predict(self, obs, deterministic: bool = True):
        """The greedy action for ``obs`` (the first of equals), as ``(action, None)``.

        Stable-Baselines3's signature; the learned policy is greedy, so ``deterministic`` only
        exists for compatibility and predicting never changes the agent.
        """
        return int(np.argmax(self.q_values(obs))), None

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
        }
        arrays = {f"basis.{k}": v for k, v in b.arrays().items()}
        arrays.update({f"learner.{k}": v for k, v in self.arrays.items()})
        arrays.update(w=self.w, scale=self.scale, rng=self._rng)
        atomic_savez(path, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, env: gym.Env | None = None) -> LinearAgent:
        """Read an agent written by :meth:`save`; pass ``env`` to go on learning.

        ``LinearAgent.load`` (or :func:`okbc.agents.load`) reads any learner's file; a
        learner's own ``load`` refuses another learner's.
        """
        from okbc.agents import LEARNERS  # the registry imports this module

        path = Path(path)
        meta, arrays = read_agent_file(path)
        learner_cls = LEARNERS.get(meta["learner"])
        if learner_cls is None or not issubclass(learner_cls, cls):
            raise AgentFileError(
                f"{path} holds a {meta['learner']!r} agent, not a {cls.__name__}; "
                f"okbc.agents.load reads any of {sorted(LEARNERS)}"
            )
        basis_cls = {c.__name__: c for c in BASES.values()}.get(meta["basis"]["name"])
        if basis_cls is None:
            raise AgentFileError(f"{path}: unknown basis {meta['basis']['name']!r}")
        bounds = np.array([meta["lo"], meta["high"]], dtype=np.float64).T
        space = spaces.Box(bounds[:, 0], bounds[:, 1], dtype=np.float64)
        if env is not None:
            observation_space, n_actions = check_spaces(env)
            if observation_space.shape != space.shape or n_actions != meta["n_actions"]:
                raise ValueError(
                    f"{path} was saved for {space.shape[0]}-d observations and "
                    f"{meta['n_actions']} actions; this env has {observation_space.shape[0]} and "
                    f"{n_actions}"
                )
        try:  # the classes check their own settings, the basis its arrays
            basis = basis_cls(**meta["basis"]["params"])
            agent = learner_cls(None, basis, **meta["params"])
            basis.bind(space, meta["n_actions"])
            basis.set_state(
                {k[6:]: v for k, v in arrays.items() if k.startswith("basis.")},
                meta["n_features"],
            )
        except (TypeError, ValueError) as exc:
            raise AgentFileError(f"{path}: {exc}") from exc
        agent._allocate()
        capacity = basis.capacity
        expected = {
            "w": agent.w,
            "scale": agent.scale,
            "rng": agent._rng,
            **{f"learner.{k}": v for k, v in agent.arrays.items()},
        }
        for name, fresh in expected.items():
            saved = arrays.get(name)
            if saved is None or saved.dtype != fresh.dtype or saved.shape != fresh.shape:
                got = "missing" if saved is None else f"{saved.dtype} {saved.shape}"
                raise AgentFileError(
                    f"{path}: array {name!r} must be {fresh.dtype} of shape {fresh.shape} for a "
                    f"basis of capacity {capacity}, got {got}"
                )
            if saved.dtype.kind == "f" and not np.isfinite(saved).all():
                raise AgentFileError(f"{path}: array {name!r} holds non-finite values")
        if not (arrays["scale"] > 0).all():
            raise AgentFileError(f"{path}: array 'scale' must be positive")
        agent.w, agent.scale, agent._rng = arrays["w"], arrays["scale"], arrays["rng"]
        agent.arrays = {k: arrays[f"learner.{k}"] for k in agent.array_names}
        agent.episodes_done = meta["episodes_done"]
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
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise AgentFileError(f"{path}: meta env_rng is not a valid {name} state ({exc})") from exc
    env.unwrapped.np_random = np.random.Generator(bit_generator)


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


def compiled_task_of(env: gym.Env):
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


class EnvOutputError(ValueError):
    """The env returned an observation or reward that the agent cannot learn from."""


class AgentFileError(ValueError):
    """A saved agent file that okbc refuses to read: it names the file and the bad field."""


# What a saved agent may hold: a file is refused before loading an array past these.
MAX_ARRAY_BYTES = 1 << 32
_ARRAY_KINDS = "fiub"  # float, int, unsigned, bool: never objects, strings or structures
_META_TYPES = {
    "format": str,
    "learner": str,
    "params": dict,
    "basis": dict,
    "n_features": int,
    "n_actions": int,
    "lo": list,
    "high": list,
    "episodes_done": int,
}


def _array_headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Every array's (shape, dtype) from its .npy header, without reading its data."""
    headers = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            with archive.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                else:
                    raise ValueError(f"array {name!r} has .npy format {version}")
            headers[name] = (shape, dtype)
    return headers


def read_agent_file(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The meta data and arrays of a saved agent, each checked for what it may be before it is
    read (an array's header before its data), so a crafted file is refused, never obeyed."""
    try:
        headers = _array_headers(path)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise AgentFileError(f"{path} is not a readable okbc agent file ({exc})") from exc
    for name, (shape, dtype) in headers.items():
        size = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
        if name != "meta" and dtype.kind not in _ARRAY_KINDS:
            raise AgentFileError(f"{path}: array {name!r} has dtype {dtype}, not a number")
        if size > MAX_ARRAY_BYTES:
            raise AgentFileError(
                f"{path}: array {name!r} claims shape {shape} ({size:,} bytes), more than "
                f"{MAX_ARRAY_BYTES:,}"
            )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise AgentFileError(f"{path} is not a readable okbc agent file ({exc})") from exc
    try:
        meta = json.loads(str(arrays.pop("meta")))
        is_agent = isinstance(meta, dict) and meta.get("format") == FILE_FORMAT
    except (KeyError, json.JSONDecodeError) as exc:
        raise AgentFileError(f"{path} is not an okbc agent file ({exc})") from exc
    if not is_agent:
        raise AgentFileError(f"{path} is not an okbc agent file (expected format {FILE_FORMAT})")
    for field, kind in _META_TYPES.items():
        value = meta.get(field)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise AgentFileError(f"{path}: meta field {field!r} must be a {kind.__name__}, got "
                                 f"{value!r}")  # fmt: skip
    if meta["n_features"] < 0 or meta["n_actions"] < 1 or meta["episodes_done"] < 0:
        raise AgentFileError(
            f"{path}: meta n_features={meta['n_features']}, n_actions={meta['n_actions']}, "
            f"episodes_done={meta['episodes_done']} out of range"
        )
    try:
        bounds = np.array([meta["lo"], meta["high"]], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AgentFileError(f"{path}: meta lo/high are not lists of numbers ({exc})") from exc
    if bounds.ndim != 2 or bounds.shape[1] < 1 or not np.isfinite(bounds).all() or not (
        bounds[0] < bounds[1]
    ).all():  # fmt: skip
        raise AgentFileError(f"{path}: meta lo/high must be finite with lo < high, got {bounds}")
    if not isinstance(meta["basis"].get("name"), str) or not isinstance(
        meta["basis"].get("params"), dict
    ):  # fmt: skip
        raise AgentFileError(f"{path}: meta basis must hold a name and params")
    missing = {"w", "scale", "rng"} - set(arrays)
    if missing:
        raise AgentFileError(f"{path} is an incomplete okbc agent file: missing {sorted(missing)}")
    return meta, arrays
