"""Warnings that point at the user's line, not into okbc."""

from __future__ import annotations

import sys
import warnings

# Packages whose frames a warning looks past: okbc's own, and numba's, which compiles okbc's
# kernels (a compile-cache warning arises inside numba's dispatcher).
INTERNAL = ("okbc", "numba")


def warn(message: str, category: type[Warning] = RuntimeWarning) -> None:
    """``warnings.warn`` attributed to the first caller outside okbc and numba (the user's
    call of ``learn``, say), or to the outermost frame when all of them are internal (the
    ``okbc`` command)."""
    frame, level = sys._getframe(1), 2
    while frame.f_back is not None and _internal(frame):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)


def _internal(frame) -> bool:
    name = frame.f_globals.get("__name__", "")
    return any(name == package or name.startswith(package + ".") for package in INTERNAL)
