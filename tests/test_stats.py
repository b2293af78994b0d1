"""Rates with intervals and medians with quartiles; the process sweep keeps cell order."""

import math

import numpy as np
import pytest

from vpf_gym.experiments.sweep import run_cells
from vpf_gym.stats import median_iqr, wilson_interval


def test_wilson_interval_known_values():
    # Reference values of the Wilson score interval (95 %).
    assert wilson_interval(20, 20) == pytest.approx((0.8389, 1.0), abs=1e-4)
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert wilson_interval(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="successes <= trials"):
        wilson_interval(3, 2)


def test_median_iqr_ignores_nan():
    med, (q25, q75) = median_iqr([1.0, 2.0, 3.0, 4.0, 5.0, math.nan])
    assert (med, q25, q75) == (3.0, 2.0, 4.0)
    med, (q25, q75) = median_iqr([math.nan])
    assert math.isnan(med) and math.isnan(q25)


def _square_plus(x: int, y: int) -> int:
    return x * x + y


def test_run_cells_same_results_in_cell_order_on_two_processes():
    cells = [(i, 10 * i) for i in range(12)]
    expected = [_square_plus(*c) for c in cells]
    assert run_cells(_square_plus, cells, workers=1) == expected
    assert run_cells(_square_plus, cells, workers=2) == expected
    with pytest.raises(ValueError, match="workers must be >= 1"):
        run_cells(_square_plus, cells, workers=0)


def test_iqm_is_the_mean_of_the_middle_half():
    from scipy.stats import trim_mean

    from vpf_gym.stats import iqm

    rng = np.random.default_rng(0)
    for n in (4, 8, 20):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    assert iqm([1.0, 2.0, 3.0, 100.0]) == pytest.approx(2.5)  # the outlier is cut
    # n = 5: positions 1.25..3.75 of the sorted values, weights 0.75, 1, 0.75
    assert iqm([0.0, 1.0, 2.0, 3.0, 1000.0]) == pytest.approx((0.75 + 2 + 2.25) / 2.5)
    assert iqm([7.0]) == 7.0 and np.isnan(iqm([np.nan]))


def test_bootstrap_interval_is_seeded_and_covers_the_statistic():
    from vpf_gym.stats import bootstrap_interval, iqm

    x = [0.2, 0.3, 0.25, 0.5, 0.22]
    lo, hi = bootstrap_interval(x)
    assert (lo, hi) == bootstrap_interval(x)  # reproducible
    assert min(x) <= lo <= iqm(x) <= hi <= max(x)
    assert bootstrap_interval([1.0, 1.0, 1.0]) == (1.0, 1.0)
    wide = bootstrap_interval(x, resamples=2000)
    assert hi - lo > 0.01 and wide[1] - wide[0] > 0.01
