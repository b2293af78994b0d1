"""The :class:`Path`: a planar curve parametrised by arc length, and its Frenet geometry.

Sign conventions (used by the env's ground truth, the vision module and the agents):

* World frame {W}: x, y in metres, angles counter-clockwise from x_W, in radians.
* ``heading(s)`` is the angle psi of the unit tangent T(s); ``curvature(s) = dpsi/ds``
  [1/m] is positive where the path turns left (counter-clockwise).
* ``project(p)`` returns the arc length of the nearest path point and the signed offset
  of ``p`` from the path along the normal N (T rotated by +pi/2): positive on the left.
* In the robot frame {R} (x forward, y left) the paper's errors are
  ``Z = -y`` of the point P_r where the path crosses the horizon line (Z > 0 on the
  right, eq 4) and ``theta_r = theta_robot - psi(s_r)`` (eq 6: T seen from {R} is
  (cos theta_r, -sin theta_r)); the env finds P_r with :meth:`Path.line_crossings`.

A :class:`Path` stores dense, uniformly spaced samples (default every 2 mm) and
interpolates linearly between them, which is exact to well below a millimetre for the
curvatures a camera-guided robot can follow.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from vpf_gym.compiled import all_finite, compiled_ieee

DEFAULT_SPACING = 0.002  # [m] arc length between stored samples
BLOCK = 32  # samples per block of the coarse pre-filter of line_crossings


@functools.lru_cache(maxsize=16)
def _grid(length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` arc lengths from 0 to ``length`` [m] and their steps, read-only: shared by
    the paths of one length (a random path per reset)."""
    s = np.linspace(0.0, length, n)
    ds = np.diff(s)
    s.setflags(write=False)
    ds.setflags(write=False)
    return s, ds


@compiled_ieee
def _integrate_curvature(
    kappa: np.ndarray, ds: np.ndarray, heading: float, x0: float, y0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Heading psi [rad] (N,) and positions [m] (N, 2) of the curvature samples ``kappa``
    [1/m] (N,) spaced ``ds`` [m] (N - 1,), from ``heading`` [rad] at (``x0``, ``y0``) [m].

    The trapezoidal integral of the curvature, then of the unit tangent at each
    segment's midpoint heading (second-order accurate positions). One compiled pass (a
    random path is built at every reset): the same sums in the same order as
    ``heading + cumsum(0.5 (k[1:] + k[:-1]) ds)`` and ``start + cumsum(cos(mid) ds)``
    in NumPy, so the same floats.
    """
    n = kappa.shape[0]
    psi = np.empty(n)
    xy = np.empty((n, 2))
    turned, x, y = 0.0, 0.0, 0.0  # psi - heading, position - start, summed
    psi[0] = heading + turned
    xy[0, 0], xy[0, 1] = x0 + x, y0 + y
    for i in range(1, n):
        turned += 0.5 * (kappa[i] + kappa[i - 1]) * ds[i - 1]
        psi[i] = heading + turned
        mid = 0.5 * (psi[i] + psi[i - 1])
        x += math.cos(mid) * ds[i - 1]
        y += math.sin(mid) * ds[i - 1]
        xy[i, 0], xy[i, 1] = x0 + x, y0 + y
    return psi, xy


@compiled_ieee
def _increasing(values: np.ndarray) -> bool:
    """Whether ``values`` (N,) strictly increase (False at a NaN)."""
    for i in range(values.shape[0] - 1):
        if not values[i + 1] > values[i]:
            return False
    return True


@compiled_ieee
def _interp_ascending(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> tuple[np.ndarray, float]:
    """``np.interp(x, xp, fp)`` for ascending ``x`` (N,) and strictly increasing knots
    ``xp`` (K,), bit for bit (NumPy's ``arr_interp``: ``fp[j]`` on a knot, else
    ``slope (x - xp[j]) + fp[j]`` with ``slope = (fp[j + 1] - fp[j]) / (xp[j + 1] -
    xp[j])``, the end values outside), and the largest ``|value|``. One pass walking
    the knots (a random path's curvature is interpolated at every reset)."""
    n, k = x.shape[0], xp.shape[0]
    out = np.empty(n)
    peak = 0.0
    j = 0
    for i in range(n):
        v = x[i]
        while j < k - 1 and xp[j + 1] <= v:
            j += 1
        if v < xp[0]:
            value = fp[0]
        elif j == k - 1 or xp[j] == v:
            value = fp[j]
        else:
            slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
            value = slope * (v - xp[j]) + fp[j]
            if math.isnan(value):  # (NumPy's retry from the other knot)
                value = slope * (v - xp[j + 1]) + fp[j + 1]
                if math.isnan(value) and fp[j] == fp[j + 1]:
                    value = fp[j]
        out[i] = value
        peak = max(peak, abs(value))
    return out, peak


@compiled_ieee
def _check_samples(
    s: np.ndarray, xy: np.ndarray, psi: np.ndarray, kappa: np.ndarray
) -> tuple[int, bool, bool]:
    """A :class:`Path`'s samples checked in one compiled pass (one per reset on random
    paths): the index in (s, xy, psi, kappa) of the first array holding a NaN or
    infinite value (-1: none); whether ``s`` [m] (N,) strictly increases; whether its
    steps are uniform, ``np.allclose(steps, steps[0], rtol=1e-9)`` (atol 1e-8 m)."""
    finite = (
        all_finite(s),
        all_finite(xy.reshape(xy.size)),
        all_finite(psi),
        all_finite(kappa),
    )
    for k in range(len(finite)):
        if not finite[k]:
            return k, False, False  # (the Path is refused: the rest is not needed)
    first = s[1] - s[0]
    bound = 1e-8 + 1e-9 * abs(first)
    increasing, uniform = True, True
    for i in range(s.shape[0] - 1):
        step = s[i + 1] - s[i]
        increasing &= step > 0.0
        uniform &= abs(step - first) <= bound
    return -1, increasing, uniform


@dataclass(frozen=True)
class Crossing:
    """Where a path crosses a line: arc length, point and line coordinate."""

    s: float  # [m] arc length of the crossing point
    point: np.ndarray  # [m] (2,) crossing point in {W}
    t: float  # [m] signed position along the line's direction from its origin


@dataclass(frozen=True, eq=False)
class Path:
    """A planar curve sampled uniformly in arc length.

    Build one with :meth:`from_curvature`, :meth:`from_waypoints` or
    :func:`vpf_gym.paths.make_path`. ``line_width`` [m], when set, overrides the task's
    tape width for this path.
    """

    s: np.ndarray  # [m] (N,) arc length of the samples, s[0] = 0
    xy: np.ndarray  # [m] (N, 2) sample positions in {W}
    psi: np.ndarray  # [rad] (N,) tangent heading, unwrapped (continuous)
    kappa: np.ndarray  # [1/m] (N,) curvature
    name: str = "custom"
    line_width: float | None = None  # [m]
    _uniform: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.s)
        if n < 2:
            raise ValueError(f"a Path needs at least 2 samples, got {n}")
        for name, arr, shape in (
            ("xy", self.xy, (n, 2)),
            ("psi", self.psi, (n,)),
            ("kappa", self.kappa, (n,)),
        ):
            if np.shape(arr) != shape:
                raise ValueError(f"Path.{name} must have shape {shape}, got {np.shape(arr)}")
        names = ("s", "xy", "psi", "kappa")
        arrays = [np.ascontiguousarray(getattr(self, name), dtype=np.float64) for name in names]
        infinite, increasing, uniform = _check_samples(*arrays)
        if infinite >= 0:
            raise ValueError(f"Path.{names[infinite]} contains NaN or infinite values")
        for name, arr in zip(names, arrays, strict=True):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not increasing:
            raise ValueError("Path.s must be strictly increasing")
        object.__setattr__(self, "_uniform", uniform)

    @functools.cached_property
    def peak_curvature(self) -> float:
        """[1/m] The largest |curvature| of the samples, ``max(abs(kappa))``."""
        return float(np.max(np.abs(self.kappa)))

    @functools.cached_property
    def _seg(self) -> np.ndarray:
        """[m] (N - 1, 2) the segments between samples, for :meth:`project`: built on
        first use (a random path per reset, most never projected onto)."""
        return np.diff(self.xy, axis=0)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_curvature(
        cls,
        curvature: Callable[[np.ndarray], np.ndarray] | tuple[Sequence[float], Sequence[float]],
        length: float,
        start: Sequence[float] = (0.0, 0.0),
        heading: float = 0.0,
        spacing: float = DEFAULT_SPACING,
        name: str = "custom",
        line_width: float | None = None,
    ) -> Path:
        """Integrate a curvature profile c(s) [1/m] over ``length`` [m].

        ``curvature`` is a vectorised function of s, or knots ``(s_knots, c_knots)``
        interpolated linearly (a continuous curvature gives a unique horizon crossing).
        ``line_width`` [m]: the path's own tape width (None: the task's).
        """
        if not (math.isfinite(length) and length > 0):
            raise ValueError(f"path length must be a positive number of metres, got {length}")
        n = max(2, math.ceil(length / spacing) + 1)
        s, ds = _grid(float(length), n)
        if callable(curvature):
            kappa = np.broadcast_to(np.asarray(curvature(s), dtype=float), s.shape).copy()
        else:
            sk, ck = (np.asarray(a, dtype=float) for a in curvature)
            increasing = sk.ndim == 1 and len(sk) > 0 and _increasing(sk)
            if sk.shape != ck.shape or not increasing:
                raise ValueError(
                    "curvature knots must be two equal-length 1-D sequences "
                    "with strictly increasing s"
                )
            kappa, peak = _interp_ascending(s, sk, ck)  # np.interp(s, sk, ck)
        x0, y0 = (float(v) for v in start)
        psi, xy = _integrate_curvature(kappa, ds, float(heading), x0, y0)
        path = cls(s, xy, psi, kappa, name=name, line_width=line_width)
        if not callable(curvature):
            path.__dict__["peak_curvature"] = peak  # (the cached property, known already)
        return path

    @classmethod
    def from_waypoints(
        cls,
        waypoints: np.ndarray | Sequence[Sequence[float]],
        closed: bool = False,
        spacing: float = DEFAULT_SPACING,
        name: str = "waypoints",
    ) -> Path:
        """A smooth C2 cubic spline through (N, 2) waypoints [m], resampled by arc length.

        ``closed=True`` joins the last waypoint back to the first with a periodic spline.
        """
        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"waypoints must be an (N, 2) array with N >= 2, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints contain NaN or infinite values")
        if closed and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        if closed:
            pts = np.vstack([pts, pts[:1]])
        chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(chord < 1e-9):
            raise ValueError("consecutive waypoints must be distinct")
        u = np.concatenate([[0.0], np.cumsum(chord)])
        spline = CubicSpline(u, pts, bc_type="periodic" if closed else "natural")
        # Arc length of the spline from a fine sampling, then uniform resampling in s.
        uu = np.linspace(0.0, u[-1], max(200, int(20 * u[-1] / spacing)))
        speed = np.linalg.norm(spline(uu, 1), axis=1)
        s_of_u = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(uu))])
        length = s_of_u[-1]
        n = max(2, math.ceil(length / spacing) + 1)
        s = np.linspace(0.0, length, n)
        us = np.interp(s, s_of_u, uu)
        d1, d2 = spline(us, 1), spline(us, 2)
        xy = spline(us)
        psi = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
        return cls(s, xy, psi, kappa, name=name)

    # ------------------------------------------------------------------ queries
    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.s[-1])

    @property
    def spacing(self) -> float:
        """Arc length between stored samples [m]."""
        return float(self.s[1] - self.s[0])

    def position(self, s: float | np.ndarray) -> np.ndarray:
        """Point(s) [m] at arc length ``s`` (clamped to [0, length]); shape (2,) or (M, 2)."""
        if self._uniform and isinstance(s, (float, int)) and math.isfinite(s):
            return self._position_at(min(max(float(s), 0.0), self.length))
        s_arr = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        out = np.stack(
            [np.interp(s_arr, self.s, self.xy[:, 0]), np.interp(s_arr, self.s, self.xy[:, 1])],
            axis=-1,
        )
        return out

    def _position_at(self, s: float) -> np.ndarray:
        """:meth:`position` of one ``s`` in [0, length] [m] on uniform samples: the
        sample interval from the spacing, then ``np.interp``'s arithmetic (bit for bit:
        the sample's value on a sample, else slope (s - s_j) + value_j), without its
        per-call cost (a robot is placed on a new random path at every reset)."""
        grid, xy, last = self.s, self.xy, len(self.s) - 1
        j = min(int(s / self.spacing), last)
        while j < last and grid[j + 1] <= s:  # (the grid's rounding: one step at most)
            j += 1
        while j > 0 and grid[j] > s:
            j -= 1
        s_j = float(grid[j])
        if j == last or s_j == s:
            return np.array([xy[j, 0], xy[j, 1]])
        ds = float(grid[j + 1]) - s_j
        (x0, y0), (x1, y1) = xy[j].tolist(), xy[j + 1].tolist()
        return np.array([(x1 - x0) / ds * (s - s_j) + x0, (y1 - y0) / ds * (s - s_j) + y0])

    def heading(self, s: float | np.ndarray) -> np.ndarray | float:
        """Tangent angle psi [rad] at arc length ``s``."""
        return self._interp(self.psi, s)

    def tangent(self, s: float | np.ndarray) -> np.ndarray:
        """Unit tangent T at arc length ``s``; shape (2,) or (M, 2)."""
        psi = np.asarray(self.heading(s))
        return np.stack([np.cos(psi), np.sin(psi)], axis=-1)

    def curvature(self, s: float | np.ndarray) -> np.ndarray | float:
        """Curvature [1/m] at arc length ``s`` (positive: turning left)."""
        return self._interp(self.kappa, s)

    def _interp(self, values: np.ndarray, s: float | np.ndarray) -> np.ndarray | float:
        """Linear interpolation of per-sample ``values`` at ``s``, clamped to the path.

        A scalar on uniformly spaced samples takes a plain-float path: the env calls
        this every step, and np.interp costs ten times more for one value.
        """
        if self._uniform and isinstance(s, (float, int)):
            x = min(max(float(s), 0.0), self.length) / self.spacing
            i = min(int(x), len(values) - 2)
            return float(values[i] + (x - i) * (values[i + 1] - values[i]))
        return np.interp(np.clip(s, 0.0, self.length), self.s, values)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frenet projection of (M, 2) or (2,) points [m].

        Returns ``(s, offset)``: arc length of the nearest path point and the signed
        distance to it, positive to the left of the tangent.
        """
        pts = np.asarray(points, dtype=float)
        single = pts.ndim == 1
        pts = np.atleast_2d(pts)
        if pts.shape[1] != 2:
            raise ValueError(f"points must have shape (M, 2) or (2,), got {np.shape(points)}")
        a = self.xy[:-1]
        seg = self._seg
        seg_len2 = np.einsum("ij,ij->i", seg, seg)
        rel = pts[:, None, :] - a[None, :, :]
        t = np.clip(np.einsum("mij,ij->mi", rel, seg) / seg_len2, 0.0, 1.0)
        nearest = a[None] + t[..., None] * seg[None]
        d2 = np.sum((pts[:, None, :] - nearest) ** 2, axis=2)
        k = np.argmin(d2, axis=1)
        rows = np.arange(len(pts))
        s = self.s[k] + t[rows, k] * (self.s[k + 1] - self.s[k])
        diff = pts - nearest[rows, k]
        seg_k = seg[k]
        side = np.sign(seg_k[:, 0] * diff[:, 1] - seg_k[:, 1] * diff[:, 0])
        offset = side * np.sqrt(d2[rows, k])
        return (s[0], offset[0]) if single else (s, offset)

    def line_crossings(
        self, origin: np.ndarray, direction: np.ndarray, max_distance: float = math.inf
    ) -> list[Crossing]:
        """Points where the path crosses the line ``origin + t * direction``, in order of s.

        ``direction`` must be a unit vector. With ``max_distance`` [m] only crossings
        with |t| <= max_distance are returned, and only the stretches of the path that
        come that close to ``origin`` are searched (a coarse pre-filter keeps long
        paths cheap).
        """
        normal = np.array([-direction[1], direction[0]])
        lo_hi = (
            self._near(origin, max_distance, normal)
            if math.isfinite(max_distance)
            else [(0, len(self.s))]
        )
        out = []
        for lo, hi in lo_hi:
            xy = self.xy[lo:hi]
            f = (xy - origin) @ normal
            for i in np.nonzero((f[:-1] > 0) != (f[1:] > 0))[0]:
                alpha = f[i] / (f[i] - f[i + 1])
                point = xy[i] + alpha * (xy[i + 1] - xy[i])
                t = float((point - origin) @ direction)
                if abs(t) <= max_distance:
                    k = lo + i
                    out.append(
                        Crossing(float(self.s[k] + alpha * (self.s[k + 1] - self.s[k])), point, t)
                    )
        return out

    def _near(
        self, origin: np.ndarray, radius: float, normal: np.ndarray | None = None
    ) -> list[tuple[int, int]]:
        """Index ranges [lo, hi) of samples that may lie within ``radius`` of ``origin``.

        With the ``normal`` of a line through ``origin`` (uniform samples only), also
        only blocks that may cross that line: each of a block's samples is within 17
        spacings of its centre, so a centre farther from the line has all of them on
        one side (dropping such a block loses no crossing).
        """
        block = BLOCK
        centres = self.xy[block // 2 :: block]
        reach = radius + 0.5 * block * self.spacing
        near = np.nonzero(np.sum((centres - origin) ** 2, axis=1) <= reach * reach)[0]
        if normal is not None and self._uniform and len(near):
            bound = (block // 2 + 1) * self.spacing * (1.0 + 1e-9) + 1e-12
            near = near[np.abs((centres[near] - origin) @ normal) <= bound]
        ranges: list[tuple[int, int]] = []
        for b in near:
            lo, hi = max(0, b * block - 1), min(len(self.s), (b + 1) * block + 1)
            if ranges and lo <= ranges[-1][1]:
                ranges[-1] = (ranges[-1][0], hi)
            else:
                ranges.append((lo, hi))
        return ranges

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (min xy, max xy) [m]."""
        return self.xy.min(axis=0), self.xy.max(axis=0)
