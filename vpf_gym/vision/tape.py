"""The image front end: grey image, tape / floor grey levels, and the tape's dark runs.

Steps 1 and 2 of :mod:`vpf_gym.vision.features`: the blurred grey image
(:func:`blurred_gray`), the grey levels of tape and floor from a global Otsu split
(:func:`gray_levels`; :func:`flat_field` first evens out uneven light), then every row's
dark runs with their sub-pixel centres from the tape's coverage, their 8-connected
components, and their ground points through the camera's
:mod:`~vpf_gym.vision.row_tables` (:func:`tape_runs`). The pixel and run loops are
compiled (:mod:`~vpf_gym.vision.kernels`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vpf_gym.vision import kernels
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.row_tables import RowTables

__all__ = [
    "blurred_gray",
    "checked_image",
    "coverage_table",
    "flat_field",
    "gray_levels",
    "tape_runs",
]

_LEVELS = np.arange(256, dtype=np.float32)  # the uint8 grey levels
_LEVELS.setflags(write=False)


def checked_image(image: np.ndarray, cam: Camera) -> tuple[np.ndarray, bool]:
    """(C-contiguous uint8 (H, W) or (H, W, 3) image, is RGB): ``image`` checked against
    the camera (uint8, HxW / HxWx1 grey or HxWx3 RGB, the camera's size)."""
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"image must have dtype uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"image must be HxW or HxWx1 grey or HxWx3 RGB, got shape {image.shape}")
    if image.shape[:2] != (cam.height, cam.width):
        raise ValueError(
            f"image is {image.shape[0]}x{image.shape[1]} (HxW) but the camera "
            f"is {cam.height}x{cam.width}; use camera.resized(...)"
        )
    return np.ascontiguousarray(image), image.ndim == 3


def blurred_gray(image: np.ndarray, cam: Camera) -> np.ndarray:
    """The image in grey, blurred 3x3 (noise), uint8; checked against the camera.

    The same as ``cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), (3, 3), 0)``
    to the last bit, in one compiled pass (:mod:`~vpf_gym.vision.kernels`).
    """
    image, rgb = checked_image(image, cam)
    return kernels.blurred_gray(image) if rgb else kernels.blurred(image)


def flat_field(g: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The image divided by its floor, so that uneven light becomes a uniform floor.

    The floor is seen through a grey closing with ``kernel`` (wider than the tape, which
    vanishes from it); the result has the floor at grey level 200.
    """
    background = cv2.blur(
        cv2.morphologyEx(g, cv2.MORPH_CLOSE, kernel), (kernel.shape[1], kernel.shape[0])
    )
    return cv2.divide(g, np.maximum(background, 1), scale=200.0)


def gray_levels(
    g: np.ndarray, sample_rows: np.ndarray, sample_cols: np.ndarray
) -> tuple[float, float, float, float, int] | None:
    """Otsu split of the grey image: (tape, floor, separation, dark share, threshold).

    tape and floor are the class means [grey level]; separation [-] is their difference
    over the pooled within-class standard deviation; dark pixels are g <= threshold.
    Otsu's threshold comes from the pixels at ``sample_rows`` x ``sample_cols`` (every
    other one: a quarter of the histogram work, the same threshold to a grey level or
    two); the class statistics from every pixel (exact integer sums).
    """
    thr, n0, s0, q0, s, q = kernels.threshold_and_sums(g, sample_rows, sample_cols)
    n = g.size
    if n0 == 0 or n0 == n:
        return None
    mu, var = _mean_var(s, q, n)
    m0, v0 = _mean_var(s0, q0, n0)
    n1 = n - n0
    m1 = (n * mu - n0 * m0) / n1
    # Second moments add up: n E[x^2] = n0 E0[x^2] + n1 E1[x^2].
    v1 = max((n * (var + mu * mu) - n0 * (v0 + m0 * m0)) / n1 - m1 * m1, 0.0)
    within = max((n0 * v0 + n1 * v1) / n, 0.25)  # floor: quantisation of uint8 levels
    return m0, m1, (m1 - m0) / math.sqrt(within), n0 / n, thr


def _mean_var(total: int, squares: int, n: int) -> tuple[float, float]:
    """Mean and variance [grey level, squared] of n pixels from their sums, as
    cv2.meanStdDev computes them (the variance is its standard deviation squared)."""
    scale = 1.0 / n
    mean = total * scale
    sd = math.sqrt(max(squares * scale - mean * mean, 0.0))
    return mean, sd * sd


def coverage_table(tape: float, floor: float) -> np.ndarray:
    """float32 coverage (floor - grey) / (floor - tape), clipped to [0, 1], per grey level."""
    lut = (floor - _LEVELS) * (1.0 / (floor - tape))
    np.minimum(np.maximum(lut, 0.0, out=lut), 1.0, out=lut)  # np.clip is slower here
    return lut


def tape_runs(
    g: np.ndarray, thr: int, tape: float, floor: float, tb: RowTables, line_width: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Dark runs of plausible tape width, in image order (:func:`kernels.dark_runs`).

    Returns floats (K, 4): centre u [px], ground x and y [m], fit weight; and ints
    (K, 4): row, component id, the first and the last run of its component; None when
    no run is kept.
    """
    floats, ints = kernels.dark_runs(
        g, thr, coverage_table(tape, floor), tb.packed, tb.inv_u, tb.affine_rows, line_width
    )
    return (floats, ints) if len(floats) else None
