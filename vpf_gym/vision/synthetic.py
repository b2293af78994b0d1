"""Synthetic camera images of tape drawn on a flat floor, for tests and benchmarks.

The picture is made with the simulated env's own machinery (:mod:`vpf_gym.vision.raster`):
the tape is drawn top-down on a light floor raster in ground coordinates (robot frame
{R}, x forward, y left, [m]), then one ``cv2.warpPerspective`` through the camera's
ground-to-image homography composed with the raster's metre-to-texel map gives the
camera image. The vision tests use it so that they do not depend on the env, and so
that the geometry (a line at a known offset and angle, a circle of known radius) is
exact by construction.
"""

from __future__ import annotations

import numpy as np

from vpf_gym.vision.camera import Camera
from vpf_gym.vision.raster import TexelMap, camera_view, draw_polyline

FLOOR_GRAY = 200  # [grey level] light floor
TAPE_GRAY = 40  # [grey level] dark tape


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
    texels = TexelMap.forward_view(hi[0], hi[1], resolution)
    raster = np.full((rows, cols), floor, np.uint8)
    for poly in [points, *(extra or [])]:
        draw_polyline(raster, texels, poly, line_width, int(tape))
    return camera_view(raster, texels.image_to_texel(camera), camera, int(floor))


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
