"""Summaries of outcomes over seeds: rates with intervals, medians with quartiles.

An outcome that flips between seeds is reported as a rate with an interval, never as
one run; a metric over seeds as its median and interquartile range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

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


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50 % of the finite values.

    Sorted values, the lowest and the highest quarter dropped with fractional weights at
    the cut points (as scipy.stats.trim_mean(0.25) for n divisible by 4, and as rliable's
    IQM), so it is defined for any n >= 1: robust to one run gone wrong out of five,
    less noisy than the median. NaN if there are no finite values.
    """
    a = np.sort(np.asarray(values, dtype=float))
    a = a[np.isfinite(a)]
    n = a.size
    if n == 0:
        return math.nan
    lo, hi = 0.25 * n, 0.75 * n  # the kept mass: positions [lo, hi) of the n unit cells
    cells = np.arange(n)
    weights = np.clip(np.minimum(cells + 1, hi) - np.maximum(cells, lo), 0.0, 1.0)
    return float(weights @ a / weights.sum())


def bootstrap_interval(
    values: Sequence[float],
    statistic: Callable[[Sequence[float]], float] = iqm,
    resamples: int = 10_000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the finite ``values``.

    Resamples the values (e.g. one per training seed) with replacement ``resamples``
    times with a seeded generator, so the interval is reproducible. With 5 values the
    interval is wide, which is the point: it says how little 5 seeds pin down.
    """
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    draws = a[rng.integers(0, a.size, size=(resamples, a.size))]
    stats = np.array([statistic(row) for row in draws])
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)
