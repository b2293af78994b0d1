"""The whole per-frame vision pipeline as one compiled call, and a batch of frames as one.

:class:`~vpf_gym.vision.features.FeatureExtractor` runs steps 1-5 of ``features`` (grey
image and blur, Otsu levels, dark runs, main point, circle fits, three-point and
look-ahead estimates) as a single numba call per frame (:func:`frame_rgb`,
:func:`frame_gray`, :func:`frame_blurred`), so a frame costs its arithmetic plus one
dispatch instead of ~60 Python-level calls. A batch of N frames is the same per-frame
function in a loop (:func:`batch_frames`), which ``features`` runs on the calling thread
or on parts of the batch at once on threads (the compiled loop releases the GIL,
:mod:`~vpf_gym.vision.threads`): every frame is
computed by the same code on its own data, so the result does not depend on the number
of threads, and a batch row equals the single-frame call to the last bit
(``tests/test_vision_batch.py``).

Every outcome is a status code (:data:`VISIBLE` or why not, the ``REASONS`` of
``features``) with up to two numbers for its message, so the compiled code builds no
strings. Per-camera and per-option inputs are packed into two small arrays
(:func:`pack_options`) to keep the dispatch short.
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.compiled import compiled_ieee
from vpf_gym.vision import fit_kernels as fk
from vpf_gym.vision.circle import frame_sums, window_inliers
from vpf_gym.vision.kernels import (
    blurred,
    blurred_gray,
    dark_runs,
    main_point,
    threshold_and_sums,
)

__all__ = [
    "N_OUT",
    "OUT_CONFIDENCE",
    "OUT_CURVATURE",
    "OUT_STATUS",
    "OUT_THETA",
    "OUT_Z",
    "VISIBLE",
    "batch_frame",
    "batch_frames",
    "frame_blurred",
    "frame_gray",
    "frame_rgb",
    "pack_options",
]

# Status codes (the index into features.REASONS).
VISIBLE = 0
UNIFORM, CONTRAST, SEPARATION, DARK_SHARE, NO_RUNS = 1, 2, 3, 4, 5
NO_HORIZON, FEW_ROWS, DEGENERATE, NO_REACH, FEW_POINTS = 6, 7, 8, 9, 10
OUTSIDE_IMAGE, GAP, THREE_POINT, OUTSIDE_WINDOW = 11, 12, 13, 14

# Columns of a frame's output row: Z [m], theta_r [rad], curvature [1/m], confidence,
# status, and two numbers of the status message (contrast, separation or dark share;
# Z and theta_r outside the window).
OUT_Z, OUT_THETA, OUT_CURVATURE, OUT_CONFIDENCE, OUT_STATUS, OUT_D0, OUT_D1 = range(7)
N_OUT = 7

# Integer options (iopts): image height, the two horizon rows, affine rows, method
# (1: three-point), a view window given, look-ahead samples.
_I_HEIGHT, _I_R0, _I_R1, _I_AFFINE, _I_METHOD, _I_WINDOW = range(6)
# Float options (fopts).
(
    _F_LINE_WIDTH,
    _F_WINDOW,
    _F_SPACING,
    _F_MIN_CONTRAST,
    _F_MIN_SEPARATION,
    _F_TOLERANCE,
    _F_MAX_GAP,
    _F_MIN_EXTENT,
    _F_PASS_TOL,
    _F_VIEW_Z,
    _F_VIEW_THETA,
    _F_H,
    _F_Y0,
    _F_Y1,
) = range(14)
_GAP_ROWS = (0, 3, 6, 10)  # [px] widening search for the main point around the horizon
_LEVELS32 = np.arange(256, dtype=np.float32)


def pack_options(ex, method_three_point: bool) -> tuple[np.ndarray, np.ndarray]:
    """(iopts, fopts) of a ``FeatureExtractor`` ``ex`` and the curvature method."""
    tb = ex.tables
    view = ex.view_window
    iopts = np.array(
        [
            ex.camera.height,
            tb.horizon_rows[0],
            tb.horizon_rows[1],
            int(tb.affine_rows),
            int(method_three_point),
            int(view is not None),
        ],
        np.int64,
    )
    fopts = np.array(
        [
            ex.line_width,
            ex.window,
            ex.spacing,
            ex.min_contrast,
            ex.min_separation,
            ex.tolerance,
            ex.max_gap,
            ex.min_extent,
            ex.passes[0][1],
            view[0] if view is not None else math.nan,
            view[1] if view is not None else math.nan,
            tb.H,
            tb.y_range[0],
            tb.y_range[1],
        ]
    )
    return iopts, fopts


@compiled_ieee
def _mean_var(total, squares, n):
    """Mean and variance of n pixels from their integer sums (``tape._mean_var``)."""
    scale = 1.0 / n
    mean = total * scale
    sd = math.sqrt(max(squares * scale - mean * mean, 0.0))
    return mean, sd * sd


@compiled_ieee
def _levels(g, rows, cols):
    """(ok, tape, floor, separation, dark share, threshold): ``tape.gray_levels``."""
    thr, n0, s0, q0, s, q = threshold_and_sums(g, rows, cols)
    n = g.size
    if n0 == 0 or n0 == n:
        return False, 0.0, 0.0, 0.0, 0.0, thr
    mu, var = _mean_var(s, q, n)
    m0, v0 = _mean_var(s0, q0, n0)
    n1 = n - n0
    m1 = (n * mu - n0 * m0) / n1
    v1 = max((n * (var + mu * mu) - n0 * (v0 + m0 * m0)) / n1 - m1 * m1, 0.0)
    within = max((n0 * v0 + n1 * v1) / n, 0.25)
    return True, m0, m1, (m1 - m0) / math.sqrt(within), n0 / n, thr


@compiled_ieee
def _coverage(tape: float, floor: float) -> np.ndarray:
    """``tape.coverage_table``: float32 (floor - grey) / (floor - tape) in [0, 1].

    NumPy computes it in float32 (the Python floats are weak scalars), so here too."""
    scale = np.float32(1.0 / (floor - tape))
    f32 = np.float32(floor)
    lut = np.empty(256, np.float32)
    for i in range(256):
        v = (f32 - _LEVELS32[i]) * scale
        lut[i] = min(max(v, np.float32(0.0)), np.float32(1.0))
    return lut


@compiled_ieee
def _frame(g, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out):
    """Steps 1-5 on the blurred grey image ``g``: (output row (N_OUT,), runs floats
    (K, 4), inlier indices); ``la_out`` receives the look-ahead curvature."""
    out = np.full(N_OUT, np.nan)
    la_out[:] = np.nan
    floats = np.empty((0, 4))
    none = np.empty(0, np.int64)
    ok, tape, floor, separation, dark_share, thr = _levels(g, rows, cols)
    if not ok:
        out[OUT_STATUS] = UNIFORM
        return out, floats, none
    if floor - tape < fopts[_F_MIN_CONTRAST]:
        out[OUT_STATUS], out[OUT_D0] = CONTRAST, floor - tape
        return out, floats, none
    if separation < fopts[_F_MIN_SEPARATION]:
        out[OUT_STATUS], out[OUT_D0] = SEPARATION, separation
        return out, floats, none
    if not 0.002 <= dark_share <= 0.4:
        out[OUT_STATUS], out[OUT_D0] = DARK_SHARE, dark_share
        return out, floats, none
    line_width = fopts[_F_LINE_WIDTH]
    floats, ints = dark_runs(
        g, thr, _coverage(tape, floor), packed, inv_u, iopts[_I_AFFINE] != 0, line_width
    )
    if floats.shape[0] == 0:
        out[OUT_STATUS] = NO_RUNS
        return out, floats, none
    px, py, wts = floats[:, 1], floats[:, 2], floats[:, 3]
    best, band = main_point(
        floats,
        ints,
        iopts[_I_HEIGHT],
        (iopts[_I_R0], iopts[_I_R1]),
        _GAP_ROWS,
        fopts[_F_MIN_EXTENT],
    )
    if best < 0:
        out[OUT_STATUS] = NO_HORIZON
        return out, floats, none
    if band.size < 3:
        out[OUT_STATUS] = FEW_ROWS
        return out, floats, none
    tx, ty = fk.unit_forward(px[band[-1]] - px[band[0]], py[band[-1]] - py[band[0]])
    c, bb, dd = fk.solve(frame_sums(px, py, wts, band, (px[best], py[best], tx, ty)))
    if not math.isfinite(c):
        out[OUT_STATUS] = DEGENERATE
        return out, floats, none
    circle = (px[best], py[best], tx, ty, c, bb, dd)
    h = fopts[_F_H]
    # Re-centre on P_r, full window, all runs consistent with the circle (one pass).
    ok, circle = fk.recentre(circle, h)
    if not ok:
        out[OUT_STATUS] = NO_REACH
        return out, floats, none
    inl, a_in, sq_res, sums = window_inliers(
        px,
        py,
        wts,
        (circle[0], circle[1], circle[2], circle[3]),
        (circle[4], circle[5], circle[6]),
        fopts[_F_PASS_TOL],
        fopts[_F_WINDOW],
    )
    if inl.size < 6:
        out[OUT_STATUS] = FEW_POINTS
        return out, floats, none
    c, bb, dd = fk.solve(sums)
    if not math.isfinite(c):
        out[OUT_STATUS] = DEGENERATE
        return out, floats, none
    circle = (circle[0], circle[1], circle[2], circle[3], c, bb, dd)
    ok, final = fk.recentre(circle, h)
    if not ok:
        out[OUT_STATUS] = NO_REACH
        return out, floats, none
    if not fopts[_F_Y0] <= final[1] <= fopts[_F_Y1]:
        out[OUT_STATUS] = OUTSIDE_IMAGE
        return out, floats, none
    if max(a_in[0], -a_in[-1]) > fopts[_F_MAX_GAP]:
        out[OUT_STATUS] = GAP
        return out, floats, none
    z = -final[1]
    theta_r = -math.atan2(final[3], final[2])
    curv = fk.curvature(circle)  # fitted in the frame of the previous centre
    if iopts[_I_METHOD] == 1:
        ok, z, theta_r, curv = fk.three_point(px[inl], py[inl], a_in, h, fopts[_F_SPACING])
        if not ok:
            out[OUT_STATUS] = THREE_POINT
            return out, floats, none
    if iopts[_I_WINDOW] != 0 and (abs(z) > fopts[_F_VIEW_Z] or abs(theta_r) > fopts[_F_VIEW_THETA]):
        out[OUT_STATUS], out[OUT_D0], out[OUT_D1] = OUTSIDE_WINDOW, z, theta_r
        return out, floats, none
    window, tolerance = fopts[_F_WINDOW], fopts[_F_TOLERANCE]
    rms = math.sqrt(sq_res / inl.size)
    support = a_in[-1] - a_in[0]
    confidence = (
        min(1.0, support / (2.0 * window))
        * min(1.0, (separation - fopts[_F_MIN_SEPARATION]) / 4.0 + 0.25)
        * math.exp(-((rms / tolerance) ** 2))
    )
    if la_s.size:
        fk.lookahead(final, px, py, wts, la_s, window, tolerance, la_out)
    out[OUT_Z], out[OUT_THETA], out[OUT_CURVATURE] = z, theta_r, curv
    out[OUT_CONFIDENCE] = min(max(confidence, 0.0), 1.0)
    out[OUT_STATUS] = VISIBLE
    return out, floats, inl


@compiled_ieee
def frame_rgb(image, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out):
    """:func:`_frame` of an RGB (H, W, 3) uint8 image."""
    return _frame(blurred_gray(image), rows, cols, packed, inv_u, iopts, fopts, la_s, la_out)


@compiled_ieee
def frame_gray(image, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out):
    """:func:`_frame` of a grey (H, W) uint8 image."""
    return _frame(blurred(image), rows, cols, packed, inv_u, iopts, fopts, la_s, la_out)


@compiled_ieee
def frame_blurred(g, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out):
    """:func:`_frame` of an already blurred grey (H, W) uint8 image."""
    return _frame(g, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out)


@compiled_ieee
def batch_frame(
    images, i, kind, rows, cols, packed, inv_u, iopts, fopts, la_s, out, la_out, pts, npts
):
    """Frame ``i`` of a batch into row i of the outputs (points: at most pts.shape[1],
    the full count in npts[i])."""
    im = images[i]
    if kind == 0:
        g = blurred_gray(im)
    elif kind == 1:
        g = blurred(im[:, :, 0])
    else:
        g = im[:, :, 0].copy()
    row, floats, inl = _frame(g, rows, cols, packed, inv_u, iopts, fopts, la_s, la_out[i])
    out[i] = row
    npts[i] = inl.size
    for j in range(min(inl.size, pts.shape[1])):
        pts[i, j, 0] = floats[inl[j], 1]
        pts[i, j, 1] = floats[inl[j], 2]


@compiled_ieee
def batch_frames(
    images, kind, rows, cols, packed, inv_u, iopts, fopts, la_s, out, la_out, pts, npts
):
    """Frames ``images`` (N, H, W, C) uint8 into row i of the outputs: ``out`` (N, N_OUT),
    look-ahead ``la_out`` (N, K), points ``pts`` (N, P, 2) [m] (at most P kept) and
    their counts ``npts`` (N,). ``kind`` 0: RGB, 1: grey, 2: grey already blurred
    (C = 1); (``rows``, ``cols``, ``packed``, ``inv_u``) the per-camera tables and
    (``iopts``, ``fopts``) the options (:func:`pack_options`)."""
    for i in range(images.shape[0]):
        batch_frame(
            images, i, kind, rows, cols, packed, inv_u, iopts, fopts, la_s, out, la_out, pts, npts
        )
