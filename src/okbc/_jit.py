"""numba's ``njit`` with a disk cache that repairs itself.

numba reads its cache entries (an index ``.nbi`` and data ``.nbc`` files per function, pickles
under ``__pycache__``) and trusts them: a file that is truncated (a process killed while
writing), emptied, filled with other bytes or taken from another function raises at every later
load, so every later run fails until the user finds and deletes it. okbc owns the entries of
its own functions: :class:`RepairingCache` treats any entry that does not load, or that holds
another function's code, as a miss. It deletes that function's entries, warns once per
function, and numba compiles afresh and writes a good entry.

Processes that compile the same function at once each compile it (numba writes every file
under a temporary name and renames it), so a cold start of several workers costs CPU, not
correctness.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
from numba.core import sigutils, types
from numba.core.caching import FunctionCache

from okbc._warn import warn


class CacheRepairWarning(RuntimeWarning):
    """A broken entry of okbc's compile cache was found, removed and will be recompiled."""


class RepairingCache(FunctionCache):
    """numba's per-function disk cache, where a broken entry is a miss that is repaired."""

    def load_overload(self, sig, target_context):
        try:
            result = super().load_overload(sig, target_context)
        except Exception as exc:  # any failure to unpickle or rebuild: the entry is broken
            self._discard(f"{type(exc).__name__}: {exc}")
            return None
        if result is not None and not self._holds_this_function(result, sig):
            self._discard(f"it holds {result.fndesc.qualname} for {result.signature.args}")
            return None
        return result

    def _holds_this_function(self, result, sig) -> bool:
        fndesc = result.fndesc
        return (
            fndesc.qualname == self._py_func.__qualname__
            and fndesc.modname == self._py_func.__module__
            and tuple(result.signature.args) == tuple(sigutils.normalize_signature(sig)[0])
        )

    def _discard(self, why: str) -> None:
        """Delete every cache file of this function (index and data), so numba recompiles."""
        index = Path(self._cache_file._index_path)
        stem = index.name.removesuffix(".nbi")
        for path in index.parent.glob(f"{stem}.*"):
            if path.suffix in (".nbi", ".nbc"):
                path.unlink(missing_ok=True)
        warn(
            f"okbc's compile cache entry for {self._py_func.__qualname__} in {index.parent} "
            f"was broken ({why:.200}); it was removed and the function is compiled again",
            CacheRepairWarning,
        )


def compile_unliteral(dispatcher) -> None:
    """Make numba compile ``dispatcher`` for its arguments' plain types when another compiled
    function calls it: numba would compile a copy per literal value passed (``f(x, -1)``,
    ``f(x, True)``, ``k = 1; f(k)``: ``Literal[int](-1)``, ``Literal[bool](True)``), each a
    whole compile (0.3-1.4 s of a cold start for the learners' updates) with the same code."""
    template = dispatcher.get_call_template

    def get_call_template(args, kws):
        plain = {k: types.unliteral(v) for k, v in kws.items()}
        return template(tuple(types.unliteral(a) for a in args), plain)

    dispatcher.get_call_template = get_call_template


def njit(**options) -> Callable[[Callable], Any]:
    """``numba.njit(**options)``, compiled once per plain signature
    (:func:`compile_unliteral`); with ``cache=True`` the cache is a :class:`RepairingCache`."""
    cache = options.pop("cache", False)

    def decorate(function: Callable) -> Any:
        dispatcher = numba.njit(**options)(function)
        compile_unliteral(dispatcher)
        if cache:
            dispatcher._cache = RepairingCache(dispatcher.py_func)
        return dispatcher

    return decorate
