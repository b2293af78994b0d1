"""The floor: a top-down raster of the tape path, and the synthetic camera image.

The floor is rasterised once per reset (light, mildly mottled floor, dark tape) at
``RESOLUTION`` metres per texel. Each step the camera image is one
``cv2.warpPerspective`` of that raster: the composition
texture <- world <- robot <- image of the robot pose and the inverse ground-to-image
homography of the camera, passed with ``WARP_INVERSE_MAP`` so OpenCV inverts nothing.
"""

from __future__ import annotations

import cv2
import numpy as np

from vpf_gym.paths import Path
from vpf_gym.vision.camera import Camera

RESOLUTION = 0.002  # [m/texel] floor raster resolution (the tape is ~10 texels wide)
MARGIN = 0.7  # [m] floor drawn around the path: more than the camera's reach (~0.53 m)
FLOOR_RGB = (206, 200, 188)  # light grey-beige floor
TAPE_RGB = (38, 38, 44)  # black electrical tape
FLOOR_TEXTURE_STD = 5.0  # [grey levels] mild mottling of the default floor
_SUBPIXEL_BITS = 4  # cv2 drawing shift: 1/16 texel precision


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
        self.world_to_texel = np.array(
            [
                [1.0 / RESOLUTION, 0.0, -self.origin[0] / RESOLUTION],
                [0.0, -1.0 / RESOLUTION, self.top / RESOLUTION],
                [0.0, 0.0, 1.0],
            ]
        )
        self.rgb = _floor_texture(width, height, rng, texture_std)
        pts = self.to_texel(path.xy)
        thickness = max(1, round(line_width / RESOLUTION))
        cv2.polylines(
            self.rgb,
            [np.round(pts * (1 << _SUBPIXEL_BITS)).astype(np.int32)],
            isClosed=False,
            color=TAPE_RGB,
            thickness=thickness,
            lineType=cv2.LINE_AA,
            shift=_SUBPIXEL_BITS,
        )
        self.gray = cv2.cvtColor(self.rgb, cv2.COLOR_RGB2GRAY)
        # Grey level of the bare floor, for the view beyond the raster's edge.
        self.floor_gray = int(
            cv2.cvtColor(np.array([[FLOOR_RGB]], np.uint8), cv2.COLOR_RGB2GRAY)[0, 0]
        )

    def to_texel(self, xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) [m] -> texel coordinates (N, 2)."""
        m = self.world_to_texel
        return np.asarray(xy) @ m[:2, :2].T + m[:2, 2]

    def image_to_texel(self, camera: Camera, pose: tuple[float, float, float]) -> np.ndarray:
        """3x3 map from camera pixels to floor texels for a robot at ``pose``."""
        x, y, theta = pose
        c, s = np.cos(theta), np.sin(theta)
        robot_to_world = np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])
        return self.world_to_texel @ robot_to_world @ camera.inverse

    def camera_image(
        self, camera: Camera, pose: tuple[float, float, float], gray: bool = False
    ) -> np.ndarray:
        """The camera's view of the floor: (h, w, 3) RGB or (h, w) grey uint8."""
        src = self.gray if gray else self.rgb
        border = self.floor_gray if gray else FLOOR_RGB
        return cv2.warpPerspective(
            src,
            self.image_to_texel(camera, pose),
            (camera.width, camera.height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=border,
        )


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
        f = out.astype(np.float32)
        mean = float(f.mean())
        f = (f - mean) * gain + mean + bias
        if noise > 0:
            f += rng.normal(0.0, noise, size=f.shape).astype(np.float32)
        out = np.clip(f, 0, 255).astype(np.uint8)
    return out
