"""Top-down rasters of the floor plane and a camera's view of them (one implementation).

A raster is a uint8 image (grey or RGB) of a rectangle of the floor plane at
``resolution`` metres per texel; its :class:`TexelMap` is the affine map from plane
coordinates (x, y) [m] to texel (col, row). Tape is drawn on it with
:func:`draw_polyline`, anti-aliased at 1/16 texel precision, and a camera image is one
``cv2.warpPerspective`` of it (:func:`camera_view`): the composition
texel <- plane <- robot <- image of the texel map, the robot pose on the plane and the
camera's inverse (ground-to-image) homography (:meth:`TexelMap.image_to_texel`), passed
with ``WARP_INVERSE_MAP`` so OpenCV inverts nothing.

The plane is the world for the env's floor (``vpf_gym.envs.ground.Floor``, a pose per
image) or the robot frame {R} itself for synthetic test images
(:func:`vpf_gym.vision.synthetic.render_polyline`, no pose).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from vpf_gym.vision.camera import Camera

__all__ = ["SUBPIXEL_BITS", "TexelMap", "camera_view", "draw_polyline"]

SUBPIXEL_BITS = 4  # cv2 drawing shift: 1/16 texel precision

Color = int | tuple[int, int, int]  # a grey level or an RGB triple [0..255]


@dataclasses.dataclass(frozen=True)
class TexelMap:
    """The map from plane points (x, y) [m] to raster texels (col, row), 3x3 affine."""

    matrix: np.ndarray  # 3x3, plane (x, y) [m] -> texel (col, row)
    resolution: float  # [m/texel]

    @classmethod
    def map_view(cls, x_min: float, y_max: float, resolution: float) -> TexelMap:
        """A top-down map: columns along +x from ``x_min``, rows along -y from ``y_max``."""
        return cls(
            np.array(
                [
                    [1.0 / resolution, 0.0, -x_min / resolution],
                    [0.0, -1.0 / resolution, y_max / resolution],
                    [0.0, 0.0, 1.0],
                ]
            ),
            resolution,
        )

    @classmethod
    def forward_view(cls, x_max: float, y_max: float, resolution: float) -> TexelMap:
        """The ground ahead as the camera sees it: columns along -y, rows along -x."""
        return cls(
            np.array(
                [
                    [0.0, -1.0 / resolution, y_max / resolution],
                    [-1.0 / resolution, 0.0, x_max / resolution],
                    [0.0, 0.0, 1.0],
                ]
            ),
            resolution,
        )

    def to_texel(self, xy: np.ndarray) -> np.ndarray:
        """Plane points (N, 2) [m] -> texel coordinates (N, 2)."""
        m = self.matrix
        return np.asarray(xy, dtype=float) @ m[:2, :2].T + m[:2, 2]

    def image_to_texel(
        self, camera: Camera, pose: tuple[float, float, float] | None = None
    ) -> np.ndarray:
        """3x3 map from camera pixels to texels, for a robot at ``pose`` on the plane.

        ``pose`` (x [m], y [m], heading [rad]) places the robot frame {R} on the plane;
        ``None``: the plane is {R} itself.
        """
        if pose is None:
            return self.matrix @ camera.inverse
        x, y, theta = pose
        c, s = np.cos(theta), np.sin(theta)
        robot_to_plane = np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])
        return self.matrix @ robot_to_plane @ camera.inverse


def draw_polyline(
    raster: np.ndarray, texels: TexelMap, xy: np.ndarray, line_width: float, color: Color
) -> None:
    """Draw an open polyline of plane points ``xy`` (N, 2) [m] on ``raster`` in place.

    ``line_width`` [m] is rounded to whole texels (at least one); the vertices keep
    1/16 texel precision and the line is anti-aliased.
    """
    pts = texels.to_texel(xy)
    cv2.polylines(
        raster,
        [np.round(pts * (1 << SUBPIXEL_BITS)).astype(np.int32)],
        isClosed=False,
        color=color,
        thickness=max(1, round(line_width / texels.resolution)),
        lineType=cv2.LINE_AA,
        shift=SUBPIXEL_BITS,
    )


def camera_view(
    raster: np.ndarray, image_to_texel: np.ndarray, camera: Camera, border: Color
) -> np.ndarray:
    """The camera image of ``raster`` (bilinear), ``border`` beyond the raster's edge.

    ``image_to_texel`` is :meth:`TexelMap.image_to_texel`; the image has the raster's
    channels at the camera's size.
    """
    return cv2.warpPerspective(
        raster,
        image_to_texel,
        (camera.width, camera.height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border,
    )
