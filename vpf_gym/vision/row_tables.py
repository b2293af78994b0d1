"""Per-camera row tables: the image -> ground homography precomputed row by row.

Each image row v has constant v terms in the homography's numerators and denominator,
so back-projecting a pixel (u, v) to the ground point (x, y) [m] in {R} costs a few
multiplies in u (``kernels.dark_runs``). The tables also hold what the tape's runs are
checked against: the expected tape width and the ground size of a pixel per row, and
the rows straddling the horizon. Built once per camera and tape width
(:func:`row_tables`, cached).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from vpf_gym.vision.camera import Camera

__all__ = ["RowTables", "row_tables"]


@dataclasses.dataclass(frozen=True)
class RowTables:
    """Per-camera constants, computed once (:func:`row_tables`)."""

    expected_width: np.ndarray  # (H,) [px] tape width across a row for a path along x
    metres_per_px: np.ndarray  # (H,) [m] ground width of one pixel on each row (centre)
    horizon_rows: tuple[int, ...]  # rows straddling the horizon row
    inv_u: np.ndarray  # (3,) image -> ground homography, u column
    row_x: np.ndarray  # (H,) v and constant terms of the x numerator per row
    row_y: np.ndarray  # (H,) same for the y numerator
    row_d: np.ndarray  # (H,) same for the denominator
    weight: np.ndarray  # (H,) [1/m^2] fit weight of a centre on each row
    affine_rows: bool  # the image -> ground denominator does not depend on u (no roll)
    row_x_ground: np.ndarray  # (H,) [m] ground x of each row when affine_rows
    row_inv_d: np.ndarray  # (H,) 1 / denominator per row when affine_rows
    y_range: tuple[float, float]  # [m] lateral extent of the horizon line in the image
    H: float  # [m] distance of the horizon line ahead of P
    # (H, 8) the per-row columns above for the compiled runs (one argument, not eight):
    # expected_width, metres_per_px, weight, row_x, row_y, row_d, row_x_ground, row_inv_d
    packed: np.ndarray


@functools.lru_cache(maxsize=16)
def _row_tables_cached(width: int, height: int, g_bytes: bytes, line_width: float) -> RowTables:
    g = np.frombuffer(g_bytes, dtype=np.float64).reshape(3, 3)
    return _build_row_tables(Camera(width, height, g), line_width)


def row_tables(camera: Camera, line_width: float) -> RowTables:
    """The tables of ``camera`` for a tape ``line_width`` [m] wide (cached per camera)."""
    return _row_tables_cached(
        camera.width, camera.height, np.ascontiguousarray(camera.homography).tobytes(), line_width
    )


def _build_row_tables(camera: Camera, line_width: float) -> RowTables:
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
    expected = line_width / mpp
    packed = np.column_stack([expected, mpp, weight, row_x, row_y, row_d, row_x_ground, row_inv_d])
    inv_u = inv[:, 0].copy()
    for arr in (mpp, row_x, row_y, row_d, weight, row_inv_d, row_x_ground, expected, packed, inv_u):
        arr.setflags(write=False)
    return RowTables(
        expected_width=expected,
        metres_per_px=mpp,
        horizon_rows=(rows[0], rows[-1]),
        inv_u=inv_u,
        row_x=row_x,
        row_y=row_y,
        row_d=row_d,
        weight=weight,
        affine_rows=bool(affine),
        row_x_ground=row_x_ground,
        row_inv_d=row_inv_d,
        y_range=camera.horizon_y_range,
        H=camera.H,
        packed=packed,
    )
