"""Curvature estimators on the tape's ground centres (steps 3-5 of ``features``).

The path's circle fit re-centred on P_r (:func:`recentre`) over a window symmetric in
arc length (:func:`symmetric_window`), the paper's three-point estimate
(:func:`three_point`) and the look-ahead curvature by sliding the fit along the visible
path (:func:`lookahead_curvature`).
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.vision.circle import Circle, advance, fit_circle, reframe, unit_forward
from vpf_gym.vision.path_features import NAN

__all__ = ["lookahead_curvature", "recentre", "symmetric_window", "three_point"]


def recentre(circle: Circle, h: float) -> Circle | None:
    """The fit re-expressed in a frame at its crossing with the horizon line x = h [m]."""
    a0 = (h - circle.ox) / circle.tx if abs(circle.tx) > 1e-3 else 0.0
    a = circle.cross_x(h, a0)
    if not math.isfinite(a):
        return None
    x, y, tx, ty = circle.point_and_tangent(a)
    if not math.isfinite(x + y + tx + ty):
        return None
    tx, ty = unit_forward(tx, ty)
    return reframe(circle, x, y, tx, ty)


def symmetric_window(a: np.ndarray, half: float) -> tuple[float, float]:
    """Fit window [lo, hi] of arc [m] about P_r (a = 0).

    Symmetric (+-half) where the path is seen that far on both sides, which keeps a
    linearly varying curvature unbiased at P_r; where one side is shorter, the other
    is lengthened to keep a total of 2 * half, trading a little bias for much less
    noise (a short arc hardly constrains the curvature).
    """
    if a.size == 0:
        return 0.0, 0.0
    below, above = max(0.0, -float(a.min())), max(0.0, float(a.max()))
    if below >= half and above >= half:
        return -half, half
    if below < above:
        return -below, min(above, 2.0 * half - below)
    return -min(below, 2.0 * half - above), above


def three_point(
    px: np.ndarray, py: np.ndarray, a: np.ndarray, h: float, spacing: float
) -> tuple[float, float, float] | None:
    """The paper's (Z, theta_r, curvature) from the raw centre polyline (Fig 3).

    ``px``, ``py`` [m] are the centres ordered along the path, ``a`` [m] their local
    abscissae in the fitted frame (the crossing nearest to a = 0 is P_r), ``h`` [m]
    the horizon's distance and ``spacing`` [m] the arc to the two outer points.
    """
    if px.size < 3:
        return None
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    dx = px - h
    sign = dx[:-1] * dx[1:]
    cross = (sign <= 0).nonzero()[0]
    if cross.size == 0:
        return None
    i = cross[np.argmin(np.abs(a[cross]))]
    f = dx[i] / (dx[i] - dx[i + 1]) if dx[i] != dx[i + 1] else 0.0
    sr = s[i] + f * (s[i + 1] - s[i])
    s_lo, s_hi = max(sr - spacing, s[0]), min(sr + spacing, s[-1])
    if sr - s_lo < 0.3 * spacing or s_hi - sr < 0.3 * spacing:
        return None
    xs = np.interp([s_lo, sr, s_hi], s, px)
    ys = np.interp([s_lo, sr, s_hi], s, py)
    ux, uy = xs[1] - xs[0], ys[1] - ys[0]
    vx, vy = xs[2] - xs[1], ys[2] - ys[1]
    cx, cy = xs[2] - xs[0], ys[2] - ys[0]
    den = math.hypot(ux, uy) * math.hypot(vx, vy) * math.hypot(cx, cy)
    if den <= 0:
        return None
    tx, ty = unit_forward(cx, cy)
    return -float(ys[1]), -math.atan2(ty, tx), 2.0 * (ux * vy - uy * vx) / den


def lookahead_curvature(
    start: Circle,
    z: np.ndarray,
    wts: np.ndarray,
    la_s: np.ndarray,
    window: float,
    tolerance: float,
) -> np.ndarray:
    """Curvature at arc lengths la_s ahead of P_r by sliding the circle fit.

    ``z`` are the centres x + iy [m] with fit weights ``wts``; each window spans
    +-``window`` [m] of arc and takes the centres within 1.5 ``tolerance`` [m].
    """
    out = np.full(la_s.size, NAN)
    circle: Circle | None = start
    prev = 0.0
    half = window
    for k, sk in enumerate(la_s.tolist()):
        circle = advance(circle, sk - prev)
        prev = sk
        if circle is None:
            break
        a, b, r2 = circle.local(z)
        sel = (circle.residual(a, b, r2) < 1.5 * tolerance) & (np.abs(a) <= half)
        idx = sel.nonzero()[0]
        # Need points on both sides of the sample, else the path ended in the image.
        if idx.size < 6 or a[idx].max() < 0.3 * half or a[idx].min() > -0.3 * half:
            break
        c, bb, d = fit_circle(a[idx], b[idx], r2[idx], wts[idx])
        if not math.isfinite(c):
            break
        circle.c, circle.B, circle.D = c, bb, d
        x, y, tx, ty = circle.point_and_tangent(0.0)
        circle = reframe(circle, x, y, *unit_forward(tx, ty))
        out[k] = circle.curvature
    return out
