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

Method (per-camera tables are computed once per camera; the pixel, run and fit loops
are compiled, :mod:`~vpf_gym.vision.kernels`):

1. Grey image, 3x3 Gaussian smoothing (noise), then Otsu's global threshold from the
   histogram of every other pixel; the means of the two classes (over all pixels) are
   the tape and floor grey levels, from which the coverage below is measured.
   Brightness and contrast changes move both levels together, so nothing is tuned to
   absolute grey values. ``threshold="adaptive"`` first divides the image by its floor
   as seen through a grey-level closing wider than the tape (uneven light, vignetting).
   The image is declared path-free when the two classes are not separated by at least
   ``min_separation`` within-class standard deviations, their contrast is below
   ``min_contrast`` grey levels, or the dark share is implausible for a tape.
2. Dark runs on every row, and their 8-connected components; each run's sub-pixel
   centre and width come from the *coverage* (floor - grey) / (floor - tape) summed
   over the run +-2 px. The run's two edges are back-projected with
   ``camera.image_to_ground``'s homography and averaged on the ground, which is exact
   for a straight tape even under perspective. Runs whose width is implausible for the
   tape at that row (stray blobs, the tape running along a row) are dropped; a run cut
   by the image's side is kept with its centre half a tape chord beyond its inner edge
   (and a quarter of the weight).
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

Batches: :func:`extract_batch` (:meth:`FeatureExtractor.batch`) runs N frames (an
(N, H, W, 3) or (N, H, W) array, as a vector env holds them) in one compiled loop,
optionally split over ``num_threads`` threads, and returns a :class:`FeatureBatch` of
arrays; its row i equals ``extract(images[i], ...)`` to the last bit, whatever the
number of threads.

This module holds the API (:class:`FeatureExtractor`, :func:`extract`,
:func:`extract_batch`, the messages of :data:`REASONS`); the work is one compiled call
per frame, :mod:`~vpf_gym.vision.pipeline`, built from ``tape`` and ``kernels`` (steps
1-2 in the image), ``row_tables`` (image rows -> ground), ``circle`` and
``fit_kernels`` (the local circle model, its fit, re-centring, three-point and
look-ahead estimates); ``reference`` is the same algorithm step by step in Python
(with ``curvature``), the readable specification the compiled one is tested against;
``path_features`` holds the results (:class:`PathFeatures`, :class:`FeatureBatch`).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable, Sequence
from typing import Literal, overload

import numpy as np

from vpf_gym.config import PAPER_VIEW_WINDOW, check_view_window
from vpf_gym.vision import kernels, pipeline
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.path_features import EMPTY1, EMPTY2, NAN, FeatureBatch, PathFeatures
from vpf_gym.vision.row_tables import row_tables
from vpf_gym.vision.tape import checked_image, flat_field
from vpf_gym.vision.threads import check_num_threads, run_split

__all__ = [
    "REASONS",
    "FeatureBatch",
    "FeatureExtractor",
    "FrameBatch",
    "PathFeatures",
    "cached_extractor",
    "extract",
    "extract_batch",
]

logger = logging.getLogger(__name__)

Method = Literal["lsq", "three_point"]
METHODS: tuple[str, ...] = ("lsq", "three_point")
THRESHOLDS: tuple[str, ...] = ("otsu", "adaptive")

# Why the path is not visible, by the pipeline's status code (pipeline.VISIBLE = 0 has
# none); {0} and {1} are the two numbers the pipeline returns with the code, {e} the
# extractor.
REASONS: dict[int, str] = {
    pipeline.UNIFORM: "uniform image",
    pipeline.CONTRAST: "contrast {0:.0f} < {e.min_contrast:g} grey levels",
    pipeline.SEPARATION: "grey classes not separated ({0:.1f} sd)",
    pipeline.DARK_SHARE: "dark share {0:.2f} not that of a tape",
    pipeline.NO_RUNS: "no tape-like runs",
    pipeline.NO_HORIZON: "no tape on or near the horizon rows",
    pipeline.FEW_ROWS: "too few tape rows at the horizon",
    pipeline.DEGENERATE: "degenerate fit",
    pipeline.NO_REACH: "the fitted path does not reach the horizon",
    pipeline.FEW_POINTS: "too few tape points near the horizon",
    pipeline.OUTSIDE_IMAGE: "the path crosses the horizon outside the image",
    pipeline.GAP: "no tape seen within max_gap of the horizon",
    pipeline.THREE_POINT: "three-point estimate impossible (too short)",
    pipeline.OUTSIDE_WINDOW: (
        "outside the calibrated window: Z = {0:+.3f} m, theta_r = {1:+.3f} rad "
        "(limits |Z| <= {e.view_window[0]:g} m, |theta_r| <= {e.view_window[1]:g} rad)"
    ),
}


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
        self.tables = row_tables(camera, self.line_width)  # per-row ground geometry
        # The pixels Otsu's threshold is computed from: every other one (those of a
        # nearest-neighbour resize to half size), a quarter of the histogram work.
        self.otsu_sample = _half_sample(camera.height), _half_sample(camera.width)
        k = 2 * math.ceil(1.5 * float(self.tables.expected_width.max())) + 1
        self.closing_kernel = np.ones((k, k), np.uint8)  # flat-field closing, > 1.5 tape widths
        # Refinement passes: (half window [m], inlier tolerance [m]).
        self.passes = ((self.window, 1.5 * self.tolerance),)
        tb = self.tables
        self._kernel_tables = (*self.otsu_sample, tb.packed, tb.inv_u)
        self._options = {m: pipeline.pack_options(self, m == "three_point") for m in METHODS}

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
        One compiled call (:mod:`~vpf_gym.vision.pipeline`); the same as row 0 of
        :meth:`batch` on ``image[None]``.
        """
        la_s = self._lookahead_s(lookahead, lookahead_step, method)
        image, rgb = checked_image(image, self.camera)
        rows, cols, packed, inv_u = self._kernel_tables
        iopts, fopts = self._options[method]
        la_c = np.empty(la_s.size)
        if self.threshold == "adaptive":
            # Flat-field: uneven light becomes a uniform floor before the global step.
            g = kernels.blurred_gray(image) if rgb else kernels.blurred(image)
            g = flat_field(g, self.closing_kernel)
            frame = pipeline.frame_blurred
            image = g
        else:
            frame = pipeline.frame_rgb if rgb else pipeline.frame_gray
        out, floats, inl = frame(image, rows, cols, packed, inv_u, iopts, fopts, la_s, la_c)
        status = int(out[pipeline.OUT_STATUS])
        if status != pipeline.VISIBLE:
            return self._invisible(out, la_s, la_c)
        return PathFeatures(
            float(out[pipeline.OUT_Z]),
            float(out[pipeline.OUT_THETA]),
            float(out[pipeline.OUT_CURVATURE]),
            True,
            float(out[pipeline.OUT_CONFIDENCE]),
            floats[inl, 1:3],
            la_s,
            la_c,
        )

    def batch(
        self,
        images: np.ndarray,
        *,
        lookahead: int = 0,
        lookahead_step: float = 0.05,
        method: Method = "lsq",
        num_threads: int | None = 1,
        max_points: int | None = None,
    ) -> FeatureBatch:
        """Features of N frames: ``images`` uint8 (N, H, W, 3) RGB or (N, H, W) /
        (N, H, W, 1) grey, as a vector env's observation batch holds them.

        Options as :meth:`__call__`'s; ``num_threads`` [-] threads the frames are split
        over (1: the calling thread only, the default; None: one per CPU); the result
        is the same for any number. ``max_points`` [-] ground points kept per frame in
        :attr:`FeatureBatch.points` (default: twice the image height, more than a
        frame has in practice; a frame with more is recomputed alone, so every row's
        points are complete). Row i equals ``self(images[i], ...)`` to the last bit.
        """
        threads = check_num_threads("FeatureExtractor.batch", num_threads)
        frames = self.frame_batch(
            images,
            lookahead=lookahead,
            lookahead_step=lookahead_step,
            method=method,
            max_points=max_points,
        )
        run_split(frames.run, frames.count, threads)
        return frames.result()

    def frame_batch(
        self,
        images: np.ndarray,
        *,
        lookahead: int = 0,
        lookahead_step: float = 0.05,
        method: Method = "lsq",
        max_points: int | None = None,
    ) -> FrameBatch:
        """:meth:`batch` in parts: the options checked and the outputs made now, the
        compiled work left to :meth:`FrameBatch.run` (on any thread, in parts) and the
        result to :meth:`FrameBatch.result`. ``images`` as for :meth:`batch`; a
        C-contiguous uint8 (N, H, W, C) array is read in place, so its pixels may be
        written until ``run``: a renderer can draw each frame just before it is read
        (:mod:`~vpf_gym.vision.drawn_features`)."""
        images = self._checked_batch(images)
        la_s = self._lookahead_s(lookahead, lookahead_step, method)
        cap = 2 * self.camera.height if max_points is None else int(max_points)
        if cap < 0:
            raise ValueError(f"max_points must be >= 0 or None, got {max_points!r}")
        kind = 0 if images.shape[3] == 3 else 1
        if self.threshold == "adaptive":
            kind = 2  # flat-fielded in run() (Python and OpenCV: not for a worker thread)
        alone = functools.partial(
            self, lookahead=lookahead, lookahead_step=lookahead_step, method=method
        )
        return FrameBatch(self, images, kind, self._options[method], la_s, cap, alone)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _lookahead_s(lookahead: int, lookahead_step: float, method: str) -> np.ndarray:
        """The look-ahead arc lengths [m] (checking the per-call options)."""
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
        return np.arange(1, lookahead + 1) * float(lookahead_step) if lookahead else EMPTY1

    def _checked_batch(self, images: np.ndarray) -> np.ndarray:
        """``images`` as a C-contiguous uint8 (N, H, W, C) array, C = 1 or 3."""
        if not isinstance(images, np.ndarray):
            raise TypeError(f"images must be a numpy array, got {type(images).__name__}")
        if images.dtype != np.uint8:
            raise TypeError(f"images must have dtype uint8, got {images.dtype}")
        if images.ndim == 3:
            images = images[..., None]
        if images.ndim != 4 or images.shape[3] not in (1, 3):
            raise ValueError(
                f"images must be NxHxW or NxHxWx1 grey or NxHxWx3 RGB, got shape {images.shape}"
            )
        if images.shape[1:3] != (self.camera.height, self.camera.width):
            raise ValueError(
                f"images are {images.shape[1]}x{images.shape[2]} (HxW) but the camera "
                f"is {self.camera.height}x{self.camera.width}; use camera.resized(...)"
            )
        return np.ascontiguousarray(images)

    def _reason(self, out: np.ndarray) -> str:
        """The message of a pipeline output row that is not visible."""
        text = REASONS[int(out[pipeline.OUT_STATUS])]
        return text.format(float(out[pipeline.OUT_D0]), float(out[pipeline.OUT_D1]), e=self)

    def _invisible(self, out: np.ndarray, la_s: np.ndarray, la_c: np.ndarray) -> PathFeatures:
        reason = self._reason(out)
        logger.debug("path not visible: %s", reason)
        return PathFeatures(NAN, NAN, NAN, False, 0.0, EMPTY2, la_s, la_c, reason)


class _Points(Sequence[np.ndarray]):
    """The ground points of a batch's frames, frame i's (K_i, 2) [m] sliced from the
    batch's array when read (a vector env reads none of them), or ``alone[i]`` for a
    frame that had more than the array keeps."""

    def __init__(self, pts: np.ndarray, counts: np.ndarray, alone: dict[int, np.ndarray]) -> None:
        self._pts, self._counts, self._alone = pts, counts, alone

    def __len__(self) -> int:
        return len(self._pts)

    @overload
    def __getitem__(self, i: int) -> np.ndarray: ...
    @overload
    def __getitem__(self, i: slice) -> list[np.ndarray]: ...
    def __getitem__(self, i: int | slice) -> np.ndarray | list[np.ndarray]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        k = range(len(self))[i]  # (IndexError outside, negative from the end)
        hit = self._alone.get(k)
        return hit if hit is not None else self._pts[k, : self._counts[k]]

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Sequence)
            and len(self) == len(other)
            and all(np.array_equal(a, b) for a, b in zip(self, other, strict=True))
        )

    def __repr__(self) -> str:
        return repr(list(self))


class _Reasons(Sequence[str]):
    """The messages of a batch's frames ("" where visible), each formatted when read:
    with random actions most frames of a vector env are not visible, and their
    messages are seldom read."""

    def __init__(self, extractor: FeatureExtractor, out: np.ndarray) -> None:
        self._extractor, self._out = extractor, out

    def __len__(self) -> int:
        return len(self._out)

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> list[str]: ...
    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        row = self._out[i]
        return "" if row[pipeline.OUT_STATUS] == pipeline.VISIBLE else self._extractor._reason(row)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return repr(list(self))


class FrameBatch:
    """The features of N frames in parts (:meth:`FeatureExtractor.frame_batch`):
    :meth:`run` computes frames ``part`` (a slice of :attr:`count`) in one compiled
    call, :meth:`result` gathers them into a :class:`FeatureBatch`. :meth:`kernel_args`
    are the compiled loop's arguments for a part (``pipeline.batch_frames``'s), for a
    caller that runs it inside its own compiled loop."""

    def __init__(
        self,
        extractor: FeatureExtractor,
        images: np.ndarray,
        kind: int,
        options: tuple[np.ndarray, np.ndarray],
        la_s: np.ndarray,
        max_points: int,
        alone: Callable[[np.ndarray], PathFeatures],
    ) -> None:
        n = len(images)
        self.count = n
        self.images, self.kind = images, kind
        self._extractor, self._options, self._la_s = extractor, options, la_s
        self._alone = alone  # one frame's features, with these options
        self._out = np.empty((n, pipeline.N_OUT))
        self._la_out = np.empty((n, la_s.size))
        self._pts = np.zeros((n, max_points, 2))
        self._npts = np.zeros(n, np.int64)

    def kernel_args(self, part: slice) -> tuple[object, ...]:
        """Every argument of ``pipeline.batch_frames`` for frames ``part`` but the
        images, which come first: (kind, tables..., options..., look-ahead, outputs...)."""
        iopts, fopts = self._options
        outputs = (self._out[part], self._la_out[part], self._pts[part], self._npts[part])
        return (self.kind, *self._extractor._kernel_tables, iopts, fopts, self._la_s, *outputs)

    def run(self, part: slice) -> None:
        """The features of frames ``part``."""
        images = self.images[part]
        if self.kind == 2:  # the flat field first (uneven light), as __call__ does
            ex, rgb = self._extractor, images.shape[3] == 3
            images = np.stack(
                [
                    flat_field(
                        kernels.blurred_gray(im) if rgb else kernels.blurred(im[:, :, 0]),
                        ex.closing_kernel,
                    )
                    for im in images
                ]
            )[..., None]
        pipeline.batch_frames(images, *self.kernel_args(part))

    def result(self) -> FeatureBatch:
        """The :class:`FeatureBatch` of the frames (after :meth:`run` of all of them)."""
        out, npts, cap = self._out, self._npts, self._pts.shape[1]
        # more points than kept: those frames alone, now (the caller may reuse images)
        alone = {int(i): self._alone(self.images[i]).points for i in np.nonzero(npts > cap)[0]}
        visible = out[:, pipeline.OUT_STATUS] == pipeline.VISIBLE
        return FeatureBatch(
            Z=out[:, pipeline.OUT_Z],
            theta_r=out[:, pipeline.OUT_THETA],
            curvature=out[:, pipeline.OUT_CURVATURE],
            visible=visible,
            confidence=np.where(visible, out[:, pipeline.OUT_CONFIDENCE], 0.0),
            points=_Points(self._pts, npts, alone),
            lookahead_s=self._la_s,
            lookahead_curvature=self._la_out,
            reasons=_Reasons(self._extractor, out),
        )


def _half_sample(n: int) -> np.ndarray:
    """Indices [px] a nearest-neighbour resize of n pixels to max(n // 2, 1) keeps
    (OpenCV's rule: floor(i * n / m))."""
    m = max(n // 2, 1)
    return np.floor(np.arange(m) * (n / m)).astype(np.int64)


@functools.lru_cache(maxsize=16)
def _extractor_cached(
    width: int, height: int, g_bytes: bytes, view_window: tuple[float, float] | None
) -> FeatureExtractor:
    g = np.frombuffer(g_bytes, dtype=np.float64).reshape(3, 3)
    return FeatureExtractor(Camera(width, height, g.copy()), view_window=view_window)


# The extractors last used, by camera object and window tuple: an env calls with the
# same camera every frame, and the key above (the homography's bytes) costs ~5 us.
# The entry holds the camera, so its id is not reused while the entry lives.
_RECENT: dict[tuple[int, tuple[float, float] | None], tuple[Camera, FeatureExtractor]] = {}


def _extractor(owner: str, camera: Camera, window: object) -> FeatureExtractor:
    key = (id(camera), window) if window is None or type(window) is tuple else None
    if key is not None:
        hit = _RECENT.get(key)  # type: ignore[arg-type]
        if hit is not None and hit[0] is camera:
            return hit[1]
    if not isinstance(camera, Camera):
        raise TypeError(
            f"camera must be a vpf_gym.vision.camera.Camera, got {type(camera).__name__}"
        )
    ex = _extractor_cached(
        camera.width,
        camera.height,
        np.ascontiguousarray(camera.homography).tobytes(),
        check_view_window(owner, "window", window),
    )
    if key is not None:
        if len(_RECENT) >= 16:
            _RECENT.clear()
        _RECENT[key] = (camera, ex)  # type: ignore[index]
    return ex


def cached_extractor(
    camera: Camera, window: tuple[float, float] | None = PAPER_VIEW_WINDOW
) -> FeatureExtractor:
    """The default :class:`FeatureExtractor` of ``camera`` with view window ``window``
    [m, rad], the one :func:`extract` and :func:`extract_batch` use (cached per camera
    and window)."""
    return _extractor("cached_extractor", camera, window)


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
    ex = _extractor("extract", camera, window)
    return ex(image, lookahead=lookahead, lookahead_step=lookahead_step, method=method)


def extract_batch(
    images: np.ndarray,
    camera: Camera,
    *,
    lookahead: int = 0,
    lookahead_step: float = 0.05,
    method: Method = "lsq",
    window: tuple[float, float] | None = PAPER_VIEW_WINDOW,
    num_threads: int | None = 1,
) -> FeatureBatch:
    """Path features of N images at once: :func:`extract`'s of each, as arrays.

    ``images`` uint8 (N, H, W, 3) RGB or (N, H, W) / (N, H, W, 1) grey; the other
    options are :func:`extract`'s; ``num_threads`` [-] threads the frames are split
    over (1: the calling thread, None: one per CPU). Row i of the result equals
    ``extract(images[i], camera, ...)`` to the last bit, for any ``num_threads``
    (:meth:`FeatureExtractor.batch`).
    """
    ex = _extractor("extract_batch", camera, window)
    return ex.batch(
        images,
        lookahead=lookahead,
        lookahead_step=lookahead_step,
        method=method,
        num_threads=num_threads,
    )
