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

    def __init__(
        self,
        size: tuple[int, int],
        first_frame_after: float = 0.0,
        decode_time: float = 0.0,
        driver_stamp_age: float | None = None,
    ) -> None:
        self.size, self.props = size, {}
        self.first_frame_after = first_frame_after
        self.decode_time = decode_time  # [s] what retrieve() takes (MJPEG decoding)
        # [s] age at grab time of the capture stamp the driver reports (None: no stamp)
        self.driver_stamp_age = driver_stamp_age
        self.grabbed: list[float] = []  # when each grab() returned
        self.decoding: list[float] = []  # when each retrieve() began
        self.released = False

    def isOpened(self) -> bool:  # the cv2 API
        return True

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC and self.driver_stamp_age is not None and self.grabbed:
            return (self.grabbed[-1] - self.driver_stamp_age) * 1000.0
        return self.props.get(prop, 0.0)

    def grab(self) -> bool:
        # the device's frame rate (200 Hz), not a synchronisation of the test
        delay, self.first_frame_after = max(0.005, self.first_frame_after), 0.0
        time.sleep(delay)
        self.grabbed.append(time.monotonic())
        return True

    def retrieve(self) -> tuple[bool, np.ndarray]:
        self.decoding.append(time.monotonic())
        if self.decode_time:
            time.sleep(self.decode_time)  # the decoder's work, not a synchronisation
        w, h = self.size
        return True, np.zeros((h, w, 3), np.uint8)

    def read(self) -> tuple[bool, np.ndarray]:
        self.grab()
        return self.retrieve()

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


def test_webcam_frames_carry_the_capture_time_not_the_decoded_time(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    made = _fake_webcam(monkeypatch, (128, 96), decode_time=0.03)
    with WebcamSource(0, width=128, height=96) as cam:
        frame = cam.read(2.0)
    assert frame is not None
    cap = made[0]
    k = frame.index - 1  # grabs and decodes in order, one per frame
    assert cap.grabbed[k] <= frame.t <= cap.decoding[k]  # before the 30 ms of decoding


def test_webcam_frames_use_the_drivers_timestamp(monkeypatch: pytest.MonkeyPatch) -> None:
    made = _fake_webcam(monkeypatch, (128, 96), driver_stamp_age=0.02)
    with WebcamSource(0, width=128, height=96) as cam:
        frame = cam.read(2.0)
    assert frame is not None
    k = frame.index - 1
    assert frame.t == pytest.approx(made[0].grabbed[k] - 0.02, abs=1e-6)
