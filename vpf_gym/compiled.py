"""The decorator for the project's compiled loops (numba), and where they are cached.

Per-frame work made of many tiny steps (pixel loops, ~100 dark runs, a small MLP) costs
~1 us per NumPy call, whatever the call's size; compiled, it costs its arithmetic.
``compiled`` is ``numba.njit`` in nopython mode, releasing the GIL, with the machine
code cached on disk next to each module (``__pycache__``): the first use after an
install compiles (about 10-20 s for the vision front end on a 2-core machine), later
processes load the cache in well under a second. That first compilation is announced
once per process (a warning of the ``vpf_gym`` logger), so that a first run that
pauses says why.
"""

from __future__ import annotations

import logging

import numba
from numba.core import event

__all__ = ["compiled"]

compiled = numba.njit(cache=True, nogil=True)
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
            "compiling the numba loops once after an install (10-20 s); "
            "later runs load them from the cache"
        )

    def on_end(self, ev: event.Event) -> None:
        pass


event.register("numba:compile", _FirstCompileNotice())
