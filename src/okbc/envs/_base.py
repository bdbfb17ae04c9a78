"""What every okbc task shares: the compiled-step contract and the Gymnasium wrapper around it.

The compiled-step contract
--------------------------
Each task module defines, per variant, two numba ``@njit`` functions over a float64 state array:

    step(state: float64[::1], action: int64) -> (next_state: float64[::1], reward: float64,
                                                 terminated: bool)
    observe(state: float64[::1]) -> float64[::1]

``step`` is pure: it never writes to ``state`` and returns a new array. ``observe`` maps the
internal state to what the agent sees, as float64 values; for the ``"gymnasium"`` variants these
are already rounded to float32, so the value equals the environment's float32 observation
exactly. Any numba code (the agents' compiled episode loop among them) can call both; the pair is
exposed as :class:`CompiledTask` by every okbc environment's ``compiled_task`` attribute.

Start states are drawn in Python, from the environment's ``np_random``, exactly as Gymnasium
draws them, so that a seed gives the same episode on every path.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import numbers
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import llvmlite.binding
import numpy as np
from gymnasium.envs.classic_control.utils import maybe_parse_reset_bounds
from numba import float64, types

from okbc._jit import njit
from okbc._registry import VARIANTS
from okbc.validation import check_bool, check_in_range, check_int

# Gymnasium's task exactly, the RL-Library task the paper ran, or a task of okbc's own.

# Gymnasium squares numpy float64 scalars with ``x**2``, which calls the C library's pow(); that
# is not always x * x (it differs in the last bit for some x). numba and LLVM turn any pow(x, 2)
# they recognise into x * x, so reach libm's pow under a name LLVM does not know.
_libm = ctypes.CDLL(ctypes.util.find_library("m"))
llvmlite.binding.add_symbol("okbc_libm_pow", ctypes.cast(_libm.pow, ctypes.c_void_p).value)
libm_pow = types.ExternalFunction("okbc_libm_pow", float64(float64, float64))
# The largest reward scale or shift: rewards stay far from overflowing a 10^5-step return.
MAX_REWARD_FACTOR = 1e12


@njit(cache=True)
def observe_float32(state):
    """The state as Gymnasium observes it: rounded to float32 (returned as float64 values)."""
    return state.astype(np.float32).astype(np.float64)


@njit(cache=True)
def observe_state(state):
    """The state itself, as RL-Glue passes it (float64)."""
    return state.copy()


class CompiledTask(NamedTuple):
    """The numba functions of one task variant, plus its step cap (``None``: no cap)."""

    step: Any
    observe: Any
    max_steps: int | None


def check_variant(variant: object, allowed: tuple[str, ...] = VARIANTS) -> str:
    if variant not in allowed:
        raise ValueError(f"variant must be one of {allowed}, got {variant!r}")
    return variant  # type: ignore[return-value]


def check_max_steps(max_steps: object) -> int | None:
    """A positive int that the kernels' int64 step count can reach, or None."""
    if max_steps is None:
        return None
    try:
        return check_int("max_steps", max_steps, 1)
    except (TypeError, ValueError) as exc:
        message = f"max_steps must be a positive int below 2**63 or None, got {max_steps!r}"
        raise type(exc)(message) from None


def rlglue_only(variant: str, **options: object) -> None:
    """Refuse options that exist only in the RL-Library task when the variant is Gymnasium's."""
    given = [name for name, value in options.items() if value]
    if variant != "rlglue" and given:
        raise ValueError(
            f"option {given[0]!r} exists only for variant='rlglue', got variant={variant!r}"
        )


def reset_bounds(options: dict | None, low: float, high: float) -> tuple[float, float]:
    """Gymnasium's ``reset(options={"low": ..., "high": ...})``, refusing any other key."""
    unknown = sorted(set(options or {}) - {"low", "high"})
    if unknown:
        raise ValueError(f"reset options may be 'low' and 'high', got {unknown[0]!r}")
    return maybe_parse_reset_bounds(options, low, high)


def refuse_reset_options(options: dict | None, task: str) -> None:
    if options:
        raise ValueError(f"{task}.reset takes no options, got {sorted(options)!r}")


def no_reset_options(options: dict | None) -> None:
    if options:
        raise ValueError(
            f"variant='rlglue' takes no reset options, got {sorted(options)!r}; "
            "use the random_start argument instead"
        )


class OkbcEnv(gym.Env):
    """A ``gymnasium.Env`` around a task's compiled ``step``/``observe`` pair.

    Subclasses set ``action_space``, ``observation_space`` and ``compiled_task`` in ``__init__``
    and implement ``_initial_state``; stepping, the step cap and action checks live here.

    Parameters
    ----------
    variant : {"gymnasium", "rlglue"}, default "gymnasium"
        Gymnasium's task exactly, or the RL-Library task the paper ran.
    random_start : bool, default False
        ``variant="rlglue"`` only: RL-Library's random start instead of its fixed one.
    max_steps : int > 0 or None, default None
        Truncate an episode after this many steps (``None``: never).
    reward_scale, reward_shift : float, default 1.0 and 0.0
        Every reward r becomes ``reward_scale * r + reward_shift`` (the same task in other
        units, or another task: a shift changes which episode lengths pay); the compiled path
        applies them as ``step`` does.
    render_mode : None
        okbc's tasks do not render.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    #: (low, high) per observation dimension that okbc's experiments scale states by when the
    #: observation space is unbounded (``None``: the space's own bounds)
    state_bounds: ClassVar[list[list[float]] | None] = None
    #: its name in figures and reports
    title: ClassVar[str]
    #: whether longer episodes are better (balancing) rather than worse (reaching a goal)
    longer_is_better: ClassVar[bool] = False
    #: the variants the task has (an own task of okbc's has the one, "okbc")
    variants: ClassVar[tuple[str, ...]] = ("gymnasium", "rlglue")

    compiled_task: CompiledTask
    _obs_dtype: type

    def __init__(
        self,
        variant: str,
        random_start: bool,
        max_steps: int | None,
        render_mode: str | None,
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
    ) -> None:
        self.variant = check_variant(variant, self.variants)
        self.reward_scale = check_in_range(
            "reward_scale", reward_scale, -MAX_REWARD_FACTOR, MAX_REWARD_FACTOR
        )
        self.reward_shift = check_in_range(
            "reward_shift", reward_shift, -MAX_REWARD_FACTOR, MAX_REWARD_FACTOR
        )
        rlglue_only(self.variant, random_start=random_start)
        self.random_start = check_bool("random_start", random_start)
        self.max_steps = check_max_steps(max_steps)
        if render_mode is not None:
            raise ValueError(
                f"render_mode must be None (okbc tasks do not render), got {render_mode!r}"
            )
        self.render_mode = None
        self.state: np.ndarray | None = None
        self._elapsed = 0
        self._done = True

    def _initial_state(self, options: dict | None) -> np.ndarray:
        raise NotImplementedError

    def _initial_observation(self) -> np.ndarray:
        return self.compiled_task.observe(self.state)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.state = np.asarray(self._initial_state(options), dtype=np.float64)
        self._elapsed = 0
        self._done = False
        return self._initial_observation().astype(self._obs_dtype), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset()")
        a = self._check_action(action)
        self.state, reward, terminated = self.compiled_task.step(self.state, a)
        self._elapsed += 1
        truncated = (
            not terminated and self.max_steps is not None and self._elapsed >= self.max_steps
        )
        self._done = bool(terminated or truncated)
        obs = self.compiled_task.observe(self.state).astype(self._obs_dtype)
        reward = float(reward) * self.reward_scale + self.reward_shift
        return obs, reward, bool(terminated), bool(truncated), {}

    def _check_action(self, action) -> int:
        n = int(self.action_space.n)
        value = action.item() if isinstance(action, np.ndarray) and action.shape == () else action
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < n:
            raise ValueError(f"action must be an integer in {{0, ..., {n - 1}}}, got {action!r}")
        return int(value)
