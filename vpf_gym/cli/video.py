"""Record an env's ``rgb_array`` renders to an MP4 file with OpenCV (no extra dependency).

``vpf-gym run --video FILE.mp4`` wraps its env in :class:`VideoRecorder`: one frame
after ``reset`` and one after every ``step`` (the top-down picture with the camera
inset that ``VisualPathFollow-v0`` renders), at the env's ``render_fps`` (1 / Ts, real
time), encoded with the ``mp4v`` fourcc of ``cv2.VideoWriter``.
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import gymnasium as gym
import numpy as np


class VideoRecorder(gym.Wrapper):
    """Write ``env.render()`` after every ``reset`` and ``step`` to ``filename`` (.mp4).

    The env must have ``render_mode="rgb_array"``. ``fps`` defaults to the env's
    ``metadata["render_fps"]``. Frames of another size than the first (a new random
    path's floor) are resized to it. The file is complete after :meth:`close`;
    ``frames`` counts the frames written.
    """

    def __init__(self, env: gym.Env, filename: str | os.PathLike[str], fps: float | None = None):
        super().__init__(env)
        self.filename = os.fspath(filename)
        if not self.filename.lower().endswith(".mp4"):
            raise ValueError(f"video file must end in .mp4, got {self.filename!r}")
        if env.render_mode != "rgb_array":
            raise ValueError(
                f"VideoRecorder needs an env made with render_mode='rgb_array', "
                f"got {env.render_mode!r}"
            )
        self.fps = float(fps or env.metadata.get("render_fps", 5.0))
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        self.frames = 0
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None  # (width, height) [px]

    def reset(self, **kwargs: Any):
        out = self.env.reset(**kwargs)
        self._write(self.env.render())  # type: ignore[arg-type]  # rgb_array: an image
        return out

    def step(self, action: Any):
        out = self.env.step(action)
        self._write(self.env.render())  # type: ignore[arg-type]  # rgb_array: an image
        return out

    def _write(self, frame: np.ndarray | None) -> None:
        if frame is None:
            return
        if self._writer is None:
            height, width = frame.shape[:2]
            folder = os.path.dirname(self.filename)
            if folder:
                os.makedirs(folder, exist_ok=True)
            fourcc = cv2.VideoWriter.fourcc(*"mp4v")
            self._writer = cv2.VideoWriter(self.filename, fourcc, self.fps, (width, height))
            if not self._writer.isOpened():
                self._writer = None
                raise OSError(f"cannot write a {width} x {height} mp4v video to {self.filename}")
            self._size = (width, height)
        assert self._size is not None
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        super().close()
