"""The path's features from one camera image: Z, theta_r and curvature (section 2).

Sign conventions (identical to the env's ground truth, see ``vpf_gym/paths.py``):

* Robot frame {R}: x forward, y left, metres. The *horizon* is the ground line x = H
  seen by the image's centre row (``camera.horizon_row``; between rows 47 and 48 of a
  96-row image).
* ``Z`` [m] = -y of the main point P_r, where the path crosses the horizon (eq 4:
  P_r = P + H x_R - Z y_R): Z > 0 when the path is on the robot's right. When the path
  crosses the horizon more than once, P_r is the crossing closest to the robot's
  longitudinal axis y = 0 (the paper's rule; not the image centre column, since the
  camera sits 5 cm left of the axis).
* ``theta_r`` [rad] = robot heading - path heading: if the path's direction at P_r,
  pointing away from the robot (x increasing), is (cos a, sin a) in {R}, then
  theta_r = -a (eq 6: T in {R} is (cos theta_r, -sin theta_r)). theta_r > 0 when the
  path tangent points to the right.
* ``curvature`` [1/m] = d(psi_path)/ds along that same direction: c > 0 when the path
  bends left (towards +y) as seen travelling away from the robot.

Method (all vectorised; per-camera tables are computed once per camera):

1. Grey image, 3x3 Gaussian smoothing (noise), then a global Otsu threshold computed
   from the 256-bin histogram. The two class medians give the tape and floor grey
   levels; the final threshold is their midpoint, which is insensitive to the tape's
   small share of the image (Otsu alone drifts towards the floor mode). Brightness and
   contrast changes move both levels together, so nothing is tuned to absolute grey
   values. ``threshold="adaptive"`` first divides the image by its floor as seen
   through a grey-level closing wider than the tape (uneven light, vignetting).
   The image is declared path-free when the two classes are not separated by at least
   ``min_separation`` within-class standard deviations, their contrast is below
   ``min_contrast`` grey levels, or the dark share is implausible for a tape.
2. Dark runs on every row (starts/ends from one ``np.diff``); each run's sub-pixel
   centre and width come from the *coverage* (floor - grey) / (floor - tape) summed
   over the run +-2 px with row-wise cumulative sums. The run's two edges are
   back-projected with ``camera.image_to_ground``'s homography and averaged on the
   ground, which is exact for a straight tape even under perspective. Runs touching
   the image border (truncated) or whose width is implausible for the tape at that
   row (stray blobs, the tape running along a row) are dropped.
3. Main point: among the runs on the two rows around the horizon (or, for a gap in
   the tape there, the nearest rows within 10) whose connected component extends over
   at least 5 rows and 3 tape widths on the ground (stray blobs do not), the one
   closest to y = 0. A band of +-8 rows of its component gives a first local fit;
   the fit is then re-centred on P_r and repeated over the full window with *all*
   valid run centres within 1.5 ``tolerance`` of the fitted circle, whatever their
   component (this bridges gaps in the tape and rejects blobs and other branches).
4. Curvature:

   * ``method="lsq"`` (default): a weighted algebraic least-squares circle fit,
     written in a frame tangent to the path at P_r so that it degrades gracefully to a
     straight line (c = 0) and is linear in its unknowns. The window is symmetric in
     arc length about P_r (``window`` [m] each side, cut to the shorter visible side),
     so a linearly varying curvature is estimated at P_r without bias. Z and theta_r
     are the crossing of the fitted circle with x = H and its tangent there. It is the
     default because it uses ~40 centres instead of 3: on the benchmark's random
     paths its median / p95 curvature error is about half the three-point one (0.03 /
     0.23 against 0.08 / 0.46 1/m on clean images, 0.05 / 0.27 against 0.13 / 0.54
     with noise and lighting randomization; ``benchmarks/results/vision.md``).
   * ``method="three_point"``: the paper's procedure (Fig 3): P_r is the crossing of
     the raw centre polyline with x = H, two more points are taken ``spacing`` [m] of
     arc before and after it, the curvature is that of the circle through the three
     points and theta_r comes from the chord joining the outer two. The centres are the
     inliers selected by the LSQ step (so blobs are rejected the same way).

5. Look-ahead (``lookahead=K``): the same circle fit is slid along the visible path in
   steps of ``lookahead_step`` [m] of arc (each window seeded by the previous circle),
   giving the curvature at s = k * lookahead_step ahead of P_r, k = 1..K; NaN where
   the path is no longer visible.

Limits: the path counts as visible only inside the calibrated window ``window`` =
(|Z|, |theta_r|) limits, by default the paper's ``PAPER_VIEW_WINDOW`` (0.1 m, 0.8 rad;
section 4: "The visual system was calibrated considering the following limiting values
to state errors (limits of camera's field of view)"); an estimate outside it is
reported as not visible, with the values in ``reason``. ``window=None`` accepts the path
wherever the horizon line crosses it inside the image (Z from about -0.20 to +0.10 m
for the paper's camera pose, lopsided by its 5 cm lateral offset). Accuracy degrades
(the p95 tail) where the tape leaves the image close to the horizon, so the arc seen on
one side of P_r is short; within the estimate's error (~1 mm, ~0.01 rad) of a window
limit, or with ``window=None`` near the right edge of the view (Z within ~1 mm of
``camera.z_limits[1]``), the visible/not-visible call can differ from the env's ground
truth, which tests the true values.

When the path is not visible (``visible=False``) ``Z``, ``theta_r`` and ``curvature``
are NaN, ``confidence`` is 0 and ``points`` is empty: the caller decides what to hold
(e.g. the last visible values); this module never returns a guess.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from typing import Literal

import cv2
import numpy as np

from vpf_gym.config import PAPER_VIEW_WINDOW, check_view_window
from vpf_gym.vision.camera import Camera

__all__ = ["FeatureExtractor", "PathFeatures", "extract"]

logger = logging.getLogger(__name__)

Method = Literal["lsq", "three_point"]
METHODS: tuple[str, ...] = ("lsq", "three_point")
THRESHOLDS: tuple[str, ...] = ("otsu", "adaptive")
_NAN = float("nan")
_GAP_ROWS = (0, 3, 6, 10)  # [px] widening search for the main point around the horizon
_EMPTY2 = np.zeros((0, 2))
_EMPTY2.setflags(write=False)
_EMPTY1 = np.zeros(0)
_EMPTY1.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class PathFeatures:
    """The path as seen in one image (conventions in the module docstring).

    ``points`` are the ground points (N, 2) [m] in {R} used for the final fit, ordered
    along the path away from the robot. ``lookahead_s`` [m] are arc lengths ahead of
    P_r and ``lookahead_curvature`` [1/m] the curvature there (NaN where not visible).
    """

    Z: float  # [m] lateral offset of P_r, > 0 on the robot's right; NaN if not visible
    theta_r: float  # [rad] robot heading - path heading at P_r; NaN if not visible
    curvature: float  # [1/m] path curvature at P_r, > 0 bending left; NaN if not visible
    visible: bool  # the path crosses the horizon line inside the image and the window
    confidence: float  # [0..1] heuristic quality of the estimate (0 when not visible)
    points: np.ndarray = dataclasses.field(default_factory=lambda: _EMPTY2)  # (N, 2) [m]
    lookahead_s: np.ndarray = dataclasses.field(default_factory=lambda: _EMPTY1)  # (K,) [m]
    lookahead_curvature: np.ndarray = dataclasses.field(default_factory=lambda: _EMPTY1)
    reason: str = ""  # why the path is not visible ("" when it is)

    def as_array(self) -> np.ndarray:
        """float64 [Z, theta_r, curvature] (NaN when not visible)."""
        return np.array([self.Z, self.theta_r, self.curvature])


class _Circle:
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
        return 2.0 * self.c / math.sqrt(disc) if disc > 0 else _NAN

    def local(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local (a, b, a^2 + b^2) of ground points z = x + iy [m] (complex: fewer ops)."""
        w = (z - complex(self.ox, self.oy)) * complex(self.tx, -self.ty)
        a, b = w.real, w.imag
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
            return _NAN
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
        c, bb, tx, ty = self.c, self.B, self.tx, self.ty
        for _ in range(8):
            b = self.b_at(a)
            if not math.isfinite(b):
                return _NAN
            m = (2.0 * c * a + bb) / (2.0 - 2.0 * c * b)
            f = self.ox + a * tx - b * ty - x
            df = tx - m * ty
            if abs(df) < 1e-9:
                return _NAN
            step = f / df
            a -= step
            if abs(step) < 1e-10:
                break
        return a


def _fit_circle(
    a: np.ndarray, b: np.ndarray, r2: np.ndarray, w: np.ndarray
) -> tuple[float, float, float]:
    """Weighted LSQ of c (a^2 + b^2) + B a + D = 2 b, unknowns (c, B, D)."""
    x = np.array((r2, a, np.ones_like(a)))
    xw = x * w
    m = (xw @ x.T).tolist()
    r = (xw @ (2.0 * b)).tolist()
    # 3x3 solve by Cramer's rule in plain floats: np.linalg.solve costs ~10x more here.
    (p, q, u), (_, v, y), (_, _, z) = m
    det = p * (v * z - y * y) - q * (q * z - y * u) + u * (q * y - v * u)
    if not math.isfinite(det) or abs(det) < 1e-300:
        return _NAN, _NAN, _NAN
    r0, r1, r2 = r
    c = (r0 * (v * z - y * y) - q * (r1 * z - y * r2) + u * (r1 * y - v * r2)) / det
    bb = (p * (r1 * z - y * r2) - r0 * (q * z - y * u) + u * (q * r2 - r1 * u)) / det
    d = (p * (v * r2 - r1 * y) - q * (q * r2 - r1 * u) + r0 * (q * y - v * u)) / det
    return c, bb, d


@dataclasses.dataclass(frozen=True)
class _Tables:
    """Per-camera constants, computed once."""

    expected_width: np.ndarray  # (H,) [px] tape width across a row for a path along x
    metres_per_px: np.ndarray  # (H,) [m] ground width of one pixel on each row (centre)
    horizon_rows: tuple[int, ...]  # rows straddling the horizon row
    inv_u: tuple[float, float, float]  # image -> ground homography, u column
    row_x: np.ndarray  # (H,) v and constant terms of the x numerator per row
    row_y: np.ndarray  # (H,) same for the y numerator
    row_d: np.ndarray  # (H,) same for the denominator
    weight: np.ndarray  # (H,) [1/m^2] fit weight of a centre on each row
    affine_rows: bool  # the image -> ground denominator does not depend on u (no roll)
    row_x_ground: np.ndarray  # (H,) [m] ground x of each row when affine_rows
    row_inv_d: np.ndarray  # (H,) 1 / denominator per row when affine_rows
    y_range: tuple[float, float]  # [m] lateral extent of the horizon line in the image
    H: float  # [m] distance of the horizon line ahead of P


class FeatureExtractor:
    """Extracts :class:`PathFeatures` from images of one camera.

    Build one per camera (or use :func:`extract`, which caches extractors per camera).
    Options: ``line_width`` [m] nominal tape width (plausibility of run widths, the
    shortest tape piece taken for the path = 3 widths, centres of tape cut by the image
    border when no complete run is seen), ``window`` [m] half arc length of the LSQ fit
    window, ``spacing`` [m] arc distance of the paper's two extra points, ``threshold``
    "otsu" or "adaptive", ``min_contrast`` [grey levels], ``min_separation`` [-] class
    separation in within-class standard deviations, ``tolerance`` [m] inlier distance
    to the circle (1.5 x this in the full-window pass, 1.5 x for the look-ahead),
    ``max_gap`` [m] largest arc by which the fit may be extrapolated beyond the seen
    tape to reach the horizon (a gap with tape seen on both sides is interpolated; the
    search for the main point looks at most 10 rows off the horizon), ``view_window``
    [m, rad] the (|Z|, |theta_r|) limits of the calibrated view outside which the path
    is reported as not visible (default the paper's, None: the whole image).
    """

    def __init__(
        self,
        camera: Camera,
        *,
        line_width: float = 0.019,
        window: float = 0.08,
        spacing: float = 0.05,
        threshold: Literal["otsu", "adaptive"] = "otsu",
        min_contrast: float = 12.0,
        min_separation: float = 4.0,
        tolerance: float = 0.004,
        max_gap: float = 0.03,
        view_window: tuple[float, float] | None = PAPER_VIEW_WINDOW,
    ) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(
                f"camera must be a vpf_gym.vision.camera.Camera, got {type(camera).__name__}"
            )
        if threshold not in THRESHOLDS:
            raise ValueError(f"threshold must be one of {THRESHOLDS}, got {threshold!r}")
        for name, value, lo, hi in (
            ("line_width", line_width, 1e-3, 0.2),
            ("window", window, 0.01, 0.5),
            ("spacing", spacing, 0.005, 0.3),
            ("min_contrast", min_contrast, 0.0, 255.0),
            ("min_separation", min_separation, 0.0, 100.0),
            ("tolerance", tolerance, 1e-4, 0.05),
            ("max_gap", max_gap, 0.0, 0.2),
        ):
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and lo <= value <= hi
            ):
                raise ValueError(f"FeatureExtractor.{name} must be in [{lo}, {hi}], got {value!r}")
        self.camera = camera
        self.line_width = float(line_width)
        self.window = float(window)
        self.spacing = float(spacing)
        self.threshold = threshold
        self.min_contrast = float(min_contrast)
        self.min_separation = float(min_separation)
        self.tolerance = float(tolerance)
        self.max_gap = float(max_gap)
        self.view_window = check_view_window("FeatureExtractor", "view_window", view_window)
        self.min_extent = 3.0 * self.line_width  # [m] shortest tape piece taken for the path
        self._t = _tables(camera, self.line_width)
        k = 2 * math.ceil(1.5 * float(self._t.expected_width.max())) + 1
        self._kernel = np.ones((k, k), np.uint8)  # flat-field closing, > 1.5 tape widths
        # 16-bit labels are cheaper; at most h * w / 4 components can exist.
        self._ltype = cv2.CV_16U if camera.width * camera.height < 4 * 65535 else cv2.CV_32S
        # Refinement passes: (half window [m], inlier tolerance [m]).
        self._passes = ((self.window, 1.5 * self.tolerance),)

    # ------------------------------------------------------------------ input
    def _gray(self, image: np.ndarray) -> np.ndarray:
        if not isinstance(image, np.ndarray):
            raise TypeError(f"image must be a numpy array, got {type(image).__name__}")
        if image.dtype != np.uint8:
            raise TypeError(f"image must have dtype uint8, got {image.dtype}")
        cam = self.camera
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim == 2:
            gray = image
        elif image.ndim == 3 and image.shape[2] == 3:
            gray = None
        else:
            raise ValueError(
                f"image must be HxW or HxWx1 grey or HxWx3 RGB, got shape {image.shape}"
            )
        if image.shape[:2] != (cam.height, cam.width):
            raise ValueError(
                f"image is {image.shape[0]}x{image.shape[1]} (HxW) but the camera "
                f"is {cam.height}x{cam.width}; use camera.resized(...)"
            )
        if gray is None:
            gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        return np.ascontiguousarray(gray)

    # ------------------------------------------------------------------ main entry
    def __call__(
        self,
        image: np.ndarray,
        *,
        lookahead: int = 0,
        lookahead_step: float = 0.05,
        method: Method = "lsq",
    ) -> PathFeatures:
        """Features of one uint8 image (HxWx3 RGB, or HxW / HxWx1 grey).

        ``lookahead`` [-] number of curvature samples ahead of P_r, spaced
        ``lookahead_step`` [m] of arc; ``method`` "lsq" (default) or "three_point".
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if (
            isinstance(lookahead, bool)
            or not isinstance(lookahead, (int, np.integer))
            or lookahead < 0
        ):
            raise ValueError(f"lookahead must be an int >= 0, got {lookahead!r}")
        if not (isinstance(lookahead_step, (int, float)) and 0.005 <= lookahead_step <= 0.5):
            raise ValueError(f"lookahead_step must be in [0.005, 0.5] m, got {lookahead_step!r}")
        gray = self._gray(image)
        la_s = np.arange(1, lookahead + 1) * float(lookahead_step) if lookahead else _EMPTY1

        def invisible(reason: str) -> PathFeatures:
            logger.debug("path not visible: %s", reason)
            return PathFeatures(
                _NAN, _NAN, _NAN, False, 0.0, _EMPTY2, la_s, np.full(lookahead, _NAN), reason
            )

        tb = self._t
        g = cv2.GaussianBlur(gray, (3, 3), 0)
        if self.threshold == "adaptive":
            # Flat-field: the floor seen through a grey closing wider than the tape (the
            # tape vanishes from it), then the image divided by it, so that uneven
            # light becomes a uniform floor at grey level 200 before the global step.
            background = cv2.blur(
                cv2.morphologyEx(g, cv2.MORPH_CLOSE, self._kernel),
                (self._kernel.shape[1], self._kernel.shape[0]),
            )
            g = cv2.divide(g, np.maximum(background, 1), scale=200.0)
        levels = _levels(g)
        if levels is None:
            return invisible("uniform image")
        tape, floor, separation, dark_share, mask = levels
        if floor - tape < self.min_contrast:
            return invisible(f"contrast {floor - tape:.0f} < {self.min_contrast:g} grey levels")
        if separation < self.min_separation:
            return invisible(f"grey classes not separated ({separation:.1f} sd)")
        if not 0.002 <= dark_share <= 0.4:
            return invisible(f"dark share {dark_share:.2f} not that of a tape")

        # Plain labelling is ~5x cheaper than connectedComponentsWithStats here.
        _, labels = cv2.connectedComponents(mask, connectivity=8, ltype=self._ltype)
        runs = self._runs(g, mask, labels, tape, floor)
        if runs is None:
            return invisible("no tape-like runs")
        row, uc, label, z, wts = runs
        px, py = z.real, z.imag

        # --- main point: on the rows around the horizon, closest to y = 0 ----------
        # A gap in the tape at the horizon: look a few rows further (the fit bridges it).
        r0, r1 = tb.horizon_rows
        best = -1
        for extra in _GAP_ROWS:
            lo_i, hi_i = np.searchsorted(row, (r0 - extra, r1 + extra + 1))
            cand = np.arange(lo_i, hi_i)
            for i in (cand[np.abs(py[cand]).argsort()] if cand.size > 1 else cand).tolist():
                # A blob is not the tape: the tape's centres extend over several rows
                # and several tape widths on the ground (runs are sorted by row).
                same = (label == label[i]).nonzero()[0]
                j, k = same[0], same[-1]
                if (
                    row[k] - row[j] >= 4
                    and math.hypot(px[k] - px[j], py[k] - py[j]) >= self.min_extent
                ):
                    best = i
                    break
            if best >= 0:
                break
        if best < 0:
            return invisible("no tape on or near the horizon rows")

        # --- first fit on a band of rows of that component -------------------------
        lo_i, hi_i = row.searchsorted((row[best] - 8, row[best] + 9))
        band = (label[lo_i:hi_i] == label[best]).nonzero()[0] + lo_i
        rb = row[band]
        if band.size > 1 and (rb[1:] == rb[:-1]).any():
            # One run per row: the one nearest (in u) to the chosen run.
            order = np.lexsort((np.abs(uc[band] - uc[best]), row[band]))
            band = band[order]
            first = np.ones(band.size, bool)
            first[1:] = row[band][1:] != row[band][:-1]
            band = band[first]
        if band.size < 3:
            return invisible("too few tape rows at the horizon")
        tx, ty = _unit_forward(float(px[band[-1]] - px[band[0]]), float(py[band[-1]] - py[band[0]]))
        circle = _Circle(float(px[best]), float(py[best]), tx, ty)
        circle.c, circle.B, circle.D = _fit_circle(*circle.local(z[band]), wts[band])
        if not math.isfinite(circle.c):
            return invisible("degenerate fit")

        # --- re-centre on P_r, full window, all runs consistent with the circle ----
        # (one pass measured as accurate as two on the benchmark, at less cost)
        inl = band
        for half, tol in self._passes:
            recentred = self._recentre(circle)
            if recentred is None:
                return invisible("the fitted path does not reach the horizon")
            circle = recentred
            a, b, r2 = circle.local(z)
            res = circle.residual(a, b, r2)
            near = res < tol
            lo, hi = _symmetric(a[near], half)
            inl = (near & (a >= lo) & (a <= hi)).nonzero()[0]
            if inl.size < 6:
                return invisible("too few tape points near the horizon")
            circle.c, circle.B, circle.D = _fit_circle(a[inl], b[inl], r2[inl], wts[inl])
            if not math.isfinite(circle.c):
                return invisible("degenerate fit")

        final = self._recentre(circle)
        if final is None:
            return invisible("the fitted path does not reach the horizon")
        y0, y1 = tb.y_range
        if not y0 <= final.oy <= y1:
            return invisible("the path crosses the horizon outside the image")
        a_in = a[inl]
        if max(float(a_in.min()), -float(a_in.max())) > self.max_gap:
            return invisible("no tape seen within max_gap of the horizon")
        order = np.argsort(a_in)
        inl = inl[order]
        a_in = a_in[order]

        Z = -final.oy
        theta_r = -math.atan2(final.ty, final.tx)
        curvature = float(circle.curvature)  # fitted in the frame of the previous centre
        if method == "three_point":
            three = self._three_point(px[inl], py[inl], a_in)
            if three is None:
                return invisible("three-point estimate impossible (too short)")
            Z, theta_r, curvature = three
        if self.view_window is not None and (
            abs(Z) > self.view_window[0] or abs(theta_r) > self.view_window[1]
        ):
            return invisible(
                f"outside the calibrated window: Z = {Z:+.3f} m, theta_r = {theta_r:+.3f} "
                f"rad (limits |Z| <= {self.view_window[0]:g} m, "
                f"|theta_r| <= {self.view_window[1]:g} rad)"
            )

        r_in = res[inl]
        rms = math.sqrt(float(r_in @ r_in) / r_in.size)
        support = float(a_in[-1] - a_in[0])
        confidence = (
            min(1.0, support / (2.0 * self.window))
            * min(1.0, (separation - self.min_separation) / 4.0 + 0.25)
            * math.exp(-((rms / self.tolerance) ** 2))
        )
        la_c = self._lookahead(final, z, wts, la_s) if lookahead else _EMPTY1
        return PathFeatures(
            Z,
            theta_r,
            curvature,
            True,
            min(max(confidence, 0.0), 1.0),
            z[inl].view(np.float64).reshape(-1, 2),
            la_s,
            la_c,
        )

    # ------------------------------------------------------------------ steps
    def _runs(
        self, g: np.ndarray, mask: np.ndarray, labels: np.ndarray, tape: float, floor: float
    ) -> tuple[np.ndarray, ...] | None:
        """Dark runs: row, centre u [px], component label, ground centre [m], weight."""
        w = mask.shape[1]
        tb = self._t
        # Transitions of the flattened mask; a run wrapping over a row end is dropped
        # below with the runs touching the image border.
        m = mask.ravel()
        # Transitions alternate start, end, start, ... once the ends are padded with 0.
        # (Nonzero on a bool array is ~10x faster than on the int8 difference.)
        edges = (m[1:] != m[:-1]).nonzero()[0] + 1
        if m[0] or m[-1]:
            edges = np.concatenate([[0]] * int(m[0]) + [edges] + [[m.size]] * int(m[-1]))
        if edges.size == 0:
            return None
        starts, ends = edges[0::2], edges[1::2]
        row, s = np.divmod(starts, w)  # s: first dark column
        e = ends - row * w  # one past the last dark column
        # e > w: a run wrapping over a row end; e - s == w: a whole dark row.
        if int(e.max()) > w or int((e - s).max()) >= w:
            keep = (e <= w) & (e - s < w)
            row, s, e = row[keep], s[keep], e[keep]
        if row.size == 0:
            return None
        # Coverage (floor - grey) / (floor - tape) in [0, 1], summed over each run
        # +- 2 px (the blurred, anti-aliased edges) on a gather of those pixels only.
        lo = np.maximum(s - 2, 0)
        hi = np.minimum(e + 2, w)
        length = hi - lo
        first = np.zeros(row.size, np.intp)
        np.cumsum(length[:-1], out=first[1:])
        total = int(first[-1] + length[-1])
        col = np.arange(total) - np.repeat(first - lo, length)
        flat = g.ravel()[np.repeat(row * w, length) + col].astype(np.float32)
        cov = (floor - flat) * (1.0 / (floor - tape))
        np.minimum(np.maximum(cov, 0.0, out=cov), 1.0, out=cov)  # np.clip is slower here
        m0 = np.add.reduceat(cov, first)
        m1 = np.add.reduceat(cov * col, first)
        ew = tb.expected_width[row]
        cut_l = s == 0
        cut = cut_l | (e == w)
        wide_enough = m0 >= 0.3 * ew
        if cut.any():
            wide_enough |= cut & (m0 >= 1.0)  # a cut run only needs to be seen
        ok = wide_enough & (m0 <= 4.5 * ew + 2.0)
        if not ok.all():
            if not ok.any():
                return None
            row, s, m0, m1, cut_l, cut = row[ok], s[ok], m0[ok], m1[ok], cut_l[ok], cut[ok]
        uc = m1 / m0
        weight = tb.weight[row]
        if np.any(cut):
            # The tape runs out of the image: its inner edge is seen (the dark length m0
            # is measured from the border at -0.5 or w - 0.5), its centre is half a tape
            # chord beyond it. The chord [m] is the median of the complete runs' (it
            # grows with the tape's angle), else the nominal width; such centres get a
            # quarter of the weight.
            mpp = tb.metres_per_px[row]
            full = ~cut
            chord = float(np.median(m0[full] * mpp[full])) if np.any(full) else self.line_width
            half = 0.5 * chord / mpp[cut]
            inner = np.where(cut_l[cut], m0[cut] - 0.5 - half, w - 0.5 - m0[cut] + half)
            uc[cut] = inner
            weight = np.where(cut, 0.25 * weight, weight)
        # Back-project both edges and average on the ground (exact under perspective).
        # Per row the homography's v terms are constants (tables), leaving u terms.
        (i00, i10, i20), ny = tb.inv_u, tb.row_y[row]
        if tb.affine_rows:
            # No camera roll: each row is a ground line x = const mapped affinely in u,
            # so the mean of the back-projected edges is the back-projected centre.
            px = tb.row_x_ground[row]
            py = (i10 * uc + ny) * tb.row_inv_d[row]
        else:
            half = 0.5 * m0
            ul, ur = uc - half, uc + half
            nx, nd = tb.row_x[row], tb.row_d[row]
            dl = 1.0 / (i20 * ul + nd)
            dr = 1.0 / (i20 * ur + nd)
            px = 0.5 * ((i00 * ul + nx) * dl + (i00 * ur + nx) * dr)
            py = 0.5 * ((i10 * ul + ny) * dl + (i10 * ur + ny) * dr)
        # Weight ~ 1 / (ground size of a pixel)^2: near rows are measured more finely.
        return row, uc, labels[row, s], px + 1j * py, weight

    def _recentre(self, circle: _Circle) -> _Circle | None:
        """The fit re-expressed in a frame at its crossing with the horizon line."""
        h = self._t.H
        a0 = (h - circle.ox) / circle.tx if abs(circle.tx) > 1e-3 else 0.0
        a = circle.cross_x(h, a0)
        if not math.isfinite(a):
            return None
        x, y, tx, ty = circle.point_and_tangent(a)
        if not math.isfinite(x + y + tx + ty):
            return None
        tx, ty = _unit_forward(tx, ty)
        return _reframe(circle, x, y, tx, ty)

    def _three_point(
        self, px: np.ndarray, py: np.ndarray, a: np.ndarray
    ) -> tuple[float, float, float] | None:
        """The paper's estimate from the raw centre polyline (ordered along the path)."""
        if px.size < 3:
            return None
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
        dx = px - self._t.H
        sign = dx[:-1] * dx[1:]
        cross = (sign <= 0).nonzero()[0]
        if cross.size == 0:
            return None
        i = cross[np.argmin(np.abs(a[cross]))]
        f = dx[i] / (dx[i] - dx[i + 1]) if dx[i] != dx[i + 1] else 0.0
        sr = s[i] + f * (s[i + 1] - s[i])
        s_lo, s_hi = max(sr - self.spacing, s[0]), min(sr + self.spacing, s[-1])
        if sr - s_lo < 0.3 * self.spacing or s_hi - sr < 0.3 * self.spacing:
            return None
        xs = np.interp([s_lo, sr, s_hi], s, px)
        ys = np.interp([s_lo, sr, s_hi], s, py)
        ux, uy = xs[1] - xs[0], ys[1] - ys[0]
        vx, vy = xs[2] - xs[1], ys[2] - ys[1]
        cx, cy = xs[2] - xs[0], ys[2] - ys[0]
        den = math.hypot(ux, uy) * math.hypot(vx, vy) * math.hypot(cx, cy)
        if den <= 0:
            return None
        tx, ty = _unit_forward(cx, cy)
        return -float(ys[1]), -math.atan2(ty, tx), 2.0 * (ux * vy - uy * vx) / den

    def _lookahead(
        self, start: _Circle, z: np.ndarray, wts: np.ndarray, la_s: np.ndarray
    ) -> np.ndarray:
        """Curvature at arc lengths la_s ahead of P_r by sliding the circle fit."""
        out = np.full(la_s.size, _NAN)
        circle: _Circle | None = start
        prev = 0.0
        half = self.window
        for k, sk in enumerate(la_s.tolist()):
            circle = _advance(circle, sk - prev)
            prev = sk
            if circle is None:
                break
            a, b, r2 = circle.local(z)
            sel = (circle.residual(a, b, r2) < 1.5 * self.tolerance) & (np.abs(a) <= half)
            idx = sel.nonzero()[0]
            # Need points on both sides of the sample, else the path ended in the image.
            if idx.size < 6 or a[idx].max() < 0.3 * half or a[idx].min() > -0.3 * half:
                break
            c, bb, d = _fit_circle(a[idx], b[idx], r2[idx], wts[idx])
            if not math.isfinite(c):
                break
            circle.c, circle.B, circle.D = c, bb, d
            x, y, tx, ty = circle.point_and_tangent(0.0)
            circle = _reframe(circle, x, y, *_unit_forward(tx, ty))
            out[k] = circle.curvature
        return out


def _advance(circle: _Circle | None, ds: float) -> _Circle | None:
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
    return _reframe(circle, x, y, tx, ty)


def _reframe(circle: _Circle, ox: float, oy: float, tx: float, ty: float) -> _Circle:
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
    return _Circle(ox, oy, tx, ty, c * scale, coef_a * scale, const * scale)


def _unit_forward(vx: float, vy: float) -> tuple[float, float]:
    """Unit vector along (vx, vy), flipped to point away from the robot (x >= 0)."""
    norm = math.hypot(vx, vy)
    if norm == 0:
        return 1.0, 0.0
    if vx < 0:
        norm = -norm
    return vx / norm, vy / norm


def _symmetric(a: np.ndarray, half: float) -> tuple[float, float]:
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


def _levels(g: np.ndarray) -> tuple[float, float, float, float, np.ndarray] | None:
    """Otsu split of the grey image: (tape, floor, separation, dark share, dark mask).

    tape and floor are the class means [grey level]; separation [-] is their difference
    over the pooled within-class standard deviation; the mask is uint8 0/1 (1 = dark).
    """
    # Otsu's threshold from every other pixel (a quarter of the histogram work, the
    # same threshold to a grey level or two), then applied to the full image.
    h, w = g.shape
    small = cv2.resize(g, (max(w // 2, 1), max(h // 2, 1)), interpolation=cv2.INTER_NEAREST)
    thr, _ = cv2.threshold(small, 0, 1, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    _, mask = cv2.threshold(g, thr, 1, cv2.THRESH_BINARY_INV)
    n = g.size
    n0 = cv2.countNonZero(mask)
    if n0 == 0 or n0 == n:
        return None
    mean_all, sd_all = cv2.meanStdDev(g)
    mean0, sd0 = cv2.meanStdDev(g, mask=mask)
    mu, var = float(mean_all[0, 0]), float(sd_all[0, 0]) ** 2
    m0, v0 = float(mean0[0, 0]), float(sd0[0, 0]) ** 2
    n1 = n - n0
    m1 = (n * mu - n0 * m0) / n1
    # Second moments add up: n E[x^2] = n0 E0[x^2] + n1 E1[x^2].
    v1 = max((n * (var + mu * mu) - n0 * (v0 + m0 * m0)) / n1 - m1 * m1, 0.0)
    within = max((n0 * v0 + n1 * v1) / n, 0.25)  # floor: quantisation of uint8 levels
    return m0, m1, (m1 - m0) / math.sqrt(within), n0 / n, mask


@functools.lru_cache(maxsize=16)
def _tables_cached(width: int, height: int, g_bytes: bytes, line_width: float) -> _Tables:
    g = np.frombuffer(g_bytes, dtype=np.float64).reshape(3, 3)
    return _build_tables(Camera(width, height, g), line_width)


def _tables(camera: Camera, line_width: float) -> _Tables:
    return _tables_cached(
        camera.width, camera.height, np.ascontiguousarray(camera.homography).tobytes(), line_width
    )


def _build_tables(camera: Camera, line_width: float) -> _Tables:
    h, w = camera.height, camera.width
    v = np.arange(h, dtype=np.float64)
    uc = (w - 1) / 2.0
    left = camera.image_to_ground(np.column_stack([np.full(h, uc - 0.5), v]))
    right = camera.image_to_ground(np.column_stack([np.full(h, uc + 0.5), v]))
    mpp = np.hypot(*(left - right).T)
    hr = camera.horizon_row
    rows = sorted({math.floor(hr), math.ceil(hr)})
    inv = np.asarray(camera.inverse, dtype=np.float64)
    row_x = inv[0, 1] * v + inv[0, 2]
    row_y = inv[1, 1] * v + inv[1, 2]
    row_d = inv[2, 1] * v + inv[2, 2]
    weight = 1.0 / mpp**2
    affine = abs(inv[2, 0]) * w < 1e-9 * float(np.abs(row_d).min())
    row_inv_d = 1.0 / row_d
    row_x_ground = row_x * row_inv_d
    for arr in (mpp, row_x, row_y, row_d, weight, row_inv_d, row_x_ground):
        arr.setflags(write=False)
    return _Tables(
        expected_width=line_width / mpp,
        metres_per_px=mpp,
        horizon_rows=(rows[0], rows[-1]),
        inv_u=(float(inv[0, 0]), float(inv[1, 0]), float(inv[2, 0])),
        row_x=row_x,
        row_y=row_y,
        row_d=row_d,
        weight=weight,
        affine_rows=bool(affine),
        row_x_ground=row_x_ground,
        row_inv_d=row_inv_d,
        y_range=camera.horizon_y_range,
        H=camera.H,
    )


@functools.lru_cache(maxsize=16)
def _extractor_cached(
    width: int, height: int, g_bytes: bytes, view_window: tuple[float, float] | None
) -> FeatureExtractor:
    g = np.frombuffer(g_bytes, dtype=np.float64).reshape(3, 3)
    return FeatureExtractor(Camera(width, height, g.copy()), view_window=view_window)


def extract(
    image: np.ndarray,
    camera: Camera,
    *,
    lookahead: int = 0,
    lookahead_step: float = 0.05,
    method: Method = "lsq",
    window: tuple[float, float] | None = PAPER_VIEW_WINDOW,
) -> PathFeatures:
    """Path features of one image with the default :class:`FeatureExtractor` options.

    ``camera`` is the :class:`~vpf_gym.vision.camera.Camera` that took the image (the
    env's ``env.unwrapped.camera``). ``window`` [m, rad] is the (|Z|, |theta_r|) limits
    of the calibrated view (``FeatureExtractor``'s ``view_window``; the env's
    ``task.view_window``): default the paper's, None for the whole image. Extractors
    (and their per-camera tables) are cached per camera and window (keyed by size,
    homography and window), so repeated calls are cheap.
    """
    if not isinstance(camera, Camera):
        raise TypeError(
            f"camera must be a vpf_gym.vision.camera.Camera, got {type(camera).__name__}"
        )
    ex = _extractor_cached(
        camera.width,
        camera.height,
        np.ascontiguousarray(camera.homography).tobytes(),
        check_view_window("extract", "window", window),
    )
    return ex(image, lookahead=lookahead, lookahead_step=lookahead_step, method=method)
