"""The decorator for the project's compiled loops (numba), and where they are cached.

Per-frame work made of many tiny steps (pixel loops, ~100 dark runs, a small MLP) costs
~1 us per NumPy call, whatever the call's size; compiled, it costs its arithmetic.
``compiled`` is ``numba.njit`` in nopython mode, releasing the GIL, with the machine
code cached on disk next to each module (``__pycache__``): the first use after an
install compiles (about 10-20 s for the vision front end on a 2-core machine), later
processes load the cache in well under a second.
"""

from __future__ import annotations

import numba

__all__ = ["compiled"]

compiled = numba.njit(cache=True, nogil=True)
