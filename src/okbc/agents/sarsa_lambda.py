"""SARSA(lambda) with a linear Q-function over an okbc basis, on two paths with one algorithm.

    agent = SarsaLambda(env, basis=KernelClustering())
    agent.learn(episodes=100)
    action, _ = agent.predict(obs)

The **compiled** path runs whole episodes inside numba (task dynamics, basis and update); it
serves okbc's own tasks, also behind ``gymnasium.make``'s standard wrappers. The **generic**
path steps any ``gymnasium.Env`` with a 1-D Box observation and Discrete actions from Python and
calls the same numba kernels (:mod:`okbc.agents._kernels`) for basis and update, so the same
transitions give identical numbers on both.
"""

from __future__ import annotations

import json
import os
import time
import zipfile
from pathlib import Path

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
from okbc.validation import check_choice, check_in_range, check_int

PATHS = ("auto", "compiled", "generic")
TRACES = ("accumulating", "replacing")
FILE_FORMAT = "okbc.SarsaLambda/1"
# Wrappers that change nothing the agent sees, so the compiled path may look through them.
_TRANSPARENT_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


class DivergenceError(FloatingPointError):
    """The TD error became non-finite; the agent was restored to its state before the episode."""


class SarsaLambda:
    """SARSA(lambda) (Sutton & Barto) with a linear Q-function over ``basis``.

    Parameters
    ----------
    env : gymnasium.Env or None
        1-D Box observations, Discrete actions. ``None`` only when loading for ``predict``.
    basis : okbc.bases.Basis
        The features; a growing basis (``KernelClustering``) grows the weights with it.
    alpha : float > 0 or None, default None
        Step size; ``None`` takes the basis's ``default_alpha`` (0.05 for KernelClustering,
        the paper's; 0.01 for Fourier, RL-Library's Fourier agent's).
    gamma : float in [0, 1], default 1.0
        Discount (the paper: 1).
    lam : float in [0, 1], default 0.9
        Trace decay (the paper: 0.9).
    epsilon : float in [0, 1], default 0.0
        Exploration; 0 is Algorithm 1's greedy policy. Ties are always broken at random.
    traces : {"accumulating", "replacing"}, default "accumulating"
    seed : int or None
        Seeds the environment's first reset and the agent's own generator.
    path : {"auto", "compiled", "generic"}, default "auto"
        ``"auto"`` compiles whenever the environment allows it.
    """

    def __init__(
        self,
        env: gym.Env | None,
        basis: Basis,
        alpha: float | None = None,
        gamma: float = 1.0,
        lam: float = 0.9,
        epsilon: float = 0.0,
        traces: str = "accumulating",
        seed: int | None = None,
        path: str = "auto",
    ) -> None:
        if not isinstance(basis, Basis):
            raise TypeError(
                f"basis must be an okbc basis (KernelClustering, Fourier), got {basis!r}"
            )
        self.alpha = (
            basis.default_alpha
            if alpha is None
            else check_in_range("alpha", alpha, 0.0, np.inf, low_open=True, high_open=True)
        )
        self.gamma = check_in_range("gamma", gamma, 0.0, 1.0)
        self.lam = check_in_range("lam", lam, 0.0, 1.0)
        self.epsilon = check_in_range("epsilon", epsilon, 0.0, 1.0)
        self.traces = check_choice("traces", traces, TRACES)
        self.path = check_choice("path", path, PATHS)
        if seed is not None:
            check_int("seed", seed, 0)
        self.seed = seed
        self.basis = basis
        self.env = env
        self.episodes_done = 0
        self._env_seeded = False
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._env_seed = int(seeds[0].generate_state(1)[0])
        self._rng = _rng.new_state(seeds[1])
        self._compiled = None
        if env is not None:
            observation_space, n_actions = check_spaces(env)
            basis.bind(observation_space, n_actions)
            self._compiled = self._resolve_path(env)
            self._allocate()

    def _allocate(self) -> None:
        b = self.basis
        self._kernels = K.specialize(b.kernels)
        cap = b.capacity
        self.w = np.zeros(cap)
        self.e = np.zeros(cap)
        self.scale = b.step_scale()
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
        """The constants the numba kernels read (:data:`okbc.agents._kernels.SETTINGS`)."""
        b = self.basis
        return K.make_settings(
            alpha=self.alpha,
            gamma=self.gamma,
            lam=self.lam,
            epsilon=self.epsilon,
            replacing=self.traces == "replacing",
            new_weight=K.NEW_WEIGHT_CODES[b.new_weight],
            new_weight_scale=b.new_weight_scale,
            cluster_first=b.update_order == "cluster_first",
        )

    # -- learning ------------------------------------------------------------------------------

    def learn(self, episodes: int) -> dict[str, np.ndarray]:
        """Run ``episodes`` learning episodes; returns per-episode arrays.

        Keys: ``episode`` (counting from 0 over the agent's life), ``steps``, ``return``,
        ``basis_size`` (features after the episode) and ``seconds``.
        """
        check_int("episodes", episodes, 1)
        if self.env is None:
            raise RuntimeError("this agent has no environment: pass env= to SarsaLambda.load")
        settings = self.settings
        records = {k: [] for k in ("episode", "steps", "return", "basis_size", "seconds")}
        for _ in range(episodes):
            snapshot = self._snapshot()
            start = time.perf_counter()
            obs = self._reset()
            run = self._compiled_episode if self._compiled is not None else self._generic_episode
            steps, total, diverged_at = run(obs, settings)
            if diverged_at is None and not np.isfinite(self.w[: self.basis.n_features]).all():
                diverged_at = steps
            if diverged_at is not None:
                self._restore(snapshot)
                raise DivergenceError(
                    f"the TD error became non-finite at step {diverged_at} of episode "
                    f"{self.episodes_done} (alpha={self.alpha}, gamma={self.gamma}, "
                    f"lam={self.lam}, traces={self.traces!r}, basis={self.basis!r}); the agent "
                    "was restored to its state before that episode. A smaller alpha usually helps."
                )
            records["episode"].append(self.episodes_done)
            records["steps"].append(steps)
            records["return"].append(total)
            records["basis_size"].append(self.basis.n_features)
            records["seconds"].append(time.perf_counter() - start)
            self.episodes_done += 1
        return {k: np.array(v) for k, v in records.items()}

    def _reset(self) -> np.ndarray:
        if self._env_seeded:
            obs, _ = self.env.reset()
        else:
            obs, _ = self.env.reset(seed=self._env_seed)
            self._env_seeded = True
        return np.asarray(obs, dtype=np.float64)

    def _compiled_episode(self, obs: np.ndarray, settings: np.ndarray):
        task, b = self._compiled, self.basis
        raw = self.env.unwrapped
        max_steps = -1 if task.max_steps is None else task.max_steps
        run_episode = K.specialize(b.kernels, (task.step, task.observe)).run_episode
        steps, total, status, n, b.state, self.w, self.e, self.scale, phi_s, phi_next, state = (
            run_episode(
                b.state,
                b.n_features,
                b.max_features,
                self.w,
                self.e,
                self.scale,
                *self._phi,
                self._q,
                b.lo,
                b.width,
                raw.state.copy(),
                obs,
                max_steps,
                settings,
                self._rng,
            )
        )
        b.n_features = n
        self._phi = (phi_s, phi_next)
        raw.state = state
        return steps, total, steps if status == K.STATUS_DIVERGED else None

    def _generic_episode(self, obs: np.ndarray, settings: np.ndarray):
        b, kernels, env = self.basis, self._kernels, self.env
        s = scale_state(obs, b.lo, b.width)
        self._make_room()
        a, b.n_features = kernels.begin_episode(
            b.state, b.n_features, self.w, self.e, self._phi[0], self._q, s, settings, self._rng
        )
        steps, total = 0, 0.0
        while True:
            obs, reward, terminated, truncated, _ = env.step(int(a))
            steps += 1
            total += float(reward)
            s_next = scale_state(np.asarray(obs, dtype=np.float64), b.lo, b.width)
            self._make_room()
            phi_s, phi_next = self._phi
            a, b.n_features, delta = kernels.transition(
                b.state,
                b.n_features,
                self.w,
                self.e,
                self.scale,
                phi_s,
                phi_next,
                self._q,
                s,
                a,
                float(reward),
                s_next,
                bool(terminated),
                bool(truncated),
                settings,
                self._rng,
            )
            if not np.isfinite(delta):
                return steps, total, steps
            if terminated or truncated:
                return steps, total, None
            s = s_next
            self._phi = (phi_next, phi_s)

    def _make_room(self) -> None:
        b = self.basis
        if K.is_full(b.n_features, self.w.shape[0], b.max_features):
            b.state, self.w, self.e, self.scale, *phi = self._kernels.make_room(
                b.state, b.max_features, self.w, self.e, self.scale, *self._phi
            )
            self._phi = tuple(phi)

    def _snapshot(self):
        b = self.basis
        arrays = {k: v.copy() for k, v in b.arrays().items()}
        return arrays, b.n_features, self.w.copy(), self.scale.copy(), self._rng.copy()

    def _restore(self, snapshot) -> None:
        arrays, n, w, scale, rng = snapshot
        self.basis.set_state(arrays, n)
        self.w, self.scale, self._rng = w, scale, rng
        self.e = np.zeros_like(w)
        cap, m = w.shape[0], self.basis.n_actions
        self._phi = (np.zeros((cap, m)), np.zeros((cap, m)))

    # -- using what was learned ----------------------------------------------------------------

    def q_values(self, obs) -> np.ndarray:
        """Q(obs, a) for every action."""
        b = self.basis
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (b.n_dims,):
            raise ValueError(f"obs must have shape ({b.n_dims},), got {obs.shape}")
        phi = np.zeros((self.w.shape[0], b.n_actions))
        b.kernels[0](b.state, b.n_features, scale_state(obs, b.lo, b.width), phi)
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
            "basis": {"name": type(b).__name__, "params": b.get_params()},
            "agent": {
                "alpha": self.alpha,
                "gamma": self.gamma,
                "lam": self.lam,
                "epsilon": self.epsilon,
                "traces": self.traces,
                "seed": self.seed,
                "path": self.path,
            },
            "n_features": b.n_features,
            "n_actions": b.n_actions,
            "lo": b.lo.tolist(),
            "high": (b.lo + b.width).tolist(),
            "episodes_done": self.episodes_done,
        }
        arrays = {f"basis.{k}": v for k, v in b.arrays().items()}
        arrays.update(w=self.w, scale=self.scale, rng=self._rng)
        atomic_savez(path, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, env: gym.Env | None = None) -> SarsaLambda:
        """Read an agent written by :meth:`save`; pass ``env`` to go on learning."""
        meta, arrays = read_agent_file(Path(path))
        basis_cls = {c.__name__: c for c in BASES.values()}[meta["basis"]["name"]]
        basis = basis_cls(**meta["basis"]["params"])
        bounds = np.array([meta["lo"], meta["high"]]).T
        space = spaces.Box(bounds[:, 0], bounds[:, 1], dtype=np.float64)
        if env is not None:
            observation_space, n_actions = check_spaces(env)
            if observation_space.shape != space.shape or n_actions != meta["n_actions"]:
                raise ValueError(
                    f"{path} was saved for {space.shape[0]}-d observations and "
                    f"{meta['n_actions']} actions; this env has {observation_space.shape[0]} and "
                    f"{n_actions}"
                )
        agent = cls(None, basis, **meta["agent"])
        basis.bind(space, meta["n_actions"])
        basis.set_state(
            {k[6:]: v for k, v in arrays.items() if k.startswith("basis.")}, meta["n_features"]
        )
        agent._allocate()
        agent.w, agent.scale, agent._rng = arrays["w"], arrays["scale"], arrays["rng"]
        agent.e = np.zeros_like(agent.w)
        agent.episodes_done = meta["episodes_done"]
        agent.env = env
        agent._env_seeded = env is not None and meta["episodes_done"] > 0
        if env is not None:
            agent._compiled = agent._resolve_path(env)
        return agent


def check_spaces(env: gym.Env) -> tuple[spaces.Box, int]:
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise TypeError(
            "SarsaLambda supports 1-D Box observation spaces and Discrete action spaces; "
            f"this env's observation space is {obs_space!r}"
        )
    if not isinstance(act_space, spaces.Discrete) or int(act_space.start) != 0:
        raise TypeError(
            "SarsaLambda supports 1-D Box observation spaces and Discrete action spaces starting "
            f"at 0; this env's action space is {act_space!r}"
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


def read_agent_file(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path} is not a readable okbc agent file ({exc})") from exc
    try:
        meta = json.loads(str(arrays.pop("meta")))
        is_agent = isinstance(meta, dict) and meta.get("format") == FILE_FORMAT
    except (KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not an okbc agent file ({exc})") from exc
    if not is_agent:
        raise ValueError(f"{path} is not an okbc agent file (expected format {FILE_FORMAT})")
    missing = {"w", "scale", "rng"} - set(arrays)
    if missing:
        raise ValueError(f"{path} is an incomplete okbc agent file: missing {sorted(missing)}")
    return meta, arrays
