"""Compiled steps 3-5 of ``features``: the circle model, its re-centring, the paper's
three-point estimate and the look-ahead, as numba loops on plain floats.

These are :mod:`~vpf_gym.vision.circle` and :mod:`~vpf_gym.vision.curvature` written for
numba, so that the whole per-frame pipeline (:mod:`~vpf_gym.vision.pipeline`) is one
compiled call: the Python versions cost ~1 us per call of their many tiny steps, more
than their arithmetic. A circle is the tuple (ox, oy, tx, ty, c, B, D) of
:class:`~vpf_gym.vision.circle.Circle` (local frame origin [m], unit tangent, conic
c (a^2 + b^2) + B a - 2 b + D = 0). Every expression keeps the Python version's operands
and their order, so the results are the same to the last bit; :func:`hypot` is
CPython's ``math.hypot`` (numba's is the C library's, which rounds differently in about
one call in 200, enough to change the last bits of a quarter of the frames).

The pipeline is compiled with NumPy's error model (a division by zero gives inf or NaN,
never an exception, so that one frame cannot abort a batch); the only unguarded division
of the Python version, the tangent slope in :func:`point_and_tangent`, then gives a
non-finite point, which every caller already reports as "not reaching the horizon".
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.compiled import compiled_ieee
from vpf_gym.vision.circle import add_normal_sums, local_ab

__all__ = [
    "advance",
    "cross_x",
    "curvature",
    "hypot",
    "lookahead",
    "point_and_tangent",
    "recentre",
    "reframe",
    "solve",
    "three_point",
    "unit_forward",
]

NAN = math.nan


@compiled_ieee
def _mul(x: float, y: float):
    """x * y as an exact sum hi + lo (Dekker's product with Veltkamp's split)."""
    t = x * 134217729.0  # 2^27 + 1
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@compiled_ieee
def hypot(x: float, y: float) -> float:
    """sqrt(x^2 + y^2) as CPython (3.10 on) computes ``math.hypot``, to the last bit
    (its ``vector_norm``: lossless scaling, compensated sums, one differential
    correction); checked against ``math.hypot`` in ``tests/test_vision_batch.py``."""
    ax, ay = abs(x), abs(y)
    if math.isinf(ax) or math.isinf(ay):
        return math.inf
    if math.isnan(ax) or math.isnan(ay):
        return NAN
    big = max(ax, ay)
    if big == 0.0:
        return big
    e = math.frexp(big)[1]
    if e < -1023:
        return math.hypot(x, y)  # subnormal scale: no ground geometry comes here
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (ax * scale, ay * scale):
        hi, lo = _mul(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _mul(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@compiled_ieee
def unit_forward(vx: float, vy: float):
    """Unit vector along (vx, vy), flipped to point away from the robot (x >= 0)."""
    norm = hypot(vx, vy)
    if norm == 0:
        return 1.0, 0.0
    if vx < 0:
        norm = -norm
    return vx / norm, vy / norm


@compiled_ieee
def solve(sums: np.ndarray):
    """(c, B, D) of the normal equations ``sums`` (``circle.circle_sums``) by Cramer's
    rule, NaN when singular (``circle.solve_circle``)."""
    p, q, u, v, y, z, r0, r1, r2 = (
        sums[0],
        sums[1],
        sums[2],
        sums[3],
        sums[4],
        sums[5],
        sums[6],
        sums[7],
        sums[8],
    )
    det = p * (v * z - y * y) - q * (q * z - y * u) + u * (q * y - v * u)
    if not math.isfinite(det) or abs(det) < 1e-300:
        return NAN, NAN, NAN
    c = (r0 * (v * z - y * y) - q * (r1 * z - y * r2) + u * (r1 * y - v * r2)) / det
    bb = (p * (r1 * z - y * r2) - r0 * (q * z - y * u) + u * (q * r2 - r1 * u)) / det
    d = (p * (v * r2 - r1 * y) - q * (q * r2 - r1 * u) + r0 * (q * y - v * u)) / det
    return c, bb, d


@compiled_ieee
def curvature(k) -> float:
    """Signed curvature [1/m] of the circle ``k`` (NaN when degenerate)."""
    bb, c, dd = k[5], k[4], k[6]
    disc = bb * bb + 4.0 - 4.0 * c * dd
    return 2.0 * c / math.sqrt(disc) if disc > 0 else NAN


@compiled_ieee
def _b_at(k, a: float) -> float:
    c = k[4]
    q = c * a * a + k[5] * a + k[6]
    disc = 1.0 - c * q
    if disc < 0:
        return NAN
    return q / (1.0 + math.sqrt(disc))


@compiled_ieee
def point_and_tangent(k, a: float):
    """Ground point (x, y) [m] and unit tangent (towards +a) at local abscissa a."""
    b = _b_at(k, a)
    c = k[4]
    m = (2.0 * c * a + k[5]) / (2.0 - 2.0 * c * b)
    norm = hypot(1.0, m)
    tx, ty = k[2], k[3]
    return (
        k[0] + a * tx - b * ty,
        k[1] + a * ty + b * tx,
        (tx - m * ty) / norm,
        (ty + m * tx) / norm,
    )


@compiled_ieee
def cross_x(k, x: float, a0: float) -> float:
    """Local abscissa a where the curve crosses the ground line x = const (Newton)."""
    a = a0
    ox, _, tx, ty, c, bb, dd = k
    for _ in range(8):
        q = c * a * a + bb * a + dd
        disc = 1.0 - c * q
        if disc < 0:
            return NAN
        b = q / (1.0 + math.sqrt(disc))
        if not math.isfinite(b):
            return NAN
        m = (2.0 * c * a + bb) / (2.0 - 2.0 * c * b)
        f = ox + a * tx - b * ty - x
        df = tx - m * ty
        if abs(df) < 1e-9:
            return NAN
        step = f / df
        a -= step
        if abs(step) < 1e-10:
            break
    return a


@compiled_ieee
def reframe(k, ox: float, oy: float, tx: float, ty: float):
    """The same conic in a new frame (origin (ox, oy), unit tangent (tx, ty))."""
    nx, ny = -ty, tx
    otx, oty = k[2], k[3]
    dx, dy = ox - k[0], oy - k[1]
    a0, b0 = dx * otx + dy * oty, dy * otx - dx * oty
    ta, tb = tx * otx + ty * oty, ty * otx - tx * oty
    na, nb = nx * otx + ny * oty, ny * otx - nx * oty
    c, bb, dd = k[4], k[5], k[6]
    coef_a = 2 * c * (a0 * ta + b0 * tb) + bb * ta - 2 * tb
    coef_b = 2 * c * (a0 * na + b0 * nb) + bb * na - 2 * nb
    const = c * (a0 * a0 + b0 * b0) + bb * a0 - 2 * b0 + dd
    scale = -2.0 / coef_b if abs(coef_b) > 1e-12 else 1.0
    return (ox, oy, tx, ty, c * scale, coef_a * scale, const * scale)


@compiled_ieee
def recentre(k, h: float):
    """(ok, the circle re-expressed in a frame at its crossing with x = h [m])."""
    a0 = (h - k[0]) / k[2] if abs(k[2]) > 1e-3 else 0.0
    a = cross_x(k, h, a0)
    if not math.isfinite(a):
        return False, k
    x, y, tx, ty = point_and_tangent(k, a)
    if not math.isfinite(x + y + tx + ty):
        return False, k
    tx, ty = unit_forward(tx, ty)
    return True, reframe(k, x, y, tx, ty)


@compiled_ieee
def advance(k, ds: float):
    """(ok, the frame moved ``ds`` [m] of arc along the fitted curve)."""
    kk = curvature(k)
    if not math.isfinite(kk):
        return False, k
    a = ds if abs(kk * ds) < 1e-6 else math.sin(kk * ds) / kk
    x, y, tx, ty = point_and_tangent(k, a)
    if not math.isfinite(x + y + tx + ty):
        return False, k
    return True, reframe(k, x, y, tx, ty)


@compiled_ieee
def three_point(px: np.ndarray, py: np.ndarray, a: np.ndarray, h: float, spacing: float):
    """(ok, Z, theta_r, curvature): the paper's estimate from the centre polyline (Fig 3)
    (``curvature.three_point``; np.interp's arithmetic written out)."""
    n = px.size
    if n < 3:
        return False, NAN, NAN, NAN
    s = np.empty(n)
    s[0] = 0.0
    for i in range(n - 1):
        s[i + 1] = s[i] + np.hypot(px[i + 1] - px[i], py[i + 1] - py[i])
    best, best_abs = -1, np.inf
    for i in range(n - 1):
        if (px[i] - h) * (px[i + 1] - h) <= 0 and abs(a[i]) < best_abs:
            best, best_abs = i, abs(a[i])
    if best < 0:
        return False, NAN, NAN, NAN
    i = best
    d0, d1 = px[i] - h, px[i + 1] - h
    f = d0 / (d0 - d1) if d0 != d1 else 0.0
    sr = s[i] + f * (s[i + 1] - s[i])
    s_lo, s_hi = max(sr - spacing, s[0]), min(sr + spacing, s[-1])
    if sr - s_lo < 0.3 * spacing or s_hi - sr < 0.3 * spacing:
        return False, NAN, NAN, NAN
    q = np.array([s_lo, sr, s_hi])
    xs = np.interp(q, s, px)
    ys = np.interp(q, s, py)
    ux, uy = xs[1] - xs[0], ys[1] - ys[0]
    vx, vy = xs[2] - xs[1], ys[2] - ys[1]
    cx, cy = xs[2] - xs[0], ys[2] - ys[0]
    den = hypot(ux, uy) * hypot(vx, vy) * hypot(cx, cy)
    if den <= 0:
        return False, NAN, NAN, NAN
    tx, ty = unit_forward(cx, cy)
    return True, -ys[1], -math.atan2(ty, tx), 2.0 * (ux * vy - uy * vx) / den


@compiled_ieee
def lookahead(
    start,
    px: np.ndarray,
    py: np.ndarray,
    wts: np.ndarray,
    la_s: np.ndarray,
    window: float,
    tolerance: float,
    out: np.ndarray,
) -> None:
    """Curvature at arc lengths ``la_s`` [m] ahead of P_r into ``out`` (NaN-filled
    first) by sliding the circle fit (``curvature.lookahead_curvature``)."""
    out[:] = NAN
    k = start
    prev = 0.0
    half = window
    n = px.size
    a = np.empty(n)
    b = np.empty(n)
    sel = np.empty(n, np.bool_)
    for j in range(la_s.size):
        sk = la_s[j]
        ok, k = advance(k, sk - prev)
        prev = sk
        if not ok:
            break
        c, bb, dd = k[4], k[5], k[6]
        frame = (k[0], k[1], k[2], k[3])
        count = 0
        a_max, a_min = -np.inf, np.inf
        for i in range(n):
            ai, bi = local_ab(px[i], py[i], frame)
            a[i], b[i] = ai, bi
            r2 = ai * ai + bi * bi
            res = np.abs(c * r2 + bb * ai - 2.0 * bi + dd) * 0.5
            sel[i] = res < 1.5 * tolerance and abs(ai) <= half
            if sel[i]:
                count += 1
                a_max, a_min = max(a_max, ai), min(a_min, ai)
        # Need points on both sides of the sample, else the path ended in the image.
        if count < 6 or a_max < 0.3 * half or a_min > -0.3 * half:
            break
        acc = np.zeros(9)
        for i in range(n):
            if sel[i]:
                add_normal_sums(a[i], b[i], a[i] * a[i] + b[i] * b[i], wts[i], acc)
        c, bb, dd = solve(acc)
        if not math.isfinite(c):
            break
        k = (k[0], k[1], k[2], k[3], c, bb, dd)
        x, y, tx, ty = point_and_tangent(k, 0.0)
        tx, ty = unit_forward(tx, ty)
        k = reframe(k, x, y, tx, ty)
        out[j] = curvature(k)
