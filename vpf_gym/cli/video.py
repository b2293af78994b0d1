"""Record an env's ``rgb_array`` renders to an H.264 MP4 or an animated GIF.

``vpf-gym run --video FILE.mp4`` (or ``FILE.gif``) wraps its env in
:class:`VideoRecorder`: one frame after ``reset`` and one after every ``step`` (the
top-down picture with the camera inset that ``VisualPathFollow-v1`` renders), at the
env's ``render_fps`` (1 / Ts, real time). MP4 files are H.264 (``libx264``,
``yuv420p``: what browsers play inline), encoded by the ffmpeg that the
``imageio-ffmpeg`` package ships (the ``video`` extra: ``pip install "vpf_gym[video]"``);
GIFs are written with Pillow (installed with matplotlib), needing nothing more.
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

FORMATS = (".mp4", ".gif")
VIDEO_EXTRA = 'pip install "vpf_gym[video]"'  # installs imageio-ffmpeg (H.264 MP4)


class VideoRecorder(gym.Wrapper):
    """Write ``env.render()`` after every ``reset`` and ``step`` to ``filename``.

    ``filename`` ends in ``.mp4`` (H.264 through imageio-ffmpeg) or ``.gif`` (Pillow).
    The env must have ``render_mode="rgb_array"``. ``fps`` defaults to the env's
    ``metadata["render_fps"]``. Frames of another size than the first (a new random
    path's floor) are resized to it; an MP4's odd width or height is padded by one
    pixel (H.264 in yuv420p needs even sizes). The file is complete after
    :meth:`close`; ``frames`` counts the frames written.
    """

    def __init__(self, env: gym.Env, filename: str | os.PathLike[str], fps: float | None = None):
        super().__init__(env)
        self.filename = os.fspath(filename)
        self.format = os.path.splitext(self.filename)[1].lower()
        if self.format not in FORMATS:
            raise ValueError(f"video file must end in .mp4 or .gif, got {self.filename!r}")
        if env.render_mode != "rgb_array":
            raise ValueError(
                f"VideoRecorder needs an env made with render_mode='rgb_array', "
                f"got {env.render_mode!r}"
            )
        self.fps = float(fps or env.metadata.get("render_fps", 5.0))
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if self.format == ".mp4":
            _imageio_ffmpeg()  # fail now, naming the extra, not after the run
        self.frames = 0
        self._writer: Any = None  # imageio-ffmpeg's frame generator (MP4)
        self._gif: list[np.ndarray] = []  # frames of a GIF, written on close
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
        if self._size is None:
            height, width = frame.shape[:2]
            folder = os.path.dirname(self.filename)
            if folder:
                os.makedirs(folder, exist_ok=True)
            self._size = (width, height)
            if self.format == ".mp4":
                self._open_mp4(width + width % 2, height + height % 2)
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size, interpolation=cv2.INTER_AREA)
        frame = np.ascontiguousarray(frame[..., :3], dtype=np.uint8)
        if self.format == ".gif":
            self._gif.append(frame)
        else:
            h, w = frame.shape[:2]
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            self._writer.send(frame)
        self.frames += 1

    def _open_mp4(self, width: int, height: int) -> None:
        self._writer = _imageio_ffmpeg().write_frames(
            self.filename,
            (width, height),
            fps=self.fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            macro_block_size=2,  # keep the size (even already): no rescaling
            output_params=["-movflags", "+faststart"],  # playable while it downloads
        )
        self._writer.send(None)  # start ffmpeg

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._gif:
            from PIL import Image

            images = [Image.fromarray(f) for f in self._gif]
            images[0].save(
                self.filename,
                save_all=True,
                append_images=images[1:],
                duration=round(1000 / self.fps),  # [ms] per frame
                loop=0,
            )
            self._gif = []
        super().close()


def _imageio_ffmpeg() -> Any:
    """The imageio_ffmpeg module, or ``DependencyNotInstalled`` naming the extra."""
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise gym.error.DependencyNotInstalled(
            f"an H.264 MP4 needs imageio-ffmpeg ({exc}): {VIDEO_EXTRA}, or write a .gif"
        ) from exc
    return imageio_ffmpeg
