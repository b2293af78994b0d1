"""Floor calibration: a checkerboard lying on the floor -> the ground-to-image homography.

Procedure (``vpf-gym calibrate``, details in ``docs/real_robot.md``):

1. Print a checkerboard with ``cols x rows`` *inner* corners (cols != rows, so its
   orientation is unambiguous up to a half turn) and squares of ``square`` [m].
2. Lay it flat on the floor in front of the robot, its edges parallel to the robot's
   axes, and measure the ground position (x forward, y left, metres, robot frame {R}
   with origin P on the floor under the wheel axle's centre) of the **centre of its
   inner-corner grid**. The centre does not change under a half turn of the board, so
   the detector's corner order cannot flip the result.
3. Take one or more images (the board may be moved between images; give each its
   centre). Corners are found with ``cv2.findChessboardCorners`` and refined to
   sub-pixel accuracy; each is paired with its ground point; the homography ground ->
   image is fitted to all pairs with ``cv2.findHomography(..., cv2.RANSAC)``.
4. The fit is reported with its RMS and maximum reprojection error [px] and saved
   with :meth:`Camera.save`; ``H``, the field-of-view limits and the footprint then
   follow from the homography (:class:`~vpf_gym.vision.camera.Camera`).

Which grid axis is "forward" and the signs are read off the image: for a camera that
looks forward without roll, farther ground points are higher in the image (smaller v)
and points further left are further left (smaller u).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vpf_gym.vision.camera import Camera

logger = logging.getLogger(__name__)


class CalibrationError(ValueError):
    """No usable checkerboard, or a fit too poor to trust."""


@dataclass(frozen=True)
class Board:
    """A checkerboard: inner corners per row (``cols``) and per column (``rows``)."""

    cols: int
    rows: int
    square: float  # [m] side of one square

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3 or self.cols == self.rows:
            raise ValueError(
                f"board needs >= 3 inner corners each way and cols != rows, "
                f"got {self.cols}x{self.rows}"
            )
        if not 0.001 <= self.square <= 0.5:
            raise ValueError(f"board square must be in [0.001, 0.5] m, got {self.square}")


@dataclass(frozen=True)
class Calibration:
    """The result: the camera and how well it fits the corners."""

    camera: Camera
    rms_error: float  # [px] RMS reprojection error over the RANSAC inliers
    max_error: float  # [px] largest inlier reprojection error
    inliers: int
    points: int

    def summary(self) -> str:
        z_lo, z_hi = self.camera.z_limits
        return (
            f"{self.inliers}/{self.points} corners used, reprojection error RMS "
            f"{self.rms_error:.3f} px, max {self.max_error:.3f} px; H = "
            f"{self.camera.H:.4f} m, Z limits on the horizon [{z_lo:.3f}, {z_hi:.3f}] m"
        )


def find_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """Sub-pixel inner corners, (rows, cols, 2) [px] in detector order, or None."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows), flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
    return corners.reshape(board.rows, board.cols, 2).astype(np.float64)


def ground_points(corners: np.ndarray, board: Board, centre: tuple[float, float]) -> np.ndarray:
    """Ground points (rows, cols, 2) [m] in {R} of detected corners (see module doc)."""
    rows, cols = corners.shape[:2]
    along_col = corners[-1, 0] - corners[0, 0]  # image direction of increasing row index
    along_row = corners[0, -1] - corners[0, 0]  # image direction of increasing col index
    r = np.arange(rows)[:, None] - (rows - 1) / 2.0
    c = np.arange(cols)[None, :] - (cols - 1) / 2.0
    # the grid axis that runs more vertically in the image is the forward (x) one
    if abs(along_col[1]) >= abs(along_row[1]):
        sx = -math.copysign(1.0, along_col[1])  # up in the image (v decreasing) = forward
        sy = -math.copysign(1.0, along_row[0])  # left in the image (u decreasing) = +y
        x = centre[0] + sx * r * board.square + 0 * c
        y = centre[1] + sy * c * board.square + 0 * r
    else:
        sx = -math.copysign(1.0, along_row[1])
        sy = -math.copysign(1.0, along_col[0])
        x = centre[0] + sx * c * board.square + 0 * r
        y = centre[1] + sy * r * board.square + 0 * c
    return np.stack([x, y], axis=-1)


def calibrate(
    images: Sequence[np.ndarray],
    centres: Sequence[tuple[float, float]],
    board: Board,
    ransac_threshold: float = 2.0,
    max_rms: float = 2.0,
) -> Calibration:
    """Fit the ground-to-image homography from checkerboard images.

    ``centres`` [m] are the ground positions of each image's grid centre in {R}.
    Raises :class:`CalibrationError` if no board is found in any image, or if the RMS
    reprojection error exceeds ``max_rms`` [px].
    """
    if len(images) != len(centres):
        raise ValueError(
            f"need one board centre per image, got {len(images)} images and {len(centres)} centres"
        )
    if not images:
        raise ValueError("need at least one image")
    shape = images[0].shape[:2]
    img_pts, gnd_pts = [], []
    for k, (image, centre) in enumerate(zip(images, centres, strict=True)):
        if image.shape[:2] != shape:
            raise ValueError(
                f"image {k} is {image.shape[1]}x{image.shape[0]}, the first is "
                f"{shape[1]}x{shape[0]}; all images must have one size"
            )
        corners = find_corners(image, board)
        if corners is None:
            logger.warning("image %d: no %dx%d checkerboard found", k, board.cols, board.rows)
            continue
        img_pts.append(corners.reshape(-1, 2))
        gnd_pts.append(ground_points(corners, board, centre).reshape(-1, 2))
    if not img_pts:
        raise CalibrationError(
            f"no {board.cols}x{board.rows} checkerboard (inner corners) found in any image"
        )
    img = np.concatenate(img_pts)
    gnd = np.concatenate(gnd_pts)
    g, mask = cv2.findHomography(gnd, img, cv2.RANSAC, ransac_threshold)
    if g is None:
        raise CalibrationError("cv2.findHomography found no homography")
    inl = mask.ravel().astype(bool)
    camera = Camera.from_homography(g, shape[1], shape[0])
    err = np.linalg.norm(camera.ground_to_image(gnd[inl]) - img[inl], axis=1)
    result = Calibration(
        camera, float(np.sqrt(np.mean(err**2))), float(err.max()), int(inl.sum()), len(img)
    )
    if result.rms_error > max_rms:
        raise CalibrationError(
            f"reprojection error RMS {result.rms_error:.2f} px exceeds "
            f"{max_rms} px: check the board centre and that it lies flat"
        )
    return result


def render_board(
    camera: Camera, board: Board, centre: tuple[float, float], texel: float = 0.0005
) -> np.ndarray:
    """Synthetic RGB image of a board on a light floor seen by ``camera`` (for tests)."""
    n_x, n_y = board.rows + 1, board.cols + 1  # squares along x (forward) and y (left)
    margin = board.square  # white border around the squares, as on a printed board
    w_m, h_m = n_y * board.square + 2 * margin, n_x * board.square + 2 * margin
    cols, rows = round(w_m / texel), round(h_m / texel)
    u = (np.arange(cols) + 0.5) * texel - margin
    v = (np.arange(rows) + 0.5) * texel - margin
    iu = np.floor(u / board.square).astype(int)[None, :]
    iv = np.floor(v / board.square).astype(int)[:, None]
    inside = (iu >= 0) & (iu < n_y) & (iv >= 0) & (iv < n_x)
    dark = inside & ((iu + iv) % 2 == 0)
    raster = np.where(dark, 30, 225).astype(np.uint8)
    # texel (col, row) -> ground: row grows forward (+x), col grows to the right (-y)
    x0 = centre[0] - n_x * board.square / 2 - margin
    y0 = centre[1] + n_y * board.square / 2 + margin
    texel_to_ground = np.array(
        [[0.0, texel, x0 + 0.5 * texel], [-texel, 0.0, y0 - 0.5 * texel], [0.0, 0.0, 1.0]]
    )
    m = camera.homography @ texel_to_ground
    gray = cv2.warpPerspective(
        raster,
        m,
        (camera.width, camera.height),
        flags=cv2.INTER_AREA,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=200,
    )
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB)


# ---------------------------------------------------------------- command line
def _pair(text: str) -> tuple[float, float]:
    try:
        x, y = (float(p) for p in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from exc
    return x, y


def _pattern(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(p) for p in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS inner corners, got {text!r}") from exc
    return cols, rows


def register_cli(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``calibrate`` to the ``vpf-gym`` command (the lead's ``cli.py`` calls this)."""
    p = subparsers.add_parser(
        "calibrate",
        help="fit the floor homography from checkerboard images",
        description="Fit the ground-to-image homography from images of a checkerboard "
        "lying on the floor, report the reprojection error and save a "
        "calibration file for RealRobotEnv(calibration=...).",
    )
    p.add_argument("images", nargs="*", help="image files (PNG/JPG) of the board")
    p.add_argument(
        "--camera",
        type=int,
        default=None,
        help="grab one frame from this webcam index instead of reading files",
    )
    p.add_argument(
        "--pattern",
        type=_pattern,
        default=(7, 5),
        help="inner corners COLSxROWS (default 7x5; cols != rows)",
    )
    p.add_argument("--square", type=float, default=0.025, help="square side [m] (0.025)")
    p.add_argument(
        "--centre",
        type=_pair,
        action="append",
        required=True,
        help="X,Y [m] of the inner-corner grid centre in the robot frame "
        "(x forward, y left); once per image",
    )
    p.add_argument(
        "--size",
        type=_pattern,
        default=None,
        help="save for this image size WxH (the env's image size); default: the images' size",
    )
    p.add_argument("--out", required=True, help="calibration file (.yaml, .yml or .json)")
    p.add_argument(
        "--max-rms",
        type=float,
        default=2.0,
        help="fail above this RMS reprojection error [px] (2.0)",
    )
    p.set_defaults(func=_run_cli)
    return p


def _check_out(out: str) -> None:
    """Refuse an ``--out`` that cannot be written *before* the fit (which would be lost)."""
    if not out.endswith((".yaml", ".yml", ".json")):
        raise ValueError(f"--out must end in .yaml, .yml or .json, got {out!r}")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise ValueError(f"--out {out!r}: the folder {folder!r} does not exist; create it first")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"--out {out!r}: the folder {folder!r} is not writable")


def _run_cli(args: argparse.Namespace) -> int:
    _check_out(args.out)
    images = []
    if args.camera is not None:
        from vpf_gym.real.camera_source import WebcamSource

        with WebcamSource(args.camera) as cam:
            frame = cam.read(timeout=5.0)
        if frame is None:
            raise CalibrationError(f"camera {args.camera} delivered no frame within 5 s")
        images.append(frame.image)
    for path in args.images:
        bgr = cv2.imread(path)
        if bgr is None:
            raise CalibrationError(f"cannot read image {path!r}")
        images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    board = Board(args.pattern[0], args.pattern[1], args.square)
    result = calibrate(images, args.centre, board, max_rms=args.max_rms)
    camera = result.camera
    if args.size is not None:
        camera = camera.resized(*args.size)
    camera.save(args.out)
    print(result.summary())
    print(f"saved {camera.width}x{camera.height} calibration to {args.out}")
    return 0
