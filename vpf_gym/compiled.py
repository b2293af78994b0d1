"""The decorator for the project's compiled loops (numba), and where they are cached.

Per-frame work made of many tiny steps (pixel loops, ~100 dark runs, a small MLP) costs
~1 us per NumPy call, whatever the call's size; compiled, it costs its arithmetic.
``compiled`` is ``numba.njit`` in nopython mode, releasing the GIL, with the machine
code cached on disk next to each module (``__pycache__``): the first use after an
install compiles (about 30-45 s for the vision pipeline on a 2-core machine), later
processes load the cache in well under a second. That first compilation is announced
once per process (a warning of the ``vpf_gym`` logger), so that a first run that
pauses says why.

Numba keys a cached loop to its own source file only, but the vision pipeline's loops
call (and inline) loops of other modules: a cache kept after editing ``circle.py`` would
run the old circle code inside ``pipeline.py``'s loops. So the package's loops are
cached with a stamp of every module holding compiled loops that may call each other
(``vpf_gym/vision/*.py`` and this file) besides their own: changing any of them
recompiles them all (:class:`_PackageStampLocator`).

``compiled_ieee`` is the same with NumPy's error model (a float division by zero gives
inf or NaN instead of raising), for loops that run inside a batch, where one
degenerate frame must not abort the others.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import pathlib
from typing import Any

import numba
import numpy as np
from numba.core import caching, event

__all__ = ["compiled", "compiled_ieee"]

_PACKAGE = pathlib.Path(__file__).resolve().parent
_GROUP = (_PACKAGE / "vision", _PACKAGE / "compiled.py")  # loops that call each other


@functools.lru_cache(maxsize=1)
def _group_stamp() -> tuple[tuple[str, float, int], ...]:
    """(name, mtime, size) of every module of the group, once per process."""
    files = [*sorted(_GROUP[0].glob("*.py")), _GROUP[1]]
    return tuple((f.name, f.stat().st_mtime, f.stat().st_size) for f in files)


def _in_package(py_file: str) -> bool:
    return pathlib.Path(py_file).resolve().is_relative_to(_PACKAGE)


# Public names since numba 0.60, with a leading underscore before.
_IMPL: Any = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # type: ignore[attr-defined]
_IN_TREE: Any = (
    getattr(caching, "InTreeCacheLocator", None) or caching._InTreeCacheLocator  # type: ignore[attr-defined]
)
_USER: Any = (
    getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator  # type: ignore[attr-defined]
)


class _PackageStampLocator(_IN_TREE):  # type: ignore[misc]
    """Numba's ``__pycache__`` locator, stale when any module of the group changes."""

    def get_source_stamp(self):  # type: ignore[no-untyped-def]
        st = os.stat(self._py_file)
        return (st.st_mtime, st.st_size, _group_stamp())

    @classmethod
    def from_function(cls, py_func, py_file):  # type: ignore[no-untyped-def]
        return super().from_function(py_func, py_file) if _in_package(py_file) else None


class _PackageStampUserLocator(_USER):  # type: ignore[misc]
    """The same under ``NUMBA_CACHE_DIR`` when it is set (numba's first choice)."""

    get_source_stamp = _PackageStampLocator.get_source_stamp

    @classmethod
    def from_function(cls, py_func, py_file):  # type: ignore[no-untyped-def]
        return super().from_function(py_func, py_file) if _in_package(py_file) else None


# Numba tries its locators in order: ours first, in numba's own order of preference.
_IMPL._locator_classes[:0] = [_PackageStampUserLocator, _PackageStampLocator]

compiled = numba.njit(cache=True, nogil=True)
compiled_ieee = numba.njit(cache=True, nogil=True, error_model="numpy")
log = logging.getLogger("vpf_gym")


class _FirstCompileNotice(event.Listener):
    """Logs one line when numba first starts compiling a loop of this package (a cache
    miss: loading a cached loop sends no ``numba:compile`` event)."""

    announced = False

    def on_start(self, ev: event.Event) -> None:
        # Every numba compile in the process comes here: read it defensively.
        func = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
        if self.announced or not str(getattr(func, "__module__", "")).startswith("vpf_gym."):
            return
        self.announced = True
        log.warning(
            "compiling the numba loops once after an install (30-45 s); "
            "later runs load them from the cache"
        )

    def on_end(self, ev: event.Event) -> None:
        pass


event.register("numba:compile", _FirstCompileNotice())


@compiled_ieee
def all_finite(values: np.ndarray) -> bool:
    """Whether no value of ``values`` (N,) is NaN or infinite (one compiled pass: the
    paths and tapes of a reset are checked with it)."""
    for v in values:
        if not math.isfinite(v):
            return False
    return True
