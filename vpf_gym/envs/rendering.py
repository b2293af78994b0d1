"""Top-down picture of an episode: floor, path, robot, camera footprint, trail, camera inset.

Used by ``render_mode="rgb_array"`` (returns the picture) and ``"human"`` (shows it in
a pygame window; install the ``pygame`` package for that mode). Without a display (no
``DISPLAY``/``WAYLAND_DISPLAY``, e.g. over plain ssh or in CI) SDL silently opens an
off-screen window instead: the frames are drawn but nothing is shown, so the first such
window of the process warns. Choosing a headless driver on purpose
(``SDL_VIDEODRIVER=dummy``) is not warned about.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from vpf_gym.config import RobotConfig
from vpf_gym.envs.ground import Floor
from vpf_gym.paths import Path
from vpf_gym.vision.camera import Camera

MAX_SIDE = 640  # [px] longest side of the picture
BODY_LENGTH, BODY_WIDTH = 0.18, 0.12  # [m] drawn robot body
TRAIL_RGB, ROBOT_RGB, FOOTPRINT_RGB, HORIZON_RGB = (
    (30, 110, 230),
    (220, 60, 40),
    (40, 170, 80),
    (250, 170, 0),
)
# SDL video drivers that open no visible window
HEADLESS_DRIVERS = frozenset({"offscreen", "dummy"})
NO_DISPLAY_MESSAGE = (
    'render_mode="human": no display found (SDL video driver "{driver}"), so the window '
    "is off-screen and nothing will be shown. Run where a display is available (a desktop "
    'session, or ssh -X with DISPLAY set), or use render_mode="rgb_array" to get the '
    "frames as arrays (SDL_VIDEODRIVER=dummy runs headless on purpose, without this warning)."
)
_warned_no_display = False  # warn once per process, not once per episode or env


class TopDownRenderer:
    """Draws frames of one floor; keeps a downscaled copy of the floor raster."""

    def __init__(self, floor: Floor, path: Path, robot: RobotConfig, mode: str) -> None:
        self.floor, self.path, self.robot, self.mode = floor, path, robot, mode
        h, w = floor.rgb.shape[:2]
        self.scale = min(1.0, MAX_SIDE / max(h, w))  # picture px per texel
        size = (max(1, round(w * self.scale)), max(1, round(h * self.scale)))
        self.background = cv2.resize(floor.rgb, size, interpolation=cv2.INTER_AREA)
        self._window: Any = None  # a pygame Surface (pygame is imported lazily)

    def _px(self, xy: np.ndarray) -> np.ndarray:
        return np.round(self.floor.to_texel(np.atleast_2d(xy)) * self.scale).astype(np.int32)

    def draw(
        self,
        pose: tuple[float, float, float],
        trail: Sequence[tuple[float, float]],
        camera: Camera,
        camera_image: np.ndarray,
        truth: dict[str, Any],
    ) -> np.ndarray:
        x, y, theta = pose
        c, s = np.cos(theta), np.sin(theta)
        to_world = np.array([[c, -s], [s, c]])
        frame = self.background.copy()
        if len(trail) > 1:
            cv2.polylines(frame, [self._px(np.asarray(trail))], False, TRAIL_RGB, 2, cv2.LINE_AA)
        footprint = camera.footprint @ to_world.T + (x, y)
        cv2.polylines(frame, [self._px(footprint)], True, FOOTPRINT_RGB, 1, cv2.LINE_AA)
        y_min, y_max = camera.horizon_y_range
        horizon = np.array([[camera.H, y_min], [camera.H, y_max]]) @ to_world.T + (x, y)
        h0, h1 = self._px(horizon)
        cv2.line(frame, tuple(h0), tuple(h1), HORIZON_RGB, 1, cv2.LINE_AA)
        body = np.array(
            [
                [-BODY_LENGTH / 2, -BODY_WIDTH / 2],
                [BODY_LENGTH / 2, -BODY_WIDTH / 2],
                [BODY_LENGTH / 2, BODY_WIDTH / 2],
                [-BODY_LENGTH / 2, BODY_WIDTH / 2],
            ]
        )
        cv2.fillPoly(frame, [self._px(body @ to_world.T + (x, y))], ROBOT_RGB, cv2.LINE_AA)
        nose = np.array([[0.0, 0.0], [BODY_LENGTH / 2, 0.0]]) @ to_world.T + (x, y)
        n0, n1 = self._px(nose)
        cv2.line(frame, tuple(n0), tuple(n1), (255, 255, 255), 2, cv2.LINE_AA)
        if truth.get("visible"):
            p_r = np.array([camera.H, -truth["Z"]]) @ to_world.T + (x, y)
            cv2.circle(frame, tuple(self._px(p_r)[0]), 3, HORIZON_RGB, -1, cv2.LINE_AA)
        self._inset(frame, camera_image, camera, self._px(np.array([x, y]))[0])
        if self.mode == "human":
            self._show(frame)
        return frame

    @staticmethod
    def _inset(frame: np.ndarray, image: np.ndarray, camera: Camera, robot_px: np.ndarray) -> None:
        """Paste the camera image (horizon row marked) into the corner farthest from the robot.

        A fixed corner would hide the robot whenever it drives there (on a long, flat
        path the start is always under a top-left inset).
        """
        h, w = frame.shape[:2]
        zoom = max(1, min(3, (w // 3) // image.shape[1]))
        inset = cv2.resize(image, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
        row = round((camera.horizon_row + 0.5) * zoom)
        cv2.line(inset, (0, row), (inset.shape[1] - 1, row), HORIZON_RGB, 1)
        ih, iw = min(inset.shape[0], h - 4), min(inset.shape[1], w - 4)
        corners = [(2, 2), (w - 2 - iw, 2), (2, h - 2 - ih), (w - 2 - iw, h - 2 - ih)]
        x0, y0 = max(
            corners,
            key=lambda c: np.hypot(c[0] + iw / 2 - robot_px[0], c[1] + ih / 2 - robot_px[1]),
        )
        frame[y0 : y0 + ih, x0 : x0 + iw] = inset[:ih, :iw]
        cv2.rectangle(frame, (x0 - 1, y0 - 1), (x0 + iw, y0 + ih), (0, 0, 0), 1)

    def _show(self, frame: np.ndarray) -> None:
        try:
            import pygame
        except ImportError as exc:  # pragma: no cover - depends on the install
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'render_mode="human" needs pygame: pip install "vpf_gym[human]"'
            ) from exc
        if self._window is None:
            pygame.display.init()  # only the display: pygame.init() also opens audio
            self._window = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            pygame.display.set_caption("VisualPathFollow-v1")
            _warn_if_headless(pygame.display.get_driver(), os.environ.get("SDL_VIDEODRIVER"))
        pygame.event.pump()
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self._window.blit(surface, (0, 0))
        pygame.display.flip()

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None


def _warn_if_headless(driver: str, requested: str | None) -> None:
    """Warn (once per process) when SDL fell back to a driver that shows nothing.

    ``requested`` is ``$SDL_VIDEODRIVER`` (a comma-separated list, or None): a headless
    driver named there was chosen on purpose.
    """
    global _warned_no_display
    chosen = {name.strip().lower() for name in (requested or "").split(",")}
    if driver in HEADLESS_DRIVERS and driver not in chosen and not _warned_no_display:
        _warned_no_display = True
        warnings.warn(NO_DISPLAY_MESSAGE.format(driver=driver), RuntimeWarning, stacklevel=2)
