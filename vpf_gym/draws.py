"""Scalar draws from a NumPy ``Generator``, bit for bit as its own methods, at a third
of their cost (a reset draws a dozen of them, and random actions reset every few steps).
"""

from __future__ import annotations

import numpy as np


def uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """``float(rng.uniform(low, high))`` for float bounds: NumPy draws ``low + (high -
    low) * random()``, the same float from the same place in the stream (tested)."""
    return low + (high - low) * rng.random()
