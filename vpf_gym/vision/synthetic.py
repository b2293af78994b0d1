"""Synthetic camera images of tape drawn on a flat floor, for tests and benchmarks.

The picture is made the way the simulated env makes its own: the tape is drawn top-down
on a light floor raster in ground coordinates (robot frame {R}, x forward, y left, [m]),
then one ``cv2.warpPerspective`` through the camera's ground-to-image homography
composed with the raster's metre-to-texel map gives the camera image. The vision tests
use it so that they do not depend on the env, and so that the geometry (a line at a
known offset and angle, a circle of known radius) is exact by construction.
"""

from __future__ import annotations

import cv2
import numpy as np

from vpf_gym.vision.camera import Camera

FLOOR_GRAY = 200  # [grey level] light floor
TAPE_GRAY = 40  # [grey level] dark tape
_SHIFT = 4  # cv2 drawing sub-texel bits (1/16 texel)


def render_polyline(
    camera: Camera,
    points: np.ndarray,
    *,
    line_width: float = 0.019,
    resolution: float = 0.001,
    floor: int = FLOOR_GRAY,
    tape: int = TAPE_GRAY,
    extra: list[np.ndarray] | None = None,
) -> np.ndarray:
    """Grey uint8 camera image of a tape polyline given in the robot frame.

    ``points`` (N, 2) [m] are ground points in {R}; ``line_width`` [m] is the tape width;
    ``resolution`` [m/texel] is the raster's texel size (finer than the image's ground
    pixels, which are 1.7-4 mm for the default camera). ``extra`` are more polylines
    (stray marks) drawn with the same width.
    """
    fp = camera.footprint
    lo = fp.min(axis=0) - 0.05
    hi = fp.max(axis=0) + 0.05
    cols = int(np.ceil((hi[1] - lo[1]) / resolution))
    rows = int(np.ceil((hi[0] - lo[0]) / resolution))
    # Raster: column grows with -y (left of the image is +y), row grows with -x (far at top).
    ground_to_texel = np.array(
        [
            [0.0, -1.0 / resolution, hi[1] / resolution],
            [-1.0 / resolution, 0.0, hi[0] / resolution],
            [0.0, 0.0, 1.0],
        ]
    )
    raster = np.full((rows, cols), floor, np.uint8)
    thickness = max(1, round(line_width / resolution))
    for poly in [points, *(extra or [])]:
        pts = np.asarray(poly, float) @ ground_to_texel[:2, :2].T + ground_to_texel[:2, 2]
        cv2.polylines(
            raster,
            [np.round(pts * (1 << _SHIFT)).astype(np.int32)],
            False,
            int(tape),
            thickness,
            cv2.LINE_AA,
            _SHIFT,
        )
    image_to_texel = ground_to_texel @ camera.inverse
    return cv2.warpPerspective(
        raster,
        image_to_texel,
        (camera.width, camera.height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=int(floor),
    )


def line_points(
    Z: float, theta_r: float, *, H: float = 0.25, length: float = 1.5, step: float = 0.005
) -> np.ndarray:
    """Ground points of a straight path crossing x = H at Z [m] with angle theta_r [rad].

    Sign conventions as in :mod:`vpf_gym.vision.features`: the crossing is (H, -Z) and
    the direction away from the robot is (cos theta_r, -sin theta_r).
    """
    s = np.arange(-length / 2, length / 2 + step / 2, step)
    return np.column_stack([H + s * np.cos(theta_r), -Z - s * np.sin(theta_r)])


def arc_points(
    Z: float,
    theta_r: float,
    curvature: float,
    *,
    H: float = 0.25,
    length: float = 1.5,
    step: float = 0.003,
) -> np.ndarray:
    """Ground points of a constant-curvature path through (H, -Z) with heading -theta_r.

    ``curvature`` [1/m] > 0 bends left (towards +y) travelling away from the robot.
    The arc is sampled over ``length`` [m] centred on the crossing.
    """
    s = np.arange(-length / 2, length / 2 + step / 2, step)
    psi0 = -theta_r
    if abs(curvature) < 1e-9:
        return line_points(Z, theta_r, H=H, length=length, step=step)
    psi = psi0 + curvature * s
    x = H + (np.sin(psi) - np.sin(psi0)) / curvature
    y = -Z - (np.cos(psi) - np.cos(psi0)) / curvature
    return np.column_stack([x, y])
