"""Camera sources: newest frame only, never twice, bounded waits, joinable threads."""

from __future__ import annotations

import math
import threading
import time

import cv2
import numpy as np
import pytest

from vpf_gym.real.camera_source import (
    CameraError,
    FrameSource,
    SyntheticSource,
    VideoFileSource,
    WebcamSource,
)
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.vision.camera import Camera


class _Counter(FrameSource):
    """Frames whose pixel value is their grab number, at about 200 Hz; ``reached`` is set
    once ``target`` frames have been grabbed."""

    def __init__(self) -> None:
        super().__init__("counter")
        self.n = 0
        self.target = math.inf
        self.reached = threading.Event()
        self.start()

    def _grab(self) -> np.ndarray:
        time.sleep(0.005)  # the device's frame rate
        self.n += 1
        if self.n >= self.target:
            self.reached.set()
        return np.full((4, 4, 3), self.n % 256, np.uint8)


def test_newest_frame_only_and_never_twice() -> None:
    with _Counter() as src:
        first = src.read(1.0)
        assert first is not None
        src.target = first.index + 10  # 9 more frames published: only the newest is kept
        assert src.reached.wait(5.0)
        second = src.read(1.0)
        assert second is not None and second.index > first.index + 5
        assert second.t > first.t
        assert src.dropped >= 5
        # nothing newer yet: immediately read again -> None or a strictly newer frame
        third = src.read(0.0)
        assert third is None or third.index > second.index


class _Fixed:
    def camera_image(self, camera: Camera, pose: tuple[float, float, float]) -> np.ndarray:
        return np.full((camera.height, camera.width, 3), 128, np.uint8)


def test_synthetic_source_stall_returns_none_within_timeout() -> None:
    src = SyntheticSource(SimDrive(t0=time.monotonic()), Camera.from_config(), _Fixed(), fps=50)
    try:
        assert src.read(1.0) is not None
        src.stall()
        src.read(0.05)  # a frame may have been in flight
        t0 = time.monotonic()
        assert src.read(0.2) is None
        assert 0.15 < time.monotonic() - t0 < 0.5
        src.resume()
        assert src.read(1.0) is not None
    finally:
        t0 = time.monotonic()
        src.close()
        assert time.monotonic() - t0 < 1.0


def test_video_file_source_replays_frames(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (32, 24))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG")
    for k in range(10):
        writer.write(np.full((24, 32, 3), 20 * k, np.uint8))
    writer.release()
    with VideoFileSource(path) as src:
        frames = [src.read(1.0) for _ in range(3)]
    assert all(f is not None and f.image.shape == (24, 32, 3) for f in frames)
    assert [f.index for f in frames] == sorted({f.index for f in frames})  # type: ignore[union-attr]


def test_unopenable_devices_raise_camera_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(CameraError, match="cannot open video file"):
        VideoFileSource(str(tmp_path / "missing.avi"))
    with pytest.raises(CameraError, match="cannot open camera"):
        WebcamSource("/dev/video-does-not-exist")


@pytest.mark.hardware
def test_webcam_buffer_size_is_honoured() -> None:
    with WebcamSource(0) as cam:
        assert cam.buffer_size == 1
        a, b = cam.read(2.0), cam.read(2.0)
        assert a is not None and b is not None and b.index > a.index


class _FakeCapture:
    """A ``cv2.VideoCapture`` stand-in whose driver picks the mode ``size`` (w, h)."""

    def __init__(self, size: tuple[int, int], first_frame_after: float = 0.0) -> None:
        self.size, self.props = size, {}
        self.first_frame_after = first_frame_after
        self.released = False

    def isOpened(self) -> bool:  # the cv2 API
        return True

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        return self.props.get(prop, 0.0)

    def read(self) -> tuple[bool, np.ndarray]:
        # the device's frame rate (200 Hz), not a synchronisation of the test
        delay, self.first_frame_after = max(0.005, self.first_frame_after), 0.0
        time.sleep(delay)
        w, h = self.size
        return True, np.zeros((h, w, 3), np.uint8)

    def release(self) -> None:
        self.released = True


def _fake_webcam(monkeypatch: pytest.MonkeyPatch, size: tuple[int, int], **kw) -> list:
    made: list[_FakeCapture] = []

    def factory(device: object) -> _FakeCapture:
        made.append(_FakeCapture(size, **kw))
        return made[-1]

    monkeypatch.setattr(cv2, "VideoCapture", factory)
    return made


def test_webcam_in_another_aspect_than_the_calibration_is_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # asked for 128x96 (4:3), the driver picks 1280x720 (16:9): resizing would distort
    # the image and silently invalidate the homography
    made = _fake_webcam(monkeypatch, (1280, 720))
    with pytest.raises(CameraError, match=r"1280x720.*128x96"):
        WebcamSource(0, width=128, height=96)
    assert made[0].released


def test_webcam_in_the_calibrations_aspect_is_resized_with_a_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    _fake_webcam(monkeypatch, (640, 480))
    with caplog.at_level("WARNING", logger="vpf_gym.real.camera_source"):
        with WebcamSource(0, width=128, height=96) as cam:
            frame = cam.read(1.0)
    assert frame is not None and frame.image.shape == (480, 640, 3)
    assert "640x480" in caplog.text and "128x96" in caplog.text


def test_webcam_mode_checked_at_a_late_first_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    # no frame within first_frame_timeout: construction goes on, and the first frame's
    # check fails the next read instead of a silent resize
    _fake_webcam(monkeypatch, (1280, 720), first_frame_after=0.3)
    with WebcamSource(0, width=128, height=96, first_frame_timeout=0.01) as cam:
        with pytest.raises(CameraError, match=r"1280x720.*128x96"):
            cam.read(5.0)
