"""The image front end: grey image, tape / floor grey levels, and the tape's dark runs.

Steps 1 and 2 of :mod:`vpf_gym.vision.features`: the grey levels of tape and floor from
a global Otsu split (:func:`gray_levels`; :func:`flat_field` first evens out uneven light),
then every row's dark runs with their sub-pixel centres from the tape's coverage, and
their ground points through the camera's :mod:`~vpf_gym.vision.row_tables`
(:func:`tape_runs`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vpf_gym.vision.camera import Camera
from vpf_gym.vision.row_tables import RowTables, ground_centres

__all__ = ["flat_field", "gray_image", "gray_levels", "tape_runs"]

_LEVELS = np.arange(256, dtype=np.float32)  # the uint8 grey levels
_LEVELS.setflags(write=False)
_ARANGE = np.arange(1 << 16, dtype=np.intp)  # gather offsets (sliced, not rebuilt)
_ARANGE.setflags(write=False)


def _arange(n: int) -> np.ndarray:
    return _ARANGE[:n] if n <= _ARANGE.size else np.arange(n)


def _median(v: np.ndarray) -> float:
    """np.median of a 1-D float array without NaN, at a fraction of its cost."""
    v = np.sort(v)
    k = v.size // 2
    return float(v[k]) if v.size % 2 else float((v[k - 1] + v[k]) / 2.0)


def gray_image(image: np.ndarray, cam: Camera) -> np.ndarray:
    """The image as a contiguous grey uint8 array, checked against the camera."""
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"image must have dtype uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] == 3:
        gray = None
    else:
        raise ValueError(f"image must be HxW or HxWx1 grey or HxWx3 RGB, got shape {image.shape}")
    if image.shape[:2] != (cam.height, cam.width):
        raise ValueError(
            f"image is {image.shape[0]}x{image.shape[1]} (HxW) but the camera "
            f"is {cam.height}x{cam.width}; use camera.resized(...)"
        )
    if gray is None:
        gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(gray)


def flat_field(g: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The image divided by its floor, so that uneven light becomes a uniform floor.

    The floor is seen through a grey closing with ``kernel`` (wider than the tape, which
    vanishes from it); the result has the floor at grey level 200.
    """
    background = cv2.blur(
        cv2.morphologyEx(g, cv2.MORPH_CLOSE, kernel), (kernel.shape[1], kernel.shape[0])
    )
    return cv2.divide(g, np.maximum(background, 1), scale=200.0)


def gray_levels(g: np.ndarray) -> tuple[float, float, float, float, np.ndarray] | None:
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


def tape_runs(
    g: np.ndarray,
    mask: np.ndarray,
    labels: np.ndarray,
    tape: float,
    floor: float,
    tb: RowTables,
    line_width: float,
) -> tuple[np.ndarray, ...] | None:
    """Dark runs: row, centre u [px], component label, ground centre x + iy [m], weight."""
    w = mask.shape[1]
    # Transitions of the flattened mask; a run wrapping over a row end is dropped
    # below with the runs touching the image border.
    m = mask.ravel()
    # Transitions alternate start, end, start, ... once the ends are padded with 0.
    # (Nonzero on a bool array is ~10x faster than on the int8 difference.)
    edges = (m[1:] != m[:-1]).nonzero()[0]
    edges += 1
    if m[0] or m[-1]:
        edges = np.concatenate([[0]] * int(m[0]) + [edges] + [[m.size]] * int(m[-1]))
    if edges.size == 0:
        return None
    # Few NumPy calls on these ~100-element arrays: each costs more than its work.
    starts, ends = edges[0::2], edges[1::2]
    row, s = np.divmod(starts, w)  # s: first dark column
    e = ends - row * w  # one past the last dark column
    # e > w: a run wrapping over a row end; e - s == w: a whole dark row (both give
    # max(e, e - s + 1) > w).
    if int(np.maximum(e, e - s + 1).max()) > w:
        keep = (e <= w) & (e - s < w)
        row, s, e = row[keep], s[keep], e[keep]
    if row.size == 0:
        return None
    # Coverage (floor - grey) / (floor - tape) in [0, 1], summed over each run
    # +- 2 px (the blurred, anti-aliased edges) on a gather of those pixels only.
    lo = s - 2
    np.maximum(lo, 0, out=lo)
    hi = e + 2
    np.minimum(hi, w, out=hi)
    length = hi - lo
    first = np.zeros(row.size, np.intp)
    np.cumsum(length[:-1], out=first[1:])
    total = int(first[-1] + length[-1])
    lo -= first  # the column of a run's pixel is its gather index plus this
    col = np.repeat(lo, length)
    col += _arange(total)
    # The grey levels' coverage from a 256-entry table (the same float32 arithmetic
    # as on the gathered pixels, element by element).
    lut = (floor - _LEVELS) * (1.0 / (floor - tape))
    np.minimum(np.maximum(lut, 0.0, out=lut), 1.0, out=lut)  # np.clip is slower here
    row_w = row * w
    cov = lut[g.ravel()[np.repeat(row_w, length) + col]]
    m0 = np.add.reduceat(cov, first)
    col_cov = cov * col
    m1 = np.add.reduceat(col_cov, first)
    ew = tb.expected_width[row]
    cut_l = s == 0
    cut = cut_l | (e == w)
    any_cut = bool(cut.any())
    wide_enough = m0 >= 0.3 * ew
    if any_cut:
        wide_enough |= cut & (m0 >= 1.0)  # a cut run only needs to be seen
    ok = wide_enough & (m0 <= 4.5 * ew + 2.0)
    if not ok.all():
        if not ok.any():
            return None
        row, s, m0, m1, cut_l, cut = row[ok], s[ok], m0[ok], m1[ok], cut_l[ok], cut[ok]
        row_w = row * w
        any_cut = bool(cut.any())
    uc = m1 / m0
    weight = tb.weight[row]
    if any_cut:
        # The tape runs out of the image: its inner edge is seen (the dark length m0
        # is measured from the border at -0.5 or w - 0.5), its centre is half a tape
        # chord beyond it. The chord [m] is the median of the complete runs' (it
        # grows with the tape's angle), else the nominal width; such centres get a
        # quarter of the weight.
        mpp = tb.metres_per_px[row]
        full = ~cut
        chord = _median(m0[full] * mpp[full]) if full.any() else line_width
        half = 0.5 * chord / mpp[cut]
        inner = np.where(cut_l[cut], m0[cut] - 0.5 - half, w - 0.5 - m0[cut] + half)
        uc[cut] = inner
        weight = np.where(cut, 0.25 * weight, weight)
    # Back-project both edges and average on the ground (exact under perspective).
    px, py = ground_centres(tb, row, uc, m0)
    # Weight ~ 1 / (ground size of a pixel)^2: near rows are measured more finely.
    return row, uc, labels.ravel()[row_w + s], px + 1j * py, weight
