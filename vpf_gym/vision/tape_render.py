"""Camera images drawn straight from the path's geometry: no floor raster, any floor size.

``VisualPathFollow-v0``'s image was a ``cv2.warpPerspective`` of a top-down floor
raster (2 mm texels, ~20 MB per random path; ``vpf_gym.envs.ground.Floor``, still the
human view's floor and ``renderer="raster"``). From v1 on each image is drawn
directly: for every pixel, the ground point its centre sees (the camera's
image-to-ground homography composed with the robot's pose), its distance to the tape's
centreline near the robot, and from those the pixel's shade:

* tape coverage: a linear ramp across the tape's edge, ``(w / 2 - d) / f + 1/2``
  clipped to [0, 1], for distance d [m] to the centreline, tape width w [m] and edge
  width f [m] = hypot(the row's ground size of a pixel, ``edge``): the pixel's own
  footprint (antialiasing) and the raster's anti-aliased edge (``edge``, 2 mm);
* floor mottling: value noise on a world-fixed lattice of ``CELL`` [m] (16 mm, the
  raster's noise drawn at 1/8 of 2 mm texels), each lattice value a hash of its integer
  coordinates and the scene's seed (the sum of four hashed bytes, nearly Gaussian,
  scaled to ``texture_std`` grey levels), bilinear in between; it is evaluated at the
  ground points of an image grid every ``GRID`` = 8 pixels and bilinear in the image in
  between (one ``cv2.resize``; a lattice lookup per pixel cost about the raster warp),
  so far rows, where 8 pixels span more than a cell, see it smoothed; the tape hides it;
* shade = floor colour + mottle, blended with the tape colour by the coverage,
  rounded and saturated to uint8 (grey images: OpenCV's RGB -> grey of that colour).

Each image is one compiled pass, row by row: the floor's row (the mottle grid upsampled
with OpenCV's ``INTER_LINEAR`` fixed-point arithmetic, reproduced in 16-bit integers
where it is exact and checked against ``cv2.resize`` once per image size, else
``cv2.resize`` itself), then the tape: only the segments of the centreline near the camera's
footprint, each on a row only over the pixels whose ground point lies in its rectangle
widened by that row's coverage reach (a superset of the pixels it can shade, found from
coefficients linear in the row), the point-to-segment distance per pixel, the coverage
blend, and for grey images OpenCV's RGB -> grey. A :class:`TapeScene`
holds the centreline resampled to segments whose chord error is below 0.1 mm (10-30 mm
long): ~3 kB for a 5 m random path (built in ~0.1 ms), whatever the floor's area.
:func:`render` draws one image, :func:`render_batch` N images (N poses, each with its
scene), split over ``num_threads`` threads (the compiled parts and OpenCV release the
GIL); each image is computed alone by the same calls, so row i of a batch equals
:func:`render` of it to the bit, for any number of threads. Speed, A/B against the
raster warp in the same run: ``benchmarks/results/vision_speed.md``.

How the env uses it: a scene's tape is ``TapeScene.from_path(path, line_width,
texture_std=..., seed=...)`` of its floor recipe (``ground.floor_recipe``: width,
texture, seed; ``Scene.tape``); the single env draws with :func:`render`, the vector
env keeps a :class:`SceneBatch` (``set(i, scene)`` after sub-env i's reset) and draws
a step's images with :func:`render_batch` (one compiled call per thread where the
compiled floor is OpenCV's). Photometric randomization (``perturb_image``) and the
webcam model apply to the result. What differs from v0's images: the tape is exactly
``line_width`` wide (the raster rounds it to whole 2 mm texels: 19 mm is drawn 20 mm)
with edges antialiased over each pixel's footprint (the warp samples the raster at
pixel centres, so far rows alias); the mottling is a different random field of the
same scale and strength. ``benchmarks/tape_render.py``
measures the difference: mean absolute pixel difference and the vision estimate's
errors on both renderers over the same poses.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from vpf_gym.compiled import all_finite, compiled_ieee
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.threads import check_num_threads, run_split

__all__ = [
    "FLOOR_RGB",
    "TAPE_RGB",
    "ImageBatch",
    "SceneBatch",
    "TapeScene",
    "draw_rows",
    "render",
    "render_batch",
    "render_view",
]

FLOOR_RGB = (206, 200, 188)  # light grey-beige floor (the env's ground.FLOOR_RGB)
TAPE_RGB = (38, 38, 44)  # black electrical tape (the env's ground.TAPE_RGB)
FLOOR_TEXTURE_STD = 5.0  # [grey levels] mild mottling (the env's default)
CELL = 0.016  # [m] mottling lattice: the raster's noise grid (8 texels of 2 mm)
GRID = 8  # [px] image grid the floor's mottle is evaluated on, bilinear in between
EDGE = 0.002  # [m] the raster's anti-aliased edge width (one texel)
CHORD_TOLERANCE = 1e-4  # [m] largest distance of the path from its resampled segments
MAX_SEGMENT = 0.03  # [m] longest resampled segment

# Scene parameters (per scene row of SceneBatch.params): half width [m], texture std
# [grey levels], floor RGB, tape RGB, seed (exact in float64 below 2^53).
_P_HALF, _P_STD, _P_FLOOR, _P_TAPE, _P_SEED = 0, 1, 2, 5, 8
_N_PARAMS = 9


@dataclasses.dataclass(frozen=True)
class TapeScene:
    """A tape on a mottled floor, described by its geometry only.

    ``xy`` (K, 2) [m] the tape's centreline in the world frame {W} (an open polyline),
    ``line_width`` [m] the tape width, ``texture_std`` [grey levels] the mottling's
    standard deviation (0: a uniform floor), ``seed`` the mottling's random field (any
    int, e.g. the env's floor recipe seed; kept modulo 2^32), ``floor_rgb`` /
    ``tape_rgb`` the colours [0..255].
    """

    xy: np.ndarray
    line_width: float
    texture_std: float = FLOOR_TEXTURE_STD
    seed: int = 0
    floor_rgb: tuple[int, int, int] = FLOOR_RGB
    tape_rgb: tuple[int, int, int] = TAPE_RGB

    def __post_init__(self) -> None:
        xy = np.ascontiguousarray(self.xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2 or not all_finite(xy.reshape(-1)):
            raise ValueError(f"TapeScene.xy must be finite (K >= 2, 2) [m], got {xy.shape}")
        xy.setflags(write=False)
        object.__setattr__(self, "xy", xy)
        if not (isinstance(self.line_width, (int, float)) and 0 < self.line_width < 1):
            raise ValueError(f"TapeScene.line_width must be in (0, 1) m, got {self.line_width!r}")
        if not (isinstance(self.texture_std, (int, float)) and 0 <= self.texture_std <= 100):
            raise ValueError(
                f"TapeScene.texture_std must be in [0, 100] grey levels, got {self.texture_std!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"TapeScene.seed must be an int, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed) % (1 << 32))
        for name in ("floor_rgb", "tape_rgb"):
            object.__setattr__(self, name, _checked_rgb(name, tuple(getattr(self, name))))
        packed = np.array(
            [0.5 * self.line_width, self.texture_std, *self.floor_rgb, *self.tape_rgb, self.seed],
            dtype=np.float64,
        )
        packed.setflags(write=False)
        object.__setattr__(self, "_packed", packed)

    @classmethod
    def from_path(
        cls,
        path: object,
        line_width: float,
        *,
        texture_std: float = FLOOR_TEXTURE_STD,
        seed: int = 0,
        floor_rgb: tuple[int, int, int] = FLOOR_RGB,
        tape_rgb: tuple[int, int, int] = TAPE_RGB,
    ) -> TapeScene:
        """The scene of a :class:`vpf_gym.paths.Path` (its ``xy`` and ``kappa``): the
        samples kept every ``step`` [m] of arc, the longest chord whose sagitta at the
        path's largest curvature is below ``CHORD_TOLERANCE`` (at most ``MAX_SEGMENT``),
        plus the last sample."""
        xy = np.asarray(path.xy, dtype=np.float64)  # type: ignore[attr-defined]
        kappa = path.peak_curvature  # type: ignore[attr-defined]
        s = np.asarray(path.s, dtype=np.float64)  # type: ignore[attr-defined]
        step = (
            MAX_SEGMENT if kappa <= 0 else min(MAX_SEGMENT, math.sqrt(8 * CHORD_TOLERANCE / kappa))
        )
        spacing = float(s[-1] - s[0]) / max(len(s) - 1, 1)
        k = max(1, int(step / spacing)) if spacing > 0 else 1
        return cls(_every(xy, k), float(line_width), texture_std, seed, floor_rgb, tape_rgb)

    def params(self) -> np.ndarray:
        """The scene's numbers for the compiled renderer (``_N_PARAMS`` floats, read-only)."""
        return self._packed  # type: ignore[attr-defined, no-any-return]

    def camera_image(
        self, camera: Camera, pose: tuple[float, float, float] | np.ndarray, gray: bool = False
    ) -> np.ndarray:
        """:func:`render` of this scene (the floor protocol of the synthetic camera)."""
        return render(self, pose, camera, gray=gray)


class SceneBatch:
    """N scenes in packed arrays, for :func:`render_batch` (one slot per sub-env).

    ``set(i, scene)`` when sub-env i gets a new path; the vertex array grows to the
    longest path seen. Memory: 16 bytes per resampled vertex and slot (~3 kB per slot
    for 5 m paths).
    """

    def __init__(self, num: int, scenes: Sequence[TapeScene] | None = None) -> None:
        if isinstance(num, bool) or not isinstance(num, int) or num < 0:
            raise ValueError(f"SceneBatch.num must be an int >= 0, got {num!r}")
        self.num = num
        self.xy = np.zeros((num, 2, 2))
        self.count = np.zeros(num, np.int64)  # vertices per slot; 0: no scene yet
        self.params = np.zeros((num, _N_PARAMS))
        for i, scene in enumerate(scenes or ()):
            self.set(i, scene)

    def set(self, i: int, scene: TapeScene) -> None:
        """Put ``scene`` in slot ``i``."""
        if not isinstance(scene, TapeScene):
            raise TypeError(f"scene must be a TapeScene, got {type(scene).__name__}")
        k = len(scene.xy)
        if k > self.xy.shape[1]:
            grown = np.zeros((self.num, max(k, 2 * self.xy.shape[1]), 2))
            grown[:, : self.xy.shape[1]] = self.xy
            self.xy = grown
        self.xy[i, :k] = scene.xy
        self.count[i] = k
        self.params[i] = scene.params()


@functools.lru_cache(maxsize=64)
def _checked_rgb(name: str, rgb: tuple[object, ...]) -> tuple[int, int, int]:
    """``rgb`` as three ints if it is a colour [0..255], else a ValueError naming the
    field (cached: a scene is made at every reset, nearly always in the same colours)."""
    if len(rgb) != 3 or not all(isinstance(c, (int, np.integer)) and 0 <= c <= 255 for c in rgb):
        raise ValueError(f"TapeScene.{name} must be three ints in [0, 255], got {rgb!r}")
    return int(rgb[0]), int(rgb[1]), int(rgb[2])  # type: ignore[call-overload]


@compiled_ieee
def _every(xy: np.ndarray, k: int) -> np.ndarray:
    """Rows 0, k, 2k, ... of ``xy`` (N, 2), and the last row if that is not among them."""
    n = xy.shape[0]
    m = (n - 1) // k + 1
    tail = 1 if (m - 1) * k != n - 1 else 0
    out = np.empty((m + tail, 2))
    for i in range(m):
        out[i, 0], out[i, 1] = xy[i * k, 0], xy[i * k, 1]
    if tail:
        out[m, 0], out[m, 1] = xy[n - 1, 0], xy[n - 1, 1]
    return out


# ----------------------------------------------------------------- compiled drawing
@compiled_ieee
def _hash_noise(ix: int, iy: int, seed: int) -> float:
    """A nearly Gaussian number (mean 0, sd 1) from integer lattice coordinates: the
    sum of the four bytes of a 32-bit hash (murmur3's finaliser), centred and scaled."""
    mask = 0xFFFFFFFF
    h = ((ix & mask) * 0x9E3779B1 + (iy & mask) * 0x85EBCA77 + seed) & mask
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & mask
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & mask
    h ^= h >> 16
    total = (h & 255) + ((h >> 8) & 255) + ((h >> 16) & 255) + (h >> 24)
    # four uniform bytes: mean 510, variance 4 (256^2 - 1) / 12
    return (total - 510.0) * (1.0 / 147.7995940256)


@compiled_ieee
def _homographies(pose, to_ground, to_image):
    """(image -> {W}, {W} -> image) for a robot at ``pose`` (x, y, heading)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    px, py = pose[0], pose[1]
    m = np.empty((3, 3))  # (robot -> world) @ to_ground
    for j in range(3):
        gx, gy, gw = to_ground[0, j], to_ground[1, j], to_ground[2, j]
        m[0, j] = c * gx - s * gy + px * gw
        m[1, j] = s * gx + c * gy + py * gw
        m[2, j] = gw
    q = np.empty((3, 3))  # to_image @ (world -> robot)
    for i in range(3):
        a0, a1, a2 = to_image[i, 0], to_image[i, 1], to_image[i, 2]
        q[i, 0] = a0 * c + a1 * -s
        q[i, 1] = a0 * s + a1 * c
        q[i, 2] = a0 * (-c * px - s * py) + a1 * (s * px - c * py) + a2
    return m, q


@compiled_ieee
def _mottle_at(x: float, y: float, seed: int) -> float:
    """Value noise (sd about 1) at the ground point (x, y) [m]: the hashed lattice of
    ``CELL``, bilinear in between."""
    gx, gy = x * (1.0 / CELL), y * (1.0 / CELL)
    ix, iy = math.floor(gx), math.floor(gy)
    fx, fy = gx - ix, gy - iy
    n00, n10 = _hash_noise(ix, iy, seed), _hash_noise(ix + 1, iy, seed)
    n01, n11 = _hash_noise(ix, iy + 1, seed), _hash_noise(ix + 1, iy + 1, seed)
    top = n00 + fx * (n10 - n00)
    bot = n01 + fx * (n11 - n01)
    return top + fy * (bot - top)


@compiled_ieee
def _floor_nodes(params, pose, to_ground, to_image, out) -> None:
    """The floor's colour + mottle on the grid of ``out`` (gh, gw, 3) uint8, the grid
    whose ``cv2.resize`` to the image puts node (i, j) at pixel
    ((i + 1/2) GRID - 1/2, (j + 1/2) GRID - 1/2): the mottle at that pixel's ground point."""
    m, _ = _homographies(pose, to_ground, to_image)
    std, seed = params[_P_STD], np.int64(params[_P_SEED])
    for j in range(out.shape[0]):
        v = (j + 0.5) * GRID - 0.5
        for i in range(out.shape[1]):
            u = (i + 0.5) * GRID - 0.5
            d = 1.0 / (m[2, 0] * u + m[2, 1] * v + m[2, 2])
            x = (m[0, 0] * u + m[0, 1] * v + m[0, 2]) * d
            y = (m[1, 0] * u + m[1, 1] * v + m[1, 2]) * d
            mottle = std * _mottle_at(x, y, seed)
            for k in range(3):
                out[j, i, k] = np.uint8(min(max(params[_P_FLOOR + k] + mottle, 0.0), 255.0) + 0.5)


@compiled_ieee
def _hash_noise_u32(ix: int, iy: int, seed: np.uint32) -> float:
    """:func:`_hash_noise` in 32-bit unsigned arithmetic (each step truncated to
    uint32, so that a loop of it runs in 32-bit vector lanes): the same number, for
    int32 or int64 coordinates."""
    h = np.uint32(
        np.uint32(np.uint32(ix & 0xFFFFFFFF) * np.uint32(0x9E3779B1))
        + np.uint32(np.uint32(iy & 0xFFFFFFFF) * np.uint32(0x85EBCA77))
        + seed
    )
    h = np.uint32(h ^ (h >> np.uint32(16)))
    h = np.uint32(h * np.uint32(0x85EBCA6B))
    h = np.uint32(h ^ (h >> np.uint32(13)))
    h = np.uint32(h * np.uint32(0xC2B2AE35))
    h = np.uint32(h ^ (h >> np.uint32(16)))
    byte = np.uint32(255)
    total = (
        (h & byte)
        + ((h >> np.uint32(8)) & byte)
        + ((h >> np.uint32(16)) & byte)
        + (h >> np.uint32(24))
    )
    # total <= 1020: int32 -> float64 has a packed conversion, uint32 has none
    return (np.float64(np.int32(total)) - 510.0) * (1.0 / 147.7995940256)


@compiled_ieee
def _floor_grid(params, m, out) -> None:
    """:func:`_floor_nodes` for the homography ``m`` (image -> {W}): the same
    arithmetic over the whole grid in four loops the compiler vectorises (the nodes'
    lattice cells, their range, the cells' four hashed values and the blend, the
    colours). The cells' integer coordinates go through int32 (packed conversions)
    when they are all within its range, as they are on any floor of a few km; the
    hash reads only their low 32 bits either way."""
    std, seed = params[_P_STD], np.uint32(np.int64(params[_P_SEED]))
    gh, gw = out.shape[0], out.shape[1]
    n = gh * gw
    cx, cy, fx, fy, mot = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    near = 2.0**31 - 2  # cells below it in |coordinate| fit int32, the next one too
    # the coefficients in locals: the stores below may alias m, so they would be reloaded
    m00, m01, m02, m10, m11, m12 = m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    for j in range(gh):
        v = (j + 0.5) * GRID - 0.5
        at = np.uint64(j * gw)
        # unsigned indices (no negative-index wrap-around) and int32 -> float64
        # conversions: both vectorise
        for i in range(np.uint64(gw)):
            u = (np.float64(np.int32(i)) + 0.5) * GRID - 0.5
            d = 1.0 / (m20 * u + m21 * v + m22)
            x = (m00 * u + m01 * v + m02) * d
            y = (m10 * u + m11 * v + m12) * d
            gx, gy = x * (1.0 / CELL), y * (1.0 / CELL)
            ax, ay = np.floor(gx), np.floor(gy)
            cx[at + i], cy[at + i] = ax, ay
            fx[at + i], fy[at + i] = gx - ax, gy - ay
    big = 0.0
    for k in range(np.uint64(n)):
        big = max(big, abs(cx[k]), abs(cy[k]))
    if big < near:
        for k in range(np.uint64(n)):
            a, b = np.int32(cx[k]), np.int32(cy[k])
            a1, b1 = np.int32(a + 1), np.int32(b + 1)
            n00, n10 = _hash_noise_u32(a, b, seed), _hash_noise_u32(a1, b, seed)
            n01, n11 = _hash_noise_u32(a, b1, seed), _hash_noise_u32(a1, b1, seed)
            top = n00 + fx[k] * (n10 - n00)
            bot = n01 + fx[k] * (n11 - n01)
            mot[k] = std * (top + fy[k] * (bot - top))
    else:
        for k in range(np.uint64(n)):
            a, b = np.int64(cx[k]), np.int64(cy[k])
            n00, n10 = _hash_noise_u32(a, b, seed), _hash_noise_u32(a + 1, b, seed)
            n01, n11 = _hash_noise_u32(a, b + 1, seed), _hash_noise_u32(a + 1, b + 1, seed)
            top = n00 + fx[k] * (n10 - n00)
            bot = n01 + fx[k] * (n11 - n01)
            mot[k] = std * (top + fy[k] * (bot - top))
    flat = out.reshape(3 * n)
    f0, f1, f2 = params[_P_FLOOR], params[_P_FLOOR + 1], params[_P_FLOOR + 2]
    for k in range(np.uint64(n)):
        i = np.uint64(3) * k
        flat[i] = np.uint8(min(max(f0 + mot[k], 0.0), 255.0) + 0.5)
        flat[i + np.uint64(1)] = np.uint8(min(max(f1 + mot[k], 0.0), 255.0) + 0.5)
        flat[i + np.uint64(2)] = np.uint8(min(max(f2 + mot[k], 0.0), 255.0) + 0.5)


@compiled_ieee
def _upsample_columns(nodes, width, out) -> None:
    """The horizontal pass of OpenCV's ``INTER_LINEAR`` resize of uint8 ``nodes``
    (gh, gw, 3) to ``width`` = GRID gw columns in its fixed point (11-bit weights, here
    all multiples of 128: a scale of exactly GRID), divided by 128: exact integers
    (at most 16 * 255) in ``out`` (gh, 3 width) uint16."""
    gh, gw = nodes.shape[0], nodes.shape[1]
    # column x = GRID i + 4 + r (r = 0..7) lies between nodes i and i + 1 at weight
    # (2 r + 1) / 16 on node i + 1; the first and last 4 columns replicate the border
    for j in range(gh):
        o = out[j]
        for k in range(3):
            first = np.uint16(16 * np.int64(nodes[j, 0, k]))
            end = np.uint16(16 * np.int64(nodes[j, gw - 1, k]))
            for x in range(4):
                o[3 * x + k] = first
                o[3 * (width - 1 - x) + k] = end
        for i in range(gw - 1):
            at = np.uint64(3 * (GRID * i + 4))
            for k in range(3):
                s0, s1 = np.int64(nodes[j, i, k]), np.int64(nodes[j, i + 1, k])
                for r in range(8):
                    a = 2 * r + 1
                    o[at + np.uint64(3 * r + k)] = np.uint16(s0 * (16 - a) + s1 * a)


@compiled_ieee
def _upsample_row(cols, v, out, at) -> None:
    """Row ``v`` of OpenCV's ``INTER_LINEAR`` resize to GRID times the grid's height,
    from :func:`_upsample_columns`' ``cols``, into ``out`` uint8 from index ``at`` on:
    its vertical SIMD pass, ((b0 (D0 >> 4)) >> 16 + (b1 (D1 >> 4)) >> 16 + 2) >> 2 for
    its weights b = 128 c (border rows replicated, weights not clamped), which for
    D = 128 e is ((c0 e0) >> 6 + (c1 e1) >> 6 + 2) >> 2 with c0 + c1 = 16, c1 odd:
    every term below 2^16, so the loop runs in 16-bit lanes (each step truncated to
    uint16 so that the compiler keeps them narrow), sixteen a vector."""
    gh, n = cols.shape[0], cols.shape[1]
    fy = (v + 0.5) * (1.0 / GRID) - 0.5
    sy = math.floor(fy)
    c1 = np.uint16((fy - sy) * 16.0)
    c0 = np.uint16(16 - c1)
    r0, r1 = cols[min(max(sy, 0), gh - 1)], cols[min(max(sy + 1, 0), gh - 1)]
    # unsigned indices: no negative-index wrap-around, so the loop is vectorised
    for x in range(np.uint64(n)):
        p0 = np.uint16(r0[x] * c0)
        p1 = np.uint16(r1[x] * c1)
        s = np.uint16(np.uint16(p0 >> 6) + np.uint16(p1 >> 6) + 2)
        out[at + x] = np.uint8(s >> 2)


@compiled_ieee
def _upsample(nodes, out) -> None:
    """``out`` (GRID gh, GRID gw, 3) uint8 = :func:`_upsample_columns` then
    :func:`_upsample_row` of ``nodes`` (checked against ``cv2.resize`` per image size)."""
    h, w = out.shape[0], out.shape[1]
    cols = np.empty((nodes.shape[0], 3 * w), np.uint16)
    _upsample_columns(nodes, w, cols)
    flat = out.reshape(h * w * 3)
    for v in range(h):
        _upsample_row(cols, v, flat, np.uint64(v * w * 3))


@compiled_ieee
def _clip_to_band(lo: float, hi: float, p: float, inv_p: float, b_lo: float, b_hi: float):
    """The columns u in [lo, hi] with b_lo <= p u <= b_hi, as (lo, hi); hi < lo when
    there are none (p = 0 and 0 outside the band). ``inv_p`` = 1 / p: a product for
    the quotient, an ulp or two off it, far inside the bounds' spare."""
    if p > 0:
        return max(lo, b_lo * inv_p), min(hi, b_hi * inv_p)
    if p < 0:
        return max(lo, b_hi * inv_p), min(hi, b_lo * inv_p)
    if b_lo > 0 or b_hi < 0:
        return 1.0, 0.0
    return lo, hi


@compiled_ieee
def _near_segments(xy, count, m, q, reach, h, w, seg, seg_v0, seg_v1, seg_all):
    """The segments near the view (culled by the footprint's bounding box widened by
    ``reach``) into ``seg`` (their index), ``seg_v0``/``seg_v1`` (the rows their
    rectangle widened by ``reach`` spans in the image) and ``seg_all`` (beyond the
    vanishing line: all rows, whole rows); returns how many."""
    x_lo = y_lo = np.inf
    x_hi = y_hi = -np.inf
    for cu, cv in ((-0.5, -0.5), (w - 0.5, -0.5), (-0.5, h - 0.5), (w - 0.5, h - 0.5)):
        d = 1.0 / (m[2, 0] * cu + m[2, 1] * cv + m[2, 2])
        x = (m[0, 0] * cu + m[0, 1] * cv + m[0, 2]) * d
        y = (m[1, 0] * cu + m[1, 1] * cv + m[1, 2]) * d
        x_lo, x_hi = min(x_lo, x), max(x_hi, x)
        y_lo, y_hi = min(y_lo, y), max(y_hi, y)
    n_seg = 0
    pv = np.empty(4)
    for k in range(count - 1):
        ax, ay, bx, by = xy[k, 0], xy[k, 1], xy[k + 1, 0], xy[k + 1, 1]
        if (
            max(ax, bx) < x_lo - reach
            or min(ax, bx) > x_hi + reach
            or max(ay, by) < y_lo - reach
            or min(ay, by) > y_hi + reach
        ):
            continue
        ex, ey = bx - ax, by - ay
        length2 = ex * ex + ey * ey
        norm = math.sqrt(length2) if length2 > 0 else 1.0
        tx, ty = ex / norm * reach, ey / norm * reach
        behind = False
        n = 0
        for cx, cy in (
            (ax - tx - ty, ay - ty + tx),
            (ax - tx + ty, ay - ty - tx),
            (bx + tx + ty, by + ty - tx),
            (bx + tx - ty, by + ty + tx),
        ):
            dw = q[2, 0] * cx + q[2, 1] * cy + q[2, 2]
            if dw <= 1e-9:
                behind = True
            else:
                pv[n] = (q[1, 0] * cx + q[1, 1] * cy + q[1, 2]) / dw
            n += 1
        if behind:  # beyond the vanishing line (never for a floor view): whole rows
            v0, v1 = 0, h - 1
        elif length2 > 0:
            v0 = max(math.ceil(pv.min()), 0)
            v1 = min(math.floor(pv.max()), h - 1)
        else:  # a point: its quadrilateral has no pixel
            continue
        if v1 < v0:
            continue
        seg[n_seg], seg_v0[n_seg], seg_v1[n_seg], seg_all[n_seg] = k, v0, v1, behind
        n_seg += 1
    return n_seg


@compiled_ieee
def _draw(xy, count, params, pose, to_ground, to_image, edge_width, f_max, floor, base, out):
    """One image into ``out`` (H, W, 3) RGB or (H, W, 1) grey, row by row: the floor
    (``floor`` 0: uniform; 1: the mottle grid upsampled as ``cv2.resize`` does; 2: read
    from ``base`` (H, W, 3), the floor drawn by the caller), then the tape blended in,
    then (grey) OpenCV's RGB -> grey.

    The tape: the segments near the view (:func:`_near_segments`), each over the rows
    its rectangle widened by ``reach`` spans, on a row only over the pixels whose ground
    point lies in its rectangle widened by the row's own reach (w / 2 + f / 2 for the
    row's edge width f, 2 um spare), a superset of the pixels it can shade; per pixel
    the smallest point-to-segment distance, then the coverage blend. A pixel farther
    than that reach from every segment keeps its floor (coverage 0), so only segments
    within it set a shaded pixel's minimum, and those are all visited: the image is
    the one of visiting every segment's whole quadrilateral (the distances, their
    minimum and the blend are the same floating-point operations)."""
    h, w = out.shape[0], out.shape[1]
    gray = out.shape[2] == 1
    half = params[_P_HALF]
    m, q = _homographies(pose, to_ground, to_image)
    # [m] beyond it the floor is bare: coverage is 0 past w / 2 + f / 2 (1 um spare)
    reach = half + 0.5 * f_max + 1e-6
    far2 = reach * reach
    n_max = max(count - 1, 0)
    seg, seg_v0, seg_v1 = np.empty((3, n_max), np.int64)
    seg_all = np.empty(n_max, np.bool_)
    n_seg = _near_segments(xy, count, m, q, reach, h, w, seg, seg_v0, seg_v1, seg_all)
    affine = m[2, 0] == 0.0  # rows are ground lines mapped affinely in u (no camera roll)
    # Rows without roll whose W = m21 v + m22 (the homogeneous ground point's scale) is
    # positive at both ends, so on every row: each segment's pixel interval on row v is
    # from coefficients linear in v, precomputed per segment ("lin").
    lin = affine and m[2, 2] > 0 and m[2, 1] * (h - 1) + m[2, 2] > 0
    # per segment: ax ay ex ey inv_len2 len2 norm pa pn qa qn (two each), 1 / pa, 1 / pn
    sg = np.empty((n_seg, 15))
    for c in range(n_seg):
        k = seg[c]
        ax, ay = xy[k, 0], xy[k, 1]
        ex, ey = xy[k + 1, 0] - ax, xy[k + 1, 1] - ay
        length2 = ex * ex + ey * ey
        sg[c, 0], sg[c, 1], sg[c, 2], sg[c, 3] = ax, ay, ex, ey
        sg[c, 4] = 1.0 / length2 if length2 > 0 else 0.0
        sg[c, 5], sg[c, 6] = length2, math.sqrt(length2)
        # (G - A) W along e and across it, as p u + q1 v + q0 (exact algebra; only
        # the interval's bounds use it, with their spare)
        xu, xv, x0 = m[0, 0], m[0, 1] - ax * m[2, 1], m[0, 2] - ax * m[2, 2]
        yu, yv, y0 = m[1, 0], m[1, 1] - ay * m[2, 1], m[1, 2] - ay * m[2, 2]
        sg[c, 7], sg[c, 8] = xu * ex + yu * ey, yu * ex - xu * ey
        sg[c, 9], sg[c, 10] = xv * ex + yv * ey, x0 * ex + y0 * ey
        sg[c, 11], sg[c, 12] = yv * ex - xv * ey, y0 * ex - x0 * ey
        sg[c, 13] = 1.0 / sg[c, 7] if sg[c, 7] != 0 else 0.0
        sg[c, 14] = 1.0 / sg[c, 8] if sg[c, 8] != 0 else 0.0
    act, act_u0, act_u1 = np.empty((3, n_seg), np.int64)
    t0, t1, t2 = params[_P_TAPE], params[_P_TAPE + 1], params[_P_TAPE + 2]  # tape colour
    one, two = np.uint64(1), np.uint64(2)
    flat = out.reshape(h * w * out.shape[2])
    row = np.empty(3 * w, np.uint8)  # the grey image's RGB row
    plain = np.empty(3 * w, np.uint8)  # the uniform floor's row
    if floor == 0:
        for u in range(w):
            for k in range(3):
                plain[3 * u + k] = np.uint8(params[_P_FLOOR + k])
    cols = np.empty((0, 0), np.uint16)
    if floor == 1:
        nodes = np.empty((-(-h // GRID), -(-w // GRID), 3), np.uint8)
        _floor_grid(params, m, nodes)
        cols = np.empty((nodes.shape[0], 3 * w), np.uint16)
        _upsample_columns(nodes, w, cols)
    base_flat = base.reshape(base.size)
    dist2, gxs, gys = np.empty(w), np.empty(w), np.empty(w)  # separate: loops vectorise
    m00, m10, m20 = m[0, 0], m[1, 0], m[2, 0]  # locals: stores to rows may alias m
    dist2[:] = far2
    last = w - 1.0
    w3 = np.uint64(3 * w)
    for v in range(h):
        # the row's RGB: px[at:at + 3 w] (unsigned indices: vectorised copies)
        px, at = (row, np.uint64(0)) if gray else (flat, np.uint64(v) * w3)
        if floor == 1:
            _upsample_row(cols, v, px, at)
        elif floor == 2:
            b_at = np.uint64(v) * w3
            for x in range(w3):
                px[at + x] = base_flat[b_at + x]
        else:
            for x in range(w3):
                px[at + x] = plain[x]
        bx_, by_, bd = m[0, 1] * v + m[0, 2], m[1, 1] * v + m[1, 2], m[2, 1] * v + m[2, 2]
        row_d = 1.0 / bd  # the denominator when it does not depend on u (no roll)
        # [m] this row's reach (2 um spare)
        row_reach = half + 0.5 * edge_width[v] + 2e-6
        # generic rows: the homogeneous ground line (X, Y, W)(u) signed so that W > 0
        w_lo, w_hi = bd, m[2, 0] * last + bd
        sign = 1.0 if (w_lo > 0 and w_hi > 0) else (-1.0 if (w_lo < 0 and w_hi < 0) else 0.0)
        mx, my, mw = sign * m[0, 0], sign * m[1, 0], sign * m[2, 0]
        cx, cy, cw = sign * bx_, sign * by_, sign * bd
        tw = row_reach * bd
        span_lo, span_hi = w, -1
        n_act = 0
        for c in range(n_seg):
            if v < seg_v0[c] or v > seg_v1[c]:
                continue
            length2 = sg[c, 5]
            if seg_all[c] or length2 == 0.0:
                u0, u1 = 0, w - 1
            elif lin:
                # the ground point's along / across components (times the length and
                # W): pa u + qa in [-tl, len^2 W + tl], pn u + qn in [-tl, tl]
                tl = tw * sg[c, 6]
                qa = sg[c, 9] * v + sg[c, 10]
                qn = sg[c, 11] * v + sg[c, 12]
                pa, pn = sg[c, 7], sg[c, 8]
                b_hi = length2 * bd + tl - qa
                lo, hi = _clip_to_band(0.0, last, pa, sg[c, 13], -qa - tl, b_hi)
                lo, hi = _clip_to_band(lo, hi, pn, sg[c, 14], -qn - tl, tl - qn)
                if hi < lo:
                    continue
                u0, u1 = math.ceil(lo), math.floor(hi)
            elif sign == 0.0:
                u0, u1 = 0, w - 1
            else:
                # (G(u) - A) W(u) = (ru u + rc) = the point relative to A, times W > 0;
                # its component along the segment (times the length) in
                # [-reach len, len^2 + reach len] and across it in [-reach len, reach len]
                ax, ay, ex, ey = sg[c, 0], sg[c, 1], sg[c, 2], sg[c, 3]
                rxu, rxc = mx - ax * mw, cx - ax * cw
                ryu, ryc = my - ay * mw, cy - ay * cw
                pa, qa = rxu * ex + ryu * ey, rxc * ex + ryc * ey
                pn, qn = ryu * ex - rxu * ey, ryc * ex - rxc * ey
                tl = row_reach * sg[c, 6]
                lo, hi = 0.0, last
                for s, r in (
                    (pa + tl * mw, qa + tl * cw),
                    ((length2 + tl) * mw - pa, (length2 + tl) * cw - qa),
                    (pn + tl * mw, qn + tl * cw),
                    (tl * mw - pn, tl * cw - qn),
                ):  # s u + r >= 0
                    if s > 0:
                        lo = max(lo, -r / s)
                    elif s < 0:
                        hi = min(hi, -r / s)
                    elif r < 0:
                        hi = -1.0
                if hi < lo:
                    continue
                u0, u1 = math.ceil(lo), math.floor(hi)
            if u1 < u0:
                continue
            act[n_act], act_u0[n_act], act_u1[n_act] = c, u0, u1
            n_act += 1
            span_lo, span_hi = min(span_lo, u0), max(span_hi, u1)
        if n_act == 0:
            if gray:
                _gray_row(row, flat, np.uint64(v * w), w)
            continue
        # the ground points of the span's pixels (the same products as per segment; u
        # converted through int32, the same value, in packed conversions)
        if affine:
            for u in range(np.uint64(span_lo), np.uint64(span_hi + 1)):
                fu = np.float64(np.int32(u))
                gxs[u] = (m00 * fu + bx_) * row_d
                gys[u] = (m10 * fu + by_) * row_d
        else:
            for u in range(np.uint64(span_lo), np.uint64(span_hi + 1)):
                fu = np.float64(np.int32(u))
                dd = 1.0 / (m20 * fu + bd)
                gxs[u] = (m00 * fu + bx_) * dd
                gys[u] = (m10 * fu + by_) * dd
        for a in range(n_act):
            c = act[a]
            ax, ay, ex, ey, inv_len2 = sg[c, 0], sg[c, 1], sg[c, 2], sg[c, 3], sg[c, 4]
            for u in range(np.uint64(act_u0[a]), np.uint64(act_u1[a] + 1)):
                dx = gxs[u] - ax
                dy = gys[u] - ay
                t = min(max((dx * ex + dy * ey) * inv_len2, 0.0), 1.0)
                rx, ry = dx - t * ex, dy - t * ey
                d2 = rx * rx + ry * ry
                old = dist2[u]
                # fmin: the smaller (of non-NaN values), and an unmasked vector store
                dist2[u] = np.fmin(d2, old)
        inv_f = 1.0 / edge_width[v]
        # The blend of every pixel of the span, without branches: a pixel at d2 >= far2
        # (no segment near it) gets coverage 0, so f + (t - f) 0 + 1/2 truncated is its
        # floor colour f unchanged; one nearer than w / 2 - f / 2 gets coverage 1
        # (clipped), so f + (t - f) 1 + 1/2 truncated is the tape's colour t (integer
        # colours f and t).
        for u in range(np.uint64(span_lo), np.uint64(span_hi + 1)):
            d2 = dist2[u]
            dist2[u] = far2
            i = at + np.uint64(3) * u
            cov = min(max((half - math.sqrt(d2)) * inv_f + 0.5, 0.0), 1.0)
            f0, f1, f2 = np.float64(px[i]), np.float64(px[i + one]), np.float64(px[i + two])
            px[i] = np.uint8(f0 + (t0 - f0) * cov + 0.5)
            px[i + one] = np.uint8(f1 + (t1 - f1) * cov + 0.5)
            px[i + two] = np.uint8(f2 + (t2 - f2) * cov + 0.5)
        if gray:
            _gray_row(row, flat, np.uint64(v * w), w)


@compiled_ieee
def _gray_row(row, flat, at, w) -> None:
    """OpenCV's RGB -> grey of the RGB ``row`` (3 w) into ``flat[at:at + w]``, in its
    15-bit fixed point (kernels.blurred_gray's)."""
    for u in range(np.uint64(w)):
        j = np.uint64(3) * u
        flat[at + u] = np.uint8(
            (
                np.int64(row[j]) * 9798
                + np.int64(row[j + np.uint64(1)]) * 19235
                + np.int64(row[j + np.uint64(2)]) * 3735
                + 16384
            )
            >> 15
        )


_NO_BASE = np.zeros((1, 1, 3), np.uint8)  # the floor image argument when none is needed


@compiled_ieee
def draw_rows(xy, count, params, poses, index, to_ground, to_image, ramp, f_max, base, out, at):
    """:func:`_render_one` of robots ``index[k]`` into ``out[at[k]]`` for k in
    ``range(len(index))``, in one compiled call, where the compiled floor is OpenCV's
    (``floor`` 0 or 1: no ``cv2.resize``): the same :func:`_draw` of each image, without
    a Python call per image. :func:`render_batch`'s loop; its arguments for a part of a
    batch are :meth:`ImageBatch.kernel_args`."""
    for k in range(index.shape[0]):
        n = index[k]
        floor = 0 if params[n, _P_STD] <= 0 else 1
        scene = (xy[n], count[n], params[n])
        _draw(*scene, poses[n], to_ground, to_image, ramp, f_max, floor, base, out[at[k]])


@compiled_ieee
def _draw_pose(xy, params, pose, to_ground, to_image, ramp, f_max, out) -> bool:
    """:func:`_draw` of one scene (all of ``xy``) at ``pose``, where the compiled floor
    is OpenCV's: :func:`render`'s one compiled call, with fewer arguments to type and
    the checks of the pose and the floor inside. False (nothing drawn) when the pose is
    not finite."""
    if not (math.isfinite(pose[0]) and math.isfinite(pose[1]) and math.isfinite(pose[2])):
        return False
    floor = 0 if params[_P_STD] <= 0 else 1
    base = np.empty((1, 1, 3), np.uint8)  # unused at floor 0 and 1
    _draw(xy, xy.shape[0], params, pose, to_ground, to_image, ramp, f_max, floor, base, out)
    return True


@functools.lru_cache(maxsize=64)
def _upsample_is_opencvs(height: int, width: int) -> bool:
    """Whether :func:`_upsample` equals ``cv2.resize(..., INTER_LINEAR)`` of the mottle
    grid at this image size (a scale of exactly GRID; checked on random grids, as this
    OpenCV build rounds)."""
    if height % GRID or width % GRID or height < GRID or width < GRID:
        return False
    rng = np.random.default_rng(0)
    shape = (height // GRID, width // GRID, 3)
    got = np.empty((height, width, 3), np.uint8)
    for trial in range(6):
        if trial % 2:
            nodes = rng.integers(0, 256, shape, dtype=np.uint8)
        else:
            nodes = np.clip(rng.normal(200, 3 + 10 * trial, shape), 0, 255).astype(np.uint8)
        _upsample(nodes, got)
        want = cv2.resize(nodes, (width, height), interpolation=cv2.INTER_LINEAR)
        if not np.array_equal(got, want):
            return False
    return True


def _render_one(
    xy: np.ndarray,
    count: int,
    params: np.ndarray,
    pose: np.ndarray,
    tables: tuple[np.ndarray, np.ndarray, np.ndarray, float, bool],
    out: np.ndarray,
) -> None:
    """One image into ``out`` (H, W, 3) RGB or (H, W, 1) grey uint8: the floor (uniform,
    or its grid of colours bilinear as one ``cv2.resize`` of it, compiled when that
    equals OpenCV's at this size, else through OpenCV), then the tape (compiled)."""
    to_ground, to_image, ramp, f_max, exact = tables
    base: np.ndarray = _NO_BASE
    if params[_P_STD] <= 0:
        floor = 0
    elif exact:
        floor = 1
    else:
        h, w = out.shape[0], out.shape[1]
        nodes = np.empty((-(-h // GRID), -(-w // GRID), 3), np.uint8)
        _floor_nodes(params, pose, to_ground, to_image, nodes)
        floor, base = 2, cv2.resize(nodes, (w, h), interpolation=cv2.INTER_LINEAR)
    _draw(xy, count, params, pose, to_ground, to_image, ramp, f_max, floor, base, out)


@functools.lru_cache(maxsize=16)
def _tables_cached(
    width: int, height: int, g_bytes: bytes, edge: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    g = np.frombuffer(g_bytes, dtype=np.float64).reshape(3, 3)
    camera = Camera(width, height, g.copy())
    v = np.arange(height, dtype=np.float64)
    uc = (width - 1) / 2.0
    left = camera.image_to_ground(np.column_stack([np.full(height, uc - 0.5), v]))
    right = camera.image_to_ground(np.column_stack([np.full(height, uc + 0.5), v]))
    ramp = np.hypot(np.hypot(*(left - right).T), edge)
    arrays = (np.ascontiguousarray(camera.inverse), np.ascontiguousarray(camera.homography), ramp)
    for arr in arrays:
        arr.setflags(write=False)
    # [m] beyond this ground distance from the centreline a pixel is bare floor
    # (coverage 0 past w / 2 + f / 2; the half width is added per scene)
    return (*arrays, float(ramp.max()), _upsample_is_opencvs(height, width))


def _camera_tables(
    camera: Camera, edge: object
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """(image -> {R}, {R} -> image, (H,) [m] coverage ramp f per row: hypot(ground
    width of a pixel on the row, ``edge``), the largest f [m], whether the compiled
    upsampling of the mottle grid is OpenCV's at this size), cached per camera and
    edge."""
    hit = _RECENT_TABLES.get(id(camera))
    if hit is not None and hit[0] is camera and hit[1] == edge and type(edge) is float:
        return hit[2]  # a (frozen) camera seen before: no key to build
    if not isinstance(camera, Camera):
        raise TypeError(
            f"camera must be a vpf_gym.vision.camera.Camera, got {type(camera).__name__}"
        )
    if isinstance(edge, bool) or not (isinstance(edge, (int, float)) and 0 < edge < 0.1):
        raise ValueError(f"edge must be in (0, 0.1) m, got {edge!r}")
    tables = _tables_cached(
        camera.width, camera.height, np.ascontiguousarray(camera.homography).tobytes(), float(edge)
    )
    if len(_RECENT_TABLES) >= 8:
        _RECENT_TABLES.clear()
    _RECENT_TABLES[id(camera)] = (camera, float(edge), tables)
    return tables


# id(camera) -> (camera, edge, its tables): the cameras of recent calls, each kept alive
# while it is here so that its id is not reused
_RECENT_TABLES: dict[
    int, tuple[Camera, float, tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]]
] = {}


_ROW_OUTSIDE, _POSE_NOT_FINITE, _NO_SCENE = 1, 2, 3  # what _rows_problem finds first


@compiled_ieee
def _rows_problem(poses, count, index) -> int:
    """0 when every robot of ``index`` is a row of ``poses`` (N, 3) with a finite pose
    and a scene in its slot (``count`` >= 2 vertices), else the first problem in that
    order of checks (the row checks of :func:`render_batch` in one compiled pass)."""
    for k in range(index.shape[0]):
        if index[k] < 0 or index[k] >= poses.shape[0]:
            return _ROW_OUTSIDE
    for k in range(index.shape[0]):
        x, y, heading = poses[index[k], 0], poses[index[k], 1], poses[index[k], 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(heading)):
            return _POSE_NOT_FINITE
    for k in range(index.shape[0]):
        if count[index[k]] < 2:
            return _NO_SCENE
    return 0


def render_batch(
    scenes: SceneBatch | Sequence[TapeScene],
    poses: np.ndarray,
    camera: Camera,
    *,
    gray: bool = False,
    out: np.ndarray | None = None,
    num_threads: int | None = 1,
    edge: float = EDGE,
    rows: np.ndarray | None = None,
    by_robot: bool = False,
) -> np.ndarray:
    """Camera images of N robots, robot i at ``poses[i]`` (x [m], y [m], heading [rad]
    in {W}) over scene i: uint8 (N, H, W, 3) RGB, or (N, H, W, 1) grey with ``gray``.

    ``scenes`` a :class:`SceneBatch` (one slot per robot, kept across calls) or a
    sequence of N :class:`TapeScene`; ``out`` an array to draw into (the vector env's
    observation batch), else a new one; ``num_threads`` [-] threads the images are
    split over (1: the calling thread, None: one per CPU), the result the same for
    any; ``edge`` [m] the anti-aliased edge width added to each pixel's footprint;
    ``rows`` (K,) int: draw only these robots, image k of the result being robot
    ``rows[k]``'s (``poses`` still holds all N); ``by_robot``: ``out`` (required) holds
    one image per robot, (N, H, W, C), and robot ``rows[k]``'s goes to its row (the
    vector env's observation batch, the other rows left as they are).
    """
    threads = check_num_threads("render_batch", num_threads)
    drawing = ImageBatch(scenes, poses, camera, gray, out, edge, rows, by_robot)
    run_split(drawing.part, drawing.count, threads)
    return drawing.out


def prepare_batch(
    scenes: SceneBatch | Sequence[TapeScene],
    poses: np.ndarray,
    camera: Camera,
    *,
    gray: bool = False,
    out: np.ndarray | None = None,
    edge: float = EDGE,
    rows: np.ndarray | None = None,
    by_robot: bool = False,
) -> Callable[[], np.ndarray]:
    """:func:`render_batch` on one thread in two halves: its checks and arrays now
    (errors are raised here), and the returned call, which draws the images and
    returns them. That call runs little Python (at image sizes whose compiled floor is
    OpenCV's, one compiled call), so a worker thread running it hardly needs the GIL
    that the caller holds meanwhile."""
    drawing = ImageBatch(scenes, poses, camera, gray, out, edge, rows, by_robot)
    return drawing.all


class ImageBatch:
    """The arguments of :func:`render_batch` checked and packed: :meth:`part` draws
    images ``part`` (a slice of the ``count``) into :attr:`out`, on any thread;
    :meth:`kernel_args` are its compiled loop's arguments, for a caller that runs
    that loop inside its own (:mod:`~vpf_gym.vision.drawn_features`)."""

    def __init__(
        self,
        scenes: SceneBatch | Sequence[TapeScene],
        poses: np.ndarray,
        camera: Camera,
        gray: bool,
        out: np.ndarray | None,
        edge: float,
        rows: np.ndarray | None,
        by_robot: bool,
    ) -> None:
        batch = scenes if isinstance(scenes, SceneBatch) else SceneBatch(len(scenes), scenes)
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) != batch.num:
            raise ValueError(f"poses must be ({batch.num}, 3) [m, m, rad], got {poses.shape}")
        index = np.arange(batch.num) if rows is None else np.asarray(rows, dtype=np.int64)
        problem = _ROW_OUTSIDE if index.ndim != 1 else _rows_problem(poses, batch.count, index)
        if problem == _ROW_OUTSIDE:
            raise ValueError(f"rows must be indices in [0, {batch.num}), got {rows!r}")
        if problem == _POSE_NOT_FINITE:
            raise ValueError("poses must be finite")
        if problem == _NO_SCENE:
            empty = index[batch.count[index] < 2]
            raise ValueError(f"scene slots {empty.tolist()} have no scene")
        shape = (
            batch.num if by_robot else len(index),
            camera.height,
            camera.width,
            1 if gray else 3,
        )
        if out is None and not by_robot:
            out = np.empty(shape, np.uint8)
        elif (
            out is None or out.shape != shape or out.dtype != np.uint8 or not out.flags.c_contiguous
        ):
            raise ValueError(f"out must be a C-contiguous uint8 array of shape {shape}")
        self.out: np.ndarray = out
        self.count = len(index)
        self._batch, self._poses, self._index = batch, poses, index
        self._tables = _camera_tables(camera, edge)
        self._at = index if by_robot else np.arange(len(index))  # the row of out of image k

    def kernel_args(self, part: slice) -> tuple[object, ...] | None:
        """The arguments of ``draw_rows`` for images ``part``, or None at image sizes
        whose compiled floor is not OpenCV's (then :meth:`part` draws image by image)."""
        batch, tables = self._batch, self._tables
        if not tables[4]:
            return None
        scenes = (batch.xy, batch.count, batch.params)
        return (
            *scenes,
            self._poses,
            self._index[part],
            *tables[:4],
            _NO_BASE,
            self.out,
            self._at[part],
        )

    def part(self, part: slice) -> None:
        args = self.kernel_args(part)
        if args is not None:  # the compiled floor is OpenCV's: the whole part in one call
            draw_rows(*args)
            return
        batch, index, tables = self._batch, self._index, self._tables
        for k in range(part.start, part.stop):
            n = index[k]
            scene = (batch.xy[n], int(batch.count[n]), batch.params[n])
            _render_one(*scene, self._poses[n], tables, self.out[self._at[k]])

    def all(self) -> np.ndarray:
        self.part(slice(0, self.count))
        return self.out


def render(
    scene: TapeScene,
    pose: tuple[float, float, float] | np.ndarray,
    camera: Camera,
    *,
    gray: bool = False,
    edge: float = EDGE,
) -> np.ndarray:
    """The camera image of a robot at ``pose`` (x [m], y [m], heading [rad] in {W})
    over ``scene``: uint8 (H, W, 3) RGB, or (H, W) grey with ``gray`` (the env's
    ``Floor.camera_image`` shapes); row 0 of :func:`render_batch` of it."""
    if not isinstance(scene, TapeScene):
        raise TypeError(f"scene must be a TapeScene, got {type(scene).__name__}")
    p = np.asarray(pose, dtype=np.float64)
    tables = _camera_tables(camera, edge)
    h, w = camera.height, camera.width
    image = np.empty((h, w) if gray else (h, w, 3), np.uint8)
    drawn = image[:, :, None] if gray else image
    if p.shape != (3,):
        finite = False
    elif tables[4]:  # one compiled call, which checks the pose
        finite = _draw_pose(scene.xy, scene.params(), p, *tables[:4], drawn)
    else:
        finite = math.isfinite(p[0] + p[1] + p[2])
        if finite:
            _render_one(scene.xy, len(scene.xy), scene.params(), p, tables, drawn)
    if not finite:
        raise ValueError(f"pose must be finite (x, y, heading) [m, m, rad], got {pose!r}")
    return image


def render_view(
    scene: TapeScene,
    pose: np.ndarray,
    to_image: np.ndarray,
    reference: Camera,
    rows: tuple[int, int],
    *,
    edge: float = EDGE,
) -> np.ndarray:
    """Rows ``rows[0]`` to ``rows[1]`` (excluded) of the RGB uint8 image of a camera
    that is ``reference`` perturbed (the webcam's true pose): ``to_image`` its 3x3
    ground {R} -> pixel homography of a ``reference.width`` wide image. The per-row
    antialiasing ramp is ``reference``'s (a pixel's footprint moves by a few per cent
    for a perturbation of a degree), so no camera is built per call."""
    lo, hi = rows
    shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -float(lo)], [0.0, 0.0, 1.0]])
    g = shift @ to_image
    _, _, ramp, f_max, _ = _camera_tables(reference, edge)
    band = np.ascontiguousarray(ramp[min(lo, len(ramp) - 1) : hi])
    if len(band) < hi - lo:  # rows past the reference's: its last row's ramp
        band = np.concatenate([band, np.full(hi - lo - len(band), ramp[-1])])
    image = np.empty((hi - lo, reference.width, 3), np.uint8)
    tables = (np.linalg.inv(g), g, band, f_max, _upsample_is_opencvs(hi - lo, reference.width))
    _render_one(scene.xy, len(scene.xy), scene.params(), pose, tables, image)
    return image
