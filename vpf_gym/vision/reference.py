"""The vision pipeline step by step in Python: the readable specification of ``features``.

:class:`~vpf_gym.vision.features.FeatureExtractor` runs the compiled pipeline
(:mod:`~vpf_gym.vision.pipeline`); :func:`reference_features` is the same algorithm
written as the sequence of NumPy and small compiled calls it was first built from
(the steps of :mod:`~vpf_gym.vision.features`' docstring, one after the other). It is
~4x slower and kept for reading and for the test that the compiled pipeline gives its
results on the env's frames (``tests/test_vision_batch.py``).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from vpf_gym.vision.circle import Circle, frame_sums, solve_circle, unit_forward, window_inliers
from vpf_gym.vision.curvature import lookahead_curvature, recentre, three_point
from vpf_gym.vision.kernels import main_point
from vpf_gym.vision.path_features import EMPTY1, EMPTY2, NAN, PathFeatures
from vpf_gym.vision.tape import blurred_gray, flat_field, gray_levels, tape_runs

if TYPE_CHECKING:
    from vpf_gym.vision.features import FeatureExtractor

__all__ = ["reference_features"]

logger = logging.getLogger(__name__)
_GAP_ROWS = (0, 3, 6, 10)  # [px] widening search for the main point around the horizon


def reference_features(
    ex: FeatureExtractor,
    image: np.ndarray,
    *,
    lookahead: int = 0,
    lookahead_step: float = 0.05,
    method: str = "lsq",
) -> PathFeatures:
    """What ``ex(image, lookahead=..., lookahead_step=..., method=...)`` returns,
    computed step by step (arguments as :meth:`FeatureExtractor.__call__`'s, checked
    there: this function trusts them)."""
    la_s = np.arange(1, lookahead + 1) * float(lookahead_step) if lookahead else EMPTY1

    def invisible(reason: str) -> PathFeatures:
        logger.debug("path not visible: %s", reason)
        return PathFeatures(
            NAN, NAN, NAN, False, 0.0, EMPTY2, la_s, np.full(lookahead, NAN), reason
        )

    tb = ex.tables
    g = blurred_gray(image, ex.camera)
    if ex.threshold == "adaptive":
        # Flat-field: uneven light becomes a uniform floor before the global step.
        g = flat_field(g, ex.closing_kernel)
    levels = gray_levels(g, *ex.otsu_sample)
    if levels is None:
        return invisible("uniform image")
    tape, floor, separation, dark_share, thr = levels
    if floor - tape < ex.min_contrast:
        return invisible(f"contrast {floor - tape:.0f} < {ex.min_contrast:g} grey levels")
    if separation < ex.min_separation:
        return invisible(f"grey classes not separated ({separation:.1f} sd)")
    if not 0.002 <= dark_share <= 0.4:
        return invisible(f"dark share {dark_share:.2f} not that of a tape")

    runs = tape_runs(g, thr, tape, floor, tb, ex.line_width)
    if runs is None:
        return invisible("no tape-like runs")
    floats, ints = runs
    px, py, wts = floats[:, 1], floats[:, 2], floats[:, 3]

    # --- main point: on the rows around the horizon, closest to y = 0 (a gap in
    # the tape there: a few rows further; the fit bridges it), and the band of rows
    # of its component for a first fit --------------------------------------------
    best, band = main_point(
        floats,
        ints,
        ex.camera.height,
        tb.horizon_rows,
        _GAP_ROWS,
        ex.min_extent,
    )
    if best < 0:
        return invisible("no tape on or near the horizon rows")
    if band.size < 3:
        return invisible("too few tape rows at the horizon")
    tx, ty = unit_forward(float(px[band[-1]] - px[band[0]]), float(py[band[-1]] - py[band[0]]))
    circle = Circle(float(px[best]), float(py[best]), tx, ty)
    circle.c, circle.B, circle.D = solve_circle(
        frame_sums(px, py, wts, band, (circle.ox, circle.oy, tx, ty))
    )
    if not math.isfinite(circle.c):
        return invisible("degenerate fit")

    # --- re-centre on P_r, full window, all runs consistent with the circle ----
    # (one pass measured as accurate as two on the benchmark, at less cost)
    for half, tol in ex.passes:
        recentred = recentre(circle, tb.H)
        if recentred is None:
            return invisible("the fitted path does not reach the horizon")
        circle = recentred
        # inliers ordered along the path, their abscissae a [m] in the new frame
        inl, a_in, sq_res, sums = window_inliers(
            px,
            py,
            wts,
            (circle.ox, circle.oy, circle.tx, circle.ty),
            (circle.c, circle.B, circle.D),
            tol,
            half,
        )
        if inl.size < 6:
            return invisible("too few tape points near the horizon")
        circle.c, circle.B, circle.D = solve_circle(sums)
        if not math.isfinite(circle.c):
            return invisible("degenerate fit")

    final = recentre(circle, tb.H)
    if final is None:
        return invisible("the fitted path does not reach the horizon")
    y0, y1 = tb.y_range
    if not y0 <= final.oy <= y1:
        return invisible("the path crosses the horizon outside the image")
    if max(float(a_in[0]), -float(a_in[-1])) > ex.max_gap:
        return invisible("no tape seen within max_gap of the horizon")

    Z = -final.oy
    theta_r = -math.atan2(final.ty, final.tx)
    curvature = float(circle.curvature)  # fitted in the frame of the previous centre
    if method == "three_point":
        three = three_point(px[inl], py[inl], a_in, tb.H, ex.spacing)
        if three is None:
            return invisible("three-point estimate impossible (too short)")
        Z, theta_r, curvature = three
    if ex.view_window is not None and (
        abs(Z) > ex.view_window[0] or abs(theta_r) > ex.view_window[1]
    ):
        return invisible(
            f"outside the calibrated window: Z = {Z:+.3f} m, theta_r = {theta_r:+.3f} "
            f"rad (limits |Z| <= {ex.view_window[0]:g} m, "
            f"|theta_r| <= {ex.view_window[1]:g} rad)"
        )

    rms = math.sqrt(sq_res / inl.size)
    support = float(a_in[-1] - a_in[0])
    confidence = (
        min(1.0, support / (2.0 * ex.window))
        * min(1.0, (separation - ex.min_separation) / 4.0 + 0.25)
        * math.exp(-((rms / ex.tolerance) ** 2))
    )
    la_c = (
        lookahead_curvature(final, px + 1j * py, wts, la_s, ex.window, ex.tolerance)
        if lookahead
        else EMPTY1
    )
    return PathFeatures(
        Z,
        theta_r,
        curvature,
        True,
        min(max(confidence, 0.0), 1.0),
        floats[inl, 1:3],
        la_s,
        la_c,
    )
