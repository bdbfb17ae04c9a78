"""okbc's compile cache on disk: where it is, what of it this okbc still uses, and pruning.

numba keeps a compiled function as an index (``.nbi``) and data files (``.nbc``) named after
the function, in ``__pycache__`` beside its module (or under ``NUMBA_CACHE_DIR``). okbc compiles
one episode per basis × learner, named after okbc's source (:func:`okbc.agents._kernels.
specialize`), so every edit or upgrade of okbc leaves the old copies behind, never read again:
a development tree gathered 651 MB of them. This module tells the entries in use from the rest.

An entry is *in use* if it is named after a cached function of okbc's compiled modules as they
are now, or after the episode of a registered basis × learner; anything else in those folders
is *stale*: another okbc's, another Python's, or the episode of a basis or learner of your own
(which compiles again on its next use).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from pathlib import Path

from numba.core.caching import FunctionCache
from numba.core.registry import CPUDispatcher

from okbc import _source
from okbc.agents import LEARNERS
from okbc.agents import _kernels as K
from okbc.bases import BASES

SUFFIXES = (".nbi", ".nbc")


@dataclasses.dataclass(frozen=True)
class CacheFiles:
    """okbc's compile cache files: ``in_use`` and ``stale``, each a sorted list of paths."""

    in_use: list[Path]
    stale: list[Path]

    @property
    def folders(self) -> list[Path]:
        return sorted({p.parent for p in self.in_use + self.stale})


def _dispatchers() -> list[CPUDispatcher]:
    """Every disk-cached numba function of okbc's compiled modules, and the episode templates
    of every registered basis × learner."""
    found = []
    for part in _source.COMPILED_CODE:
        name = "okbc." + part.removesuffix(".py")
        modules = [importlib.import_module(name)]
        path = getattr(modules[0], "__path__", None)
        if path is not None:
            modules += [
                importlib.import_module(info.name)
                for info in pkgutil.walk_packages(path, name + ".")
            ]
        found += [v for m in modules for v in vars(m).values() if isinstance(v, CPUDispatcher)]
    for basis in BASES.values():
        for learner in LEARNERS.values():
            found += vars(K.specialize(basis.kernels, learner.kernels)).values()
    return [d for d in found if isinstance(getattr(d, "_cache", None), FunctionCache)]


def _index_paths() -> set[Path]:
    return {Path(d._cache._cache_file._index_path) for d in _dispatchers()}


def stem(path: Path) -> str:
    """The function an entry file belongs to: ``name.nbi`` and ``name.N.nbc`` are ``name``."""
    base = path.name.removesuffix(path.suffix)
    return base.rsplit(".", 1)[0] if path.suffix == ".nbc" else base


def classify(indexes: set[Path]) -> CacheFiles:
    """The cache files in the folders of ``indexes`` (the index paths of the functions in use),
    split into those of the functions in use and the rest."""
    in_use, stale = [], []
    for folder in sorted({p.parent for p in indexes}):
        if not folder.is_dir():
            continue
        wanted = {p.name.removesuffix(".nbi") for p in indexes if p.parent == folder}
        for path in sorted(folder.iterdir()):
            if path.suffix in SUFFIXES and path.is_file() and not path.is_symlink():
                (in_use if stem(path) in wanted else stale).append(path)
    return CacheFiles(in_use, stale)


def cache_files() -> CacheFiles:
    """okbc's compile cache as it is on disk now."""
    return classify(_index_paths())


def remove(paths: list[Path]) -> int:
    """Delete ``paths`` (those already gone are skipped: another process may prune too);
    returns the bytes freed."""
    freed = 0
    for path in paths:
        try:
            size = path.stat().st_size
            path.unlink()
        except FileNotFoundError:
            continue
        freed += size
    return freed


def size(paths: list[Path]) -> int:
    total = 0
    for path in paths:
        try:
            total += path.stat().st_size
        except FileNotFoundError:
            pass
    return total
