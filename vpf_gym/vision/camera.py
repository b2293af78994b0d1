"""Pinhole camera over a flat floor: the ground <-> image homography.

Frames and conventions (shared by the simulated and the real robot):

* Robot frame {R}: origin at P on the floor, x forward, y left, z up, metres.
* Image: OpenCV pixel convention, integer coordinates at pixel centres, u to the right,
  v down; the image spans [-0.5, width - 0.5] x [-0.5, height - 0.5].
* The floor is the plane z = 0 of {R}; a ground point (x, y) maps to the image through
  a 3x3 homography ``G``: ``[u, v, 1]^T ~ G [x, y, 1]^T``.

The paper's *horizon* is the ground line seen by the image's centre row; ``H`` is its
distance ahead of P (about 0.25 m for the paper's pose) and follows from the pose or
the calibration, it is not a free parameter. ``Z`` of a ground point is ``-y`` (eq 4:
``P_r = P + H x_R - Z y_R``), so Z > 0 is to the robot's right.

This module depends on NumPy and OpenCV only (no pymunk): the real robot reuses it
with a homography from a checkerboard calibration.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from vpf_gym.config import CameraConfig


def intrinsic_matrix(width: int, height: int, hfov: float) -> np.ndarray:
    """3x3 pinhole matrix K for square pixels and a centred principal point.

    ``hfov`` [rad] is the full horizontal field of view across the ``width`` [px].
    """
    fx = (width / 2.0) / math.tan(hfov / 2.0)
    return np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def pose_rotation(tilt: float) -> np.ndarray:
    """Rotation whose rows are the camera axes (x right, y down, z optical) in {R}.

    The optical axis points forward and ``tilt`` [rad] below the horizontal.
    """
    s, c = math.sin(tilt), math.cos(tilt)
    optical = np.array([c, 0.0, -s])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(optical, right)
    return np.vstack([right, down, optical])


@dataclass(frozen=True)
class Camera:
    """A camera looking at the floor, described by its ground-to-image homography.

    Build it from a pose (:meth:`from_config`) for the simulation, or from a calibrated
    homography (:meth:`from_homography`, :meth:`load`) for the real robot. All derived
    quantities (``H``, field-of-view limits, footprint) come from the homography, so
    both kinds behave the same.
    """

    width: int  # [px]
    height: int  # [px]
    homography: np.ndarray  # 3x3, ground (x, y) [m] in {R} -> pixel (u, v)

    def __post_init__(self) -> None:
        g = np.asarray(self.homography, dtype=np.float64)
        if g.shape != (3, 3) or not np.all(np.isfinite(g)):
            raise ValueError(f"Camera.homography must be a finite 3x3 matrix, got {g!r}")
        if abs(np.linalg.det(g)) < 1e-12:
            raise ValueError("Camera.homography is singular")
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 2:
                raise ValueError(f"Camera.{name} must be an int >= 2 px, got {value!r}")
        g = g / g[2, 2] if abs(g[2, 2]) > 1e-12 else g
        g.setflags(write=False)
        object.__setattr__(self, "homography", g)
        inv = np.linalg.inv(g)
        inv.setflags(write=False)
        object.__setattr__(self, "_inverse", inv)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_config(cls, config: CameraConfig | None = None) -> Camera:
        """The ideal pinhole camera of a :class:`~vpf_gym.config.CameraConfig`."""
        cfg = config or CameraConfig()
        k = intrinsic_matrix(cfg.width, cfg.height, cfg.hfov)
        rot = pose_rotation(cfg.tilt)
        t = np.array([cfg.x, cfg.y, cfg.z])
        # [u v 1] ~ K (R [x y 0]^T - R t) = K [r1 r2 -R t] [x y 1]^T
        g = k @ np.column_stack([rot[:, 0], rot[:, 1], -rot @ t])
        return cls(cfg.width, cfg.height, g)

    @classmethod
    def from_homography(cls, homography: np.ndarray, width: int, height: int) -> Camera:
        """A camera known only through a calibrated ground-to-image homography."""
        return cls(int(width), int(height), np.asarray(homography, dtype=np.float64))

    def resized(self, width: int, height: int) -> Camera:
        """The same camera seen at another image size (pixel-centre convention kept)."""
        sx, sy = width / self.width, height / self.height
        scale = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])
        return Camera(int(width), int(height), scale @ self.homography)

    # ----------------------------------------------------------------- mappings
    @property
    def inverse(self) -> np.ndarray:
        """3x3 image-to-ground homography."""
        return self._inverse  # type: ignore[attr-defined]

    def ground_to_image(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) ground points [m] in {R} to (N, 2) pixel coordinates."""
        return _apply(self.homography, points)

    def image_to_ground(self, pixels: np.ndarray) -> np.ndarray:
        """Map (N, 2) pixel coordinates (u, v) to (N, 2) ground points [m] in {R}."""
        return _apply(self.inverse, pixels)

    # ----------------------------------------------------------------- derived geometry
    @property
    def horizon_row(self) -> float:
        """Image row of the horizon line: the centre row [px]."""
        return (self.height - 1) / 2.0

    @cached_property
    def centre(self) -> np.ndarray:
        """Ground point [m] seen by the image centre."""
        return self.image_to_ground(np.array([[(self.width - 1) / 2.0, self.horizon_row]]))[0]

    @cached_property
    def H(self) -> float:
        """Distance [m] from P to the horizon line along x_R."""
        return float(self.centre[0])

    @cached_property
    def horizon_y_range(self) -> tuple[float, float]:
        """Lateral extent (y_min, y_max) [m] of the horizon line inside the image."""
        ends = self.image_to_ground(
            np.array([[-0.5, self.horizon_row], [self.width - 0.5, self.horizon_row]])
        )
        return float(ends[:, 1].min()), float(ends[:, 1].max())

    @cached_property
    def z_limits(self) -> tuple[float, float]:
        """Range (Z_min, Z_max) [m] of Z visible on the horizon line (Z = -y)."""
        y_min, y_max = self.horizon_y_range
        return -y_max, -y_min

    @cached_property
    def footprint(self) -> np.ndarray:
        """(4, 2) ground polygon [m] seen by the image corners (top-left, clockwise)."""
        w, h = self.width - 0.5, self.height - 0.5
        return self.image_to_ground(np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]]))

    # ----------------------------------------------------------------- calibration I/O
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``width``, ``height`` and ``homography`` to a ``.json`` or ``.yaml`` file."""
        path = os.fspath(path)
        if path.endswith((".yaml", ".yml")):
            fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
            fs.write("width", int(self.width))
            fs.write("height", int(self.height))
            fs.write("homography", np.asarray(self.homography))
            fs.release()
        elif path.endswith(".json"):
            with open(path, "w", encoding="utf-8") as f:
                json.dump(
                    {
                        "width": int(self.width),
                        "height": int(self.height),
                        "homography": np.asarray(self.homography).tolist(),
                    },
                    f,
                    indent=2,
                )
        else:
            raise ValueError(f"calibration file must end in .json, .yaml or .yml, got {path!r}")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Camera:
        """Read a calibration file written by :meth:`save` (or ``vpf-gym calibrate``)."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"calibration file not found: {path}")
        if path.endswith((".yaml", ".yml")):
            fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
            try:
                g = fs.getNode("homography").mat()
                width, height = fs.getNode("width").real(), fs.getNode("height").real()
            finally:
                fs.release()
            if g is None:
                raise ValueError(f"{path}: no 'homography' matrix in the file")
        elif path.endswith(".json"):
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            missing = {"width", "height", "homography"} - set(data)
            if missing:
                raise ValueError(f"{path}: missing key(s) {sorted(missing)}")
            g, width, height = np.array(data["homography"], float), data["width"], data["height"]
        else:
            raise ValueError(f"calibration file must end in .json, .yaml or .yml, got {path!r}")
        return cls(int(width), int(height), np.asarray(g, dtype=np.float64))


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {pts.shape}")
    hom = pts @ matrix[:, :2].T + matrix[:, 2]
    return hom[:, :2] / hom[:, 2:3]
