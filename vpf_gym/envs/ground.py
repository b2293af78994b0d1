"""The floor: a top-down raster of the tape path, and the synthetic camera image.

The floor is rasterised once per reset (light, mildly mottled floor, dark tape) at
``RESOLUTION`` metres per texel, on a north-up map of the world. Each step the camera
image is one ``cv2.warpPerspective`` of that raster through the camera at the robot
pose; the raster machinery (texel map, sub-texel drawing, the warp) is
:mod:`vpf_gym.vision.raster`, shared with the vision tests' synthetic images.
"""

from __future__ import annotations

import cv2
import numpy as np

from vpf_gym.config import RandomizationConfig
from vpf_gym.paths import Path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.raster import TexelMap, camera_view, draw_polyline

RESOLUTION = 0.002  # [m/texel] floor raster resolution (the tape is ~10 texels wide)
MARGIN = 0.7  # [m] floor drawn around the path: more than the camera's reach (~0.53 m)
FLOOR_RGB = (206, 200, 188)  # light grey-beige floor
TAPE_RGB = (38, 38, 44)  # black electrical tape
FLOOR_TEXTURE_STD = 5.0  # [grey levels] mild mottling of the default floor


class Floor:
    """The floor raster of one path and the images a camera sees on it."""

    def __init__(
        self,
        path: Path,
        line_width: float,
        rng: np.random.Generator,
        texture_std: float = FLOOR_TEXTURE_STD,
    ) -> None:
        lo, hi = path.bounds
        self.origin = lo - MARGIN  # [m] world point of texel (0, 0)'s corner (x min, y max side)
        size = np.ceil((hi - lo + 2 * MARGIN) / RESOLUTION).astype(int)
        width, height = int(size[0]), int(size[1])
        self.top = float(lo[1] - MARGIN + height * RESOLUTION)  # [m] world y of row 0
        # World (x, y) [m] -> texel (col, row); rows grow downwards (y up in the world).
        self.texels = TexelMap.map_view(self.origin[0], self.top, RESOLUTION)
        self.world_to_texel = self.texels.matrix
        self.rgb = _floor_texture(width, height, rng, texture_std)
        draw_polyline(self.rgb, self.texels, path.xy, line_width, TAPE_RGB)
        self.gray = cv2.cvtColor(self.rgb, cv2.COLOR_RGB2GRAY)
        # Grey level of the bare floor, for the view beyond the raster's edge.
        self.floor_gray = int(
            cv2.cvtColor(np.array([[FLOOR_RGB]], np.uint8), cv2.COLOR_RGB2GRAY)[0, 0]
        )

    def to_texel(self, xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) [m] -> texel coordinates (N, 2)."""
        return self.texels.to_texel(xy)

    def image_to_texel(self, camera: Camera, pose: tuple[float, float, float]) -> np.ndarray:
        """3x3 map from camera pixels to floor texels for a robot at ``pose``."""
        return self.texels.image_to_texel(camera, pose)

    def camera_image(
        self, camera: Camera, pose: tuple[float, float, float], gray: bool = False
    ) -> np.ndarray:
        """The camera's view of the floor: (h, w, 3) RGB or (h, w) grey uint8."""
        if gray:
            return camera_view(
                self.gray, self.image_to_texel(camera, pose), camera, self.floor_gray
            )
        return camera_view(self.rgb, self.image_to_texel(camera, pose), camera, FLOOR_RGB)


def floor_recipe(
    width: float, rnd: RandomizationConfig, rng: np.random.Generator | None, fixed_seed: int
) -> tuple[float, float, int]:
    """(tape width [m], texture std, mottling seed) of a floor: the nominal ``width`` and
    texture with ``fixed_seed`` if ``rng`` is None, else drawn per ``rnd`` from ``rng``."""
    texture, seed = FLOOR_TEXTURE_STD, fixed_seed
    if rng is not None:
        if rnd.line_width > 0:
            width *= 1.0 + rng.uniform(-rnd.line_width, rnd.line_width)
        if rnd.floor_texture > 0:
            texture += rng.uniform(0.0, rnd.floor_texture)
        seed = int(rng.integers(2**63))
    return (float(width), float(texture), seed)


def _floor_texture(
    width: int, height: int, rng: np.random.Generator, texture_std: float
) -> np.ndarray:
    """Light floor with low-frequency mottling: noise drawn at 1/8 scale, upsampled."""
    if texture_std <= 0:
        floor = np.empty((height, width, 3), np.uint8)
        floor[:] = FLOOR_RGB
        return floor
    coarse = rng.normal(0.0, texture_std, size=(height // 8 + 2, width // 8 + 2)).astype(np.float32)
    mottle = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR)
    # Per channel: saturate(|mottle + colour|) in one OpenCV pass, ten times faster than
    # NumPy's clip on a megapixel floor. The absolute value is harmless unless a shade
    # goes negative; bilinear upsampling stays within the coarse samples' range, so
    # that is known from them, and only then are negatives zeroed first.
    if float(coarse.min()) + min(FLOOR_RGB) >= 0:
        return cv2.merge([cv2.convertScaleAbs(mottle, beta=c) for c in FLOOR_RGB])
    channels = []
    for colour in FLOOR_RGB:
        _, shade = cv2.threshold(mottle + np.float32(colour), 0, 0, cv2.THRESH_TOZERO)
        channels.append(cv2.convertScaleAbs(shade))
    return cv2.merge(channels)


def perturb_image(
    image: np.ndarray,
    rng: np.random.Generator,
    noise: float,
    blur: float,
    brightness: float,
    contrast: float,
) -> np.ndarray:
    """Seeded photometric randomization of one camera image (see RandomizationConfig)."""
    out = image
    if blur > 0:
        sigma = float(rng.uniform(0.0, blur))
        if sigma > 0.05:
            out = cv2.GaussianBlur(out, (0, 0), sigma)
    if brightness > 0 or contrast > 0 or noise > 0:
        gain = 1.0 + float(rng.uniform(-contrast, contrast))
        bias = 255.0 * float(rng.uniform(-brightness, brightness))
        f: np.ndarray = out.astype(np.float32)  # (float32 stays float32: NEP 50)
        mean = float(f.mean())
        f = (f - mean) * gain + mean + bias
        if noise > 0:
            f += rng.normal(0.0, noise, size=f.shape).astype(np.float32)
        out = np.clip(f, 0, 255).astype(np.uint8)
    return out
