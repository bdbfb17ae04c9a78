"""Parameter checks shared by every okbc class, with messages that say what is allowed."""

from __future__ import annotations

import math
import numbers

import numpy as np

from okbc import _io

# The kernels count in int64: no integer setting may be larger.
INT64_MAX = 2**63 - 1
# A float whose square, and whose reciprocal's square, are normal floats: the bounds of a
# setting that the kernels square or divide by twice (a kernel's width, the regulariser whose
# reciprocal fills online LSPI's inverse).
MIN_SQUARABLE = float(np.sqrt(np.finfo(np.float64).tiny)) * 2
MAX_SQUARABLE = float(np.sqrt(np.finfo(np.float64).max)) / 2
# The largest count (transitions, visits, episodes) okbc reads from a file: 2**53 leaves int64
# room to count on for longer than any run lasts (2**63 - 2**53 more), and float64 holds it
# exactly (epsilon * decay ** transitions, the episode column of a record).
MAX_COUNT = 2**53


def check_number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(value):
        raise TypeError(f"{name} must be a number, got {value!r}")
    return float(value)


def check_numbers(name: str, value: object) -> np.ndarray:
    """``value``, a number or a (nested) sequence of numbers, as a float64 array; a TypeError
    for text or booleans anywhere in it (numpy would read ``"0.05"`` as 0.05 and ``True`` as
    1, and a setting stored as text is another experiment's)."""
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, np.ndarray):
            if item.dtype.kind not in "iuf":
                raise TypeError(f"{name} must hold numbers, got an array of {item.dtype}")
        elif isinstance(item, list | tuple):
            stack.extend(item)
        elif isinstance(item, bool | np.bool_) or not isinstance(item, numbers.Real):
            raise TypeError(f"{name} must be a number or a list of numbers, got {value!r:.80}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (ValueError, OverflowError) as exc:  # ragged lists, ints beyond float64
        raise ValueError(f"{name} must be a number or a list of numbers ({exc})") from None


def check_in_range(
    name: str,
    value: object,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a float, or a ValueError naming it and the allowed interval."""
    x = check_number(name, value)
    too_low = x <= low if low_open else x < low
    too_high = x >= high if high_open else x > high
    if too_low or too_high:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ValueError(f"{name} must be in {interval}, got {value!r}")
    return x


def check_int(name: str, value: object, minimum: int, maximum: int = INT64_MAX) -> int:
    """``value`` as an int in [minimum, maximum] (by default, what int64 holds)."""
    allowed = f"an int >= {minimum}" + (
        " and < 2**63" if maximum == INT64_MAX else f" and <= {maximum:,}"
    )
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be {allowed}, got {value!r}")
    if value < minimum or value > maximum:
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def check_bool(name: str, value: object) -> bool:
    """``value`` if it is ``True`` or ``False`` (numpy's too): never a string or a number."""
    if isinstance(value, np.bool_):
        value = bool(value)
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be true or false, got {value!r}")
    return value


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value  # type: ignore[return-value]


def check_keys(what: str, data: dict, allowed: set[str]) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"unknown {what} {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")


class MemoryLimitError(ValueError):
    """What was asked for would not fit in the memory available: refused before allocating."""


def check_memory(what: str, nbytes: int, hint: str) -> None:
    """Refuse (:class:`MemoryLimitError`, naming ``what`` and both sizes) to allocate
    ``nbytes`` when less memory than that is available, instead of a bare MemoryError (or
    the system's out-of-memory killer) part-way through."""
    available = _io.available_memory()
    if available is not None and nbytes > available:
        raise MemoryLimitError(
            f"{what} would take {nbytes / 2**30:,.2f} GiB, more than the "
            f"{max(available, 0) / 2**30:,.2f} GiB of memory available: {hint}"
        )


def check_counts(name: str, counts: np.ndarray) -> None:
    """Refuse (ValueError) a saved count outside [0, :data:`MAX_COUNT`]."""
    bad = (counts < 0) | (counts > MAX_COUNT)
    if bad.any():
        raise ValueError(f"{name} holds {counts[bad].flat[0]}; a count must be in [0, 2**53]")
