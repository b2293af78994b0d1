"""The path's local model on the ground: a circle (or line) in a frame tangent to it.

:class:`Circle` is the conic c (a^2 + b^2) + B a - 2 b + D = 0 in a local frame
(origin and unit tangent in {R}), which degrades gracefully to a straight line (c = 0)
and is linear in its unknowns; :func:`fit_circle` is its weighted algebraic
least-squares fit, :func:`reframe` and :func:`advance` move its frame along the curve.
The fit's loops over the points are compiled (:func:`circle_sums`, :func:`frame_sums`,
:func:`window_inliers`).
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.compiled import compiled
from vpf_gym.vision.path_features import NAN

__all__ = [
    "Circle",
    "add_normal_sums",
    "advance",
    "circle_sums",
    "fit_circle",
    "frame_sums",
    "local_ab",
    "reframe",
    "solve_circle",
    "unit_forward",
    "window_inliers",
]


class Circle:
    """A circle (or line) in a local frame: c (a^2 + b^2) + B a - 2 b + D = 0.

    The local frame has its origin (ox, oy) [m] and unit tangent (tx, ty) in {R}; a is
    along the tangent, b along the normal n = (-ty, tx) (left). The curvature, signed
    positive when the curve bends towards +n travelling towards +a, is
    2c / sqrt(B^2 + 4 - 4cD); c = B = D = 0 is the a axis itself. Plain floats: the
    scalar work here is cheaper without NumPy scalars.
    """

    __slots__ = ("B", "D", "c", "ox", "oy", "tx", "ty")

    def __init__(
        self,
        ox: float,
        oy: float,
        tx: float,
        ty: float,
        c: float = 0.0,
        B: float = 0.0,
        D: float = 0.0,
    ) -> None:
        self.ox, self.oy, self.tx, self.ty = ox, oy, tx, ty
        self.c, self.B, self.D = c, B, D

    @property
    def curvature(self) -> float:
        disc = self.B * self.B + 4.0 - 4.0 * self.c * self.D
        return 2.0 * self.c / math.sqrt(disc) if disc > 0 else NAN

    def local(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local (a, b, a^2 + b^2) of ground points z = x + iy [m].

        The rotation (z - o) * conj(t) written out in real arithmetic, as ``local_ab``
        computes it: NumPy's complex product loops fuse multiply-adds where the CPU
        has them, which would make the last bits depend on the machine.
        """
        dx, dy = z.real - self.ox, z.imag - self.oy
        tx, nty = self.tx, -self.ty
        a, b = dx * tx - dy * nty, dx * nty + dy * tx
        return a, b, a * a + b * b

    def residual(self, a: np.ndarray, b: np.ndarray, r2: np.ndarray) -> np.ndarray:
        """Approximate distance [m] to the curve: |algebraic error| / 2.

        The exact first-order distance divides by the gradient norm, which is 2 at the
        origin of a frame tangent to the curve and within a few per cent of it over the
        fit window (|slope| < 0.25); the cheaper form is enough for inlier tests.
        """
        f = self.c * r2 + self.B * a - 2.0 * b + self.D
        return np.abs(f) * 0.5

    def b_at(self, a: float) -> float:
        """b on the branch through the origin's neighbourhood (NaN when out of reach)."""
        q = self.c * a * a + self.B * a + self.D
        disc = 1.0 - self.c * q
        if disc < 0:
            return NAN
        return q / (1.0 + math.sqrt(disc))

    def point_and_tangent(self, a: float) -> tuple[float, float, float, float]:
        """Ground point (x, y) [m] and unit tangent (towards +a) at local abscissa a."""
        b = self.b_at(a)
        m = (2.0 * self.c * a + self.B) / (2.0 - 2.0 * self.c * b)
        norm = math.hypot(1.0, m)
        tx, ty = self.tx, self.ty
        return (
            self.ox + a * tx - b * ty,
            self.oy + a * ty + b * tx,
            (tx - m * ty) / norm,
            (ty + m * tx) / norm,
        )

    def cross_x(self, x: float, a0: float = 0.0) -> float:
        """Local abscissa a where the curve crosses the ground line x = const (Newton)."""
        a = a0
        c, bb, dd, tx, ty, ox = self.c, self.B, self.D, self.tx, self.ty, self.ox
        sqrt = math.sqrt
        for _ in range(8):
            q = c * a * a + bb * a + dd  # b_at(a), inlined: this loop is on the hot path
            disc = 1.0 - c * q
            if disc < 0:
                return NAN
            b = q / (1.0 + sqrt(disc))
            if b != b or b in (math.inf, -math.inf):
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


def fit_circle(
    a: np.ndarray, b: np.ndarray, r2: np.ndarray, w: np.ndarray
) -> tuple[float, float, float]:
    """Weighted LSQ of c (a^2 + b^2) + B a + D = 2 b, unknowns (c, B, D)."""
    return solve_circle(circle_sums(a, b, r2, w))


def solve_circle(sums: np.ndarray) -> tuple[float, float, float]:
    """(c, B, D) from the normal equations of :func:`circle_sums` (NaN when
    singular): a 3x3 solve by Cramer's rule in plain floats (np.linalg.solve costs ~10x
    more here)."""
    p, q, u, v, y, z, r0, r1, r2 = sums.tolist()
    det = p * (v * z - y * y) - q * (q * z - y * u) + u * (q * y - v * u)
    if not math.isfinite(det) or abs(det) < 1e-300:
        return NAN, NAN, NAN
    c = (r0 * (v * z - y * y) - q * (r1 * z - y * r2) + u * (r1 * y - v * r2)) / det
    bb = (p * (r1 * z - y * r2) - r0 * (q * z - y * u) + u * (q * r2 - r1 * u)) / det
    d = (p * (v * r2 - r1 * y) - q * (q * r2 - r1 * u) + r0 * (q * y - v * u)) / det
    return c, bb, d


def advance(circle: Circle | None, ds: float) -> Circle | None:
    """Move the frame ``ds`` [m] of arc along the fitted curve (tangent kept forward)."""
    if circle is None:
        return None
    k = circle.curvature
    if not math.isfinite(k):
        return None
    a = ds if abs(k * ds) < 1e-6 else math.sin(k * ds) / k
    x, y, tx, ty = circle.point_and_tangent(a)
    if not math.isfinite(x + y + tx + ty):
        return None
    return reframe(circle, x, y, tx, ty)


def reframe(circle: Circle, ox: float, oy: float, tx: float, ty: float) -> Circle:
    """Express the same conic in a new frame (origin (ox, oy), unit tangent (tx, ty)).

    Substituting the old local coordinates a = a0 + ta a' + na b', b = b0 + tb a' + nb b'
    (a rotation, so a^2 + b^2 keeps its form) and rescaling so that the coefficient of
    b' is -2 again.
    """
    nx, ny = -ty, tx
    otx, oty = circle.tx, circle.ty
    dx, dy = ox - circle.ox, oy - circle.oy
    a0, b0 = dx * otx + dy * oty, dy * otx - dx * oty
    ta, tb = tx * otx + ty * oty, ty * otx - tx * oty
    na, nb = nx * otx + ny * oty, ny * otx - nx * oty
    c, bb, dd = circle.c, circle.B, circle.D
    coef_a = 2 * c * (a0 * ta + b0 * tb) + bb * ta - 2 * tb
    coef_b = 2 * c * (a0 * na + b0 * nb) + bb * na - 2 * nb
    const = c * (a0 * a0 + b0 * b0) + bb * a0 - 2 * b0 + dd
    scale = -2.0 / coef_b if abs(coef_b) > 1e-12 else 1.0
    return Circle(ox, oy, tx, ty, c * scale, coef_a * scale, const * scale)


def unit_forward(vx: float, vy: float) -> tuple[float, float]:
    """Unit vector along (vx, vy), flipped to point away from the robot (x >= 0)."""
    norm = math.hypot(vx, vy)
    if norm == 0:
        return 1.0, 0.0
    if vx < 0:
        norm = -norm
    return vx / norm, vy / norm


@compiled
def add_normal_sums(a: float, b: float, r2: float, w: float, acc: np.ndarray) -> None:
    """Add one point to the weighted normal equations of c r2 + B a + D = 2 b."""
    wr, wa = w * r2, w * a
    acc[0] += wr * r2
    acc[1] += wr * a
    acc[2] += wr
    acc[3] += wa * a
    acc[4] += wa
    acc[5] += w
    acc[6] += wr * 2.0 * b
    acc[7] += wa * 2.0 * b
    acc[8] += w * 2.0 * b


@compiled
def circle_sums(a: np.ndarray, b: np.ndarray, r2: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Normal equations of the weighted fit c r2 + B a + D = 2 b (X rows r2, a, 1):
    the entries [rr, ra, r1, aa, a1, 11] of X W X^T, then [r, a, 1] of X W (2 b)."""
    acc = np.zeros(9)
    for i in range(a.size):
        add_normal_sums(a[i], b[i], r2[i], w[i], acc)
    return acc


@compiled
def local_ab(x: float, y: float, frame: tuple[float, float, float, float]):
    """(a, b) of the ground point (x, y) in the frame (ox, oy, tx, ty), with the
    arithmetic of the complex product (z - o) * conj(t) of ``Circle.local``."""
    ox, oy, tx, ty = frame
    dx, dy = x - ox, y - oy
    return dx * tx - dy * (-ty), dx * (-ty) + dy * tx


@compiled
def frame_sums(
    px: np.ndarray,
    py: np.ndarray,
    w: np.ndarray,
    idx: np.ndarray,
    frame: tuple[float, float, float, float],
) -> np.ndarray:
    """:func:`circle_sums` of the points ``idx`` in the local frame (ox, oy, tx, ty)."""
    acc = np.zeros(9)
    for j in idx:
        a, b = local_ab(px[j], py[j], frame)
        add_normal_sums(a, b, a * a + b * b, w[j], acc)
    return acc


@compiled
def window_inliers(
    px: np.ndarray,
    py: np.ndarray,
    w: np.ndarray,
    frame: tuple[float, float, float, float],
    conic: tuple[float, float, float],
    tol: float,
    half: float,
):
    """The points near the curve within a window of arc symmetric about the frame's
    origin (``vpf_gym.vision.curvature.symmetric_window``), for the next fit.

    ``frame`` (ox, oy, tx, ty) and ``conic`` (c, B, D) are a ``Circle``'s; a point is
    near when its residual |c r2 + B a - 2 b + D| / 2 < ``tol`` [m]. Returns the inliers'
    indices ordered by their abscissa a [m], those abscissae, the sum of their squared
    residuals [m^2] and their normal equations (:func:`circle_sums`) in the frame.
    """
    c, bb, dd = conic
    n = px.size
    a = np.empty(n)
    b = np.empty(n)
    res = np.empty(n)
    near = np.zeros(n, np.bool_)
    a_min, a_max = np.inf, -np.inf
    for i in range(n):
        ai, bi = local_ab(px[i], py[i], frame)
        a[i], b[i] = ai, bi
        res[i] = abs(c * (ai * ai + bi * bi) + bb * ai - 2.0 * bi + dd) * 0.5
        if res[i] < tol:
            near[i] = True
            a_min, a_max = min(a_min, ai), max(a_max, ai)
    lo = hi = 0.0
    if a_max >= a_min:  # some point is near
        below, above = max(0.0, -a_min), max(0.0, a_max)
        if below >= half and above >= half:
            lo, hi = -half, half
        elif below < above:
            lo, hi = -below, min(above, 2.0 * half - below)
        else:
            lo, hi = -min(below, 2.0 * half - above), above
    idx = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if near[i] and lo <= a[i] <= hi:
            idx[k] = i
            k += 1
    idx = idx[:k]
    idx = idx[np.argsort(a[idx])]
    acc = np.zeros(9)
    sq = 0.0
    for j in idx:
        add_normal_sums(a[j], b[j], a[j] * a[j] + b[j] * b[j], w[j], acc)
        sq += res[j] * res[j]
    return idx, a[idx], sq, acc
