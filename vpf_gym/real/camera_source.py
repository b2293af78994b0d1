"""Camera sources for the real robot env: a webcam, a video file, a synthetic camera.

Every source is a grabber thread that keeps **only the newest frame** together with its
capture time (``time.monotonic()`` [s]); :meth:`FrameSource.read` hands each frame out
at most once and waits (bounded by a timeout) for a newer one. That way the control
loop never processes a stale, buffered image, and a camera that stops delivering shows
up as ``read()`` returning ``None`` -- never as a hang.

Images are RGB uint8 (H, W, 3).

* :class:`WebcamSource` -- ``cv2.VideoCapture`` with ``CAP_PROP_BUFFERSIZE`` set to 1
  and read back (``buffer_size`` holds what the driver reports; backends that ignore
  the property are logged), frames grabbed continuously so the driver's queue never
  fills. A frame is stamped with the driver's capture time where the backend gives one
  on the monotonic clock (V4L2's buffer timestamp, ``CAP_PROP_POS_MSEC``), else with
  the time ``grab()`` returned -- before the decoding of ``retrieve()``, not after it.
  The driver may pick another mode than the size asked for: the first frame is checked,
  and a different aspect ratio is a :class:`CameraError` naming both sizes.
* :class:`VideoFileSource` -- replays a file at its frame rate (for offline dry runs).
* :class:`SyntheticSource` -- renders the view of the simulated robot
  (:class:`~vpf_gym.real.sim_robot.SimDrive`, the simulator's pymunk robot) through the
  :class:`~vpf_gym.vision.camera.Camera` (the sim env's renderer,
  :class:`vpf_gym.vision.tape_render.TapeScene`);
  :meth:`SyntheticSource.stall` makes it stop delivering (fault injection).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.vision.camera import Camera

logger = logging.getLogger(__name__)


class CameraError(RuntimeError):
    """A camera or video file that cannot be opened."""


@dataclass(frozen=True)
class Frame:
    """One captured image."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    t: float  # [s] monotonic capture time
    index: int  # 1, 2, ... in capture order; gaps mean frames were replaced unread


class FrameSource:
    """Base grabber: a thread calls :meth:`_grab` and publishes the newest frame.

    Counters: ``captured`` (frames grabbed), ``delivered`` (frames handed out),
    ``dropped`` (frames replaced before anyone read them), ``failures`` (grab errors).
    A subclass may check the first image (:meth:`_check_first`); if that raises a
    :class:`CameraError` the grabber stops and every :meth:`read` raises it (``error``).
    """

    def __init__(self, name: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._handed = 0  # index of the last frame handed out
        self.captured = 0
        self.delivered = 0
        self.dropped = 0
        self.failures = 0
        self.error: CameraError | None = None  # a defect found by _check_first
        self._first_checked = threading.Event()  # the first image was checked (or failed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> FrameSource:
        self._thread.start()
        return self

    def _grab(self) -> np.ndarray | tuple[np.ndarray, float] | None:
        """Block until the next image is available; None on a failed grab.

        May return ``(image, capture_time)`` when the capture instant is known better
        than "now" (the default).
        """
        raise NotImplementedError

    def _check_first(self, image: np.ndarray) -> None:
        """Check the first grabbed image; raise :class:`CameraError` if it is unusable."""

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                image = self._grab()
            except Exception:  # a broken driver must not kill the thread silently
                logger.exception("%s: grab failed", self._thread.name)
                image = None
            if image is None:
                self.failures += 1
                self._stop.wait(0.01)
                continue
            if isinstance(image, tuple):
                image, t = image
            else:
                t = self.clock()
            if not self._first_checked.is_set():
                try:
                    self._check_first(image)
                except CameraError as exc:
                    with self._cond:
                        self.error = exc
                        self._stop.set()
                        self._cond.notify_all()
                    self._first_checked.set()
                    return
                self._first_checked.set()
            with self._cond:
                self.captured += 1
                if self._latest is not None and self._latest.index > self._handed:
                    self.dropped += 1
                self._latest = Frame(image, t, self.captured)
                self._cond.notify_all()

    def read(self, timeout: float = 0.5) -> Frame | None:
        """The newest frame not yet handed out, waiting up to ``timeout`` [s]; else None.

        Raises the source's :attr:`error` (a :class:`CameraError`) once it has one.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._latest is None or self._latest.index <= self._handed:
                if self.error is not None:
                    raise self.error
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(remaining)
            frame = self._latest
            self._handed = frame.index
            self.delivered += 1
            return frame

    def close(self, timeout: float = 2.0) -> None:
        """Stop the grabber thread (joined within ``timeout`` [s]) and release the device."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._release()

    def _release(self) -> None:
        """Free the device (subclasses)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class WebcamSource(FrameSource):
    """A V4L2/DirectShow webcam through ``cv2.VideoCapture`` (index or device path).

    ``width``/``height`` [px] and ``fps`` are requested from the driver, which may pick
    another mode (the nearest it has). When both sizes are given the first frame is
    checked: a different aspect ratio (beyond 1 %) cannot be resized into the requested
    image without distorting it -- nor, for the env, without invalidating the
    calibration's homography -- and is a :class:`CameraError` naming both sizes
    (``size_source`` says where the requested size came from, in that message); the
    same aspect ratio at another size is logged once, and the env resizes the frames.
    The constructor waits up to ``first_frame_timeout`` [s] for that first frame, so the
    error comes from construction; a first frame that comes later is checked too, and
    a mismatch then makes every :meth:`read` raise it.
    """

    def __init__(
        self,
        device: int | str = 0,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        buffer_size: int = 1,
        first_frame_timeout: float = 5.0,
        size_source: str = "requested",
    ) -> None:
        super().__init__(f"webcam-{device}")
        self.device = device
        self.width, self.height, self.size_source = width, height, size_source
        self.cap = cv2.VideoCapture(device)
        if not self.cap.isOpened():
            raise CameraError(f"cannot open camera {device!r} (index or device path)")
        # Ask the driver to queue at most one frame, and read back what it agreed to:
        # many backends silently ignore this, then only the grabber thread saves us.
        self.cap.set(cv2.CAP_PROP_BUFFERSIZE, buffer_size)
        self.buffer_size = int(self.cap.get(cv2.CAP_PROP_BUFFERSIZE))
        if self.buffer_size != buffer_size:
            logger.warning(
                "camera %r: CAP_PROP_BUFFERSIZE=%d requested, driver reports %d; "
                "relying on continuous grabbing",
                device,
                buffer_size,
                self.buffer_size,
            )
        if width:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            self.cap.set(cv2.CAP_PROP_FPS, fps)
        self.start()
        if not self._first_checked.wait(first_frame_timeout):
            logger.warning(
                "camera %r: no frame within %.1f s; its size is checked when one arrives",
                device,
                first_frame_timeout,
            )
        elif self.error is not None:
            self.close()
            raise self.error

    def _check_first(self, image: np.ndarray) -> None:
        if not (self.width and self.height):
            return
        h, w = image.shape[:2]
        want_w, want_h = int(self.width), int(self.height)
        if (w, h) == (want_w, want_h):
            return
        delivered = f"{w}x{h} frames (aspect {w / h:.3f})"
        wanted = f"the {self.size_source} {want_w}x{want_h} (aspect {want_w / want_h:.3f})"
        if abs(w * want_h - h * want_w) > 0.01 * h * want_w:
            raise CameraError(
                f"camera {self.device!r} delivers {delivered}, not {wanted}: resizing "
                "would distort the image (and invalidate a calibration's homography). "
                "Pick a camera mode with that aspect ratio (v4l2-ctl --list-formats-ext "
                "lists them) or calibrate with images of this mode"
            )
        logger.warning(
            "camera %r delivers %s, not %s: same aspect ratio, frames are resized",
            self.device,
            delivered,
            wanted,
        )

    def _grab(self) -> tuple[np.ndarray, float] | None:
        if not self.cap.grab():  # waits for the driver's next buffer, does not decode
            return None
        grabbed = self.clock()
        ok, bgr = self.cap.retrieve()  # decodes (MJPEG: several ms at 640x480)
        if not ok or bgr is None:
            return None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), self._capture_time(grabbed)

    def _capture_time(self, grabbed: float) -> float:
        """The driver's capture time [s] when it is on our clock, else ``grabbed``.

        V4L2 reports the buffer's timestamp (CLOCK_MONOTONIC, in ms) as
        ``CAP_PROP_POS_MSEC``; other backends report a position in the stream or 0. A
        value within 1 s before the grab is taken as the capture instant.
        """
        try:
            driver = float(self.cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        except Exception:  # a backend without the property
            return grabbed
        if grabbed - 1.0 <= driver <= grabbed:
            return driver
        return grabbed

    def _release(self) -> None:
        self.cap.release()


class VideoFileSource(FrameSource):
    """Replay a video file in real time (at its own frame rate, or ``fps``)."""

    def __init__(self, path: str, fps: float | None = None, loop: bool = False) -> None:
        super().__init__(f"video-{path}")
        self.cap = cv2.VideoCapture(path)
        if not self.cap.isOpened():
            raise CameraError(f"cannot open video file {path!r}")
        file_fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (file_fps if file_fps and file_fps > 0 else 30.0))
        self.loop = loop
        self.finished = False
        self._next = time.monotonic()
        self.start()

    def _grab(self) -> np.ndarray | None:
        delay = self._next - time.monotonic()
        if delay > 0 and self._stop.wait(delay):
            return None
        self._next = max(self._next + 1.0 / self.fps, time.monotonic() - 1.0 / self.fps)
        ok, bgr = self.cap.read()
        if not ok and self.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, bgr = self.cap.read()
        if not ok:
            self.finished = True
            self._stop.wait(0.05)
            return None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def _release(self) -> None:
        self.cap.release()


class SyntheticSource(FrameSource):
    """A camera on a simulated robot: renders its view of a floor at ``fps``.

    ``floor`` is anything with ``camera_image(camera, pose) -> RGB image`` (the sim
    env's :class:`vpf_gym.vision.tape_render.TapeScene`, or the raster
    :class:`vpf_gym.envs.ground.Floor`); the pose comes from ``drive`` at the
    capture instant (the drive is advanced to the source's clock first).
    ``latency`` [s] delays publication like a real USB camera's exposure + transfer.
    """

    def __init__(
        self,
        drive: SimDrive,
        camera: Camera,
        floor: object,
        fps: float = 30.0,
        latency: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__("synthetic-camera", clock)
        if not 0.0 < fps <= 1000.0:
            raise ValueError(f"fps must be in (0, 1000] Hz, got {fps}")
        self.drive, self.camera, self.floor = drive, camera, floor
        self.fps, self.latency = fps, latency
        self._stalled = threading.Event()
        self._next = clock()
        self.start()

    def stall(self) -> None:
        """Stop delivering frames (the USB camera hung) until :meth:`resume`."""
        self._stalled.set()

    def resume(self) -> None:
        self._stalled.clear()

    def _grab(self) -> tuple[np.ndarray, float] | None:
        wait = self._next - self.clock()
        if wait > 0 and self._stop.wait(wait):
            return None
        self._next = max(self._next + 1.0 / self.fps, self.clock() - 1.0 / self.fps)
        if self._stalled.is_set():
            self._stop.wait(1.0 / self.fps)
            return None
        t = self.clock()
        self.drive.advance_to(t)
        s = self.drive.snapshot()
        image = self.floor.camera_image(self.camera, (s.x, s.y, s.theta))  # type: ignore[attr-defined]
        if self.latency > 0 and self._stop.wait(self.latency):
            return None
        return np.ascontiguousarray(image), t


def frame_age(frame: Frame | None, now: float | None = None) -> float:
    """Age [s] of a frame at ``now`` (monotonic); inf for no frame."""
    if frame is None:
        return math.inf
    return (time.monotonic() if now is None else now) - frame.t
