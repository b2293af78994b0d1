"""Summaries of outcomes over seeds: rates with intervals, medians with quartiles.

An outcome that flips between seeds is reported as a rate with an interval, never as
one run; a metric over seeds as its median and interquartile range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z_95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % by default); (0, 1) with no trials.

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n
    successes (20 of 20 gives [0.839, 1]).
    """
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # At 0 or n successes the bound is exactly 0 or 1; rounding must not move it.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return lo, hi


def median_iqr(values: Sequence[float]) -> tuple[float, tuple[float, float]]:
    """Median and interquartile range (q25, q75) of the finite values; NaNs if none."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, (math.nan, math.nan)
    q25, q50, q75 = np.percentile(a, [25, 50, 75])
    return float(q50), (float(q25), float(q75))
