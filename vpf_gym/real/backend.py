"""The robot as a backend of the task core: a link, an image source, the wall clock.

:class:`RobotBackend` runs one period on the monotonic clock (the command is sent, the
step's deadline waited for, the newest camera frame taken) and reports the wheels'
encoder angles with the time they were stamped, the frame, and the link's and the
camera's health. Over a real link it has no ground truth: the task core then estimates
progress from odometry, ends an episode after ``lost_frames`` fresh frames without the
path, and never reports success. A dry run (``link="sim"`` with the synthetic camera on
a known path) knows where its simulated robot is, so it reports the truth and ends at
the path's end as the simulator does.
"""

from __future__ import annotations

import math
import time
from typing import Any

import cv2
import numpy as np

from vpf_gym.config import TaskConfig
from vpf_gym.envs.backend import Measurement
from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.paths import Path
from vpf_gym.real.camera_source import Frame, FrameSource
from vpf_gym.real.health import FAULT_CODES, LoopStats
from vpf_gym.real.links import Link, SimLink, WheelState
from vpf_gym.real.links.worker import LinkWorker
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.estimator import FeatureEstimator

EXTRA_INFO: dict[str, Any] = {
    "overrun": float,  # [s] how late the step's deadline was met
    "frame_age": float,  # [s] deadline minus capture time of the frame used
    "frame_fresh": bool,  # a new frame arrived this step
    "rtt": float,  # [s] the link's last round trip
    "crc_errors": np.int64,
    "link_timeouts": np.int64,
    "io_errors": np.int64,
    "reconnects": np.int64,
    "frames_unread": np.int64,  # frames the grabber replaced unread (normal at 30 fps)
    "frame_timeouts": np.int64,  # steps without a fresh frame
    "lost_count": np.int64,  # consecutive fresh frames without the path
    # the odometry behind v and omega, so that a recording replays it exactly:
    "tacho1": float,  # [rad] right wheel angle of the wheel state used
    "tacho2": float,  # [rad] left wheel angle
    "odometry_dt": float,  # [s] the time the angles were differenced over
    "fault": "<U8",  # "" or "link" / "camera" / "overrun": the episode was cut short
    "fault_code": np.int64,  # health.FAULT_CODES of fault, for the CSV and the recording
    # the health of the run (vpf_gym.real.health)
    "odometry_age": float,  # [s] age of the wheel state when step returns
    "rtt_p50": float,  # [s] median round trip of the link's recent exchanges
    "rtt_p99": float,  # [s]
    "overruns": np.int64,  # steps whose command went out more than dt/2 late
    "max_period": float,  # [s] the longest step period since the reset
    "steps": np.int64,  # steps since the reset
    "frames": np.int64,  # frames the camera delivered
    "framing_errors": np.int64,
    "saturated": np.int64,  # device STATEs saying a reference was clipped
    "bad_frames": np.int64,  # frames the device dropped
    "command_expiries": np.int64,  # commands the I/O thread stopped: none came in time
}


def odometry_interval(previous: WheelState | None, state: WheelState, default: float) -> float:
    """The time [s] between two wheel states, over which their angles changed.

    On the device's own clock where both have it (``device_t``): the host's mapping of
    that clock (``t``) shifts whenever its offset estimate does, by tens of ms under
    load, which would bias the odometry's speeds by as much. Else on ``t``; ``default``
    for the first state or one not newer than ``previous``.
    """
    if previous is None:
        return default
    device = state.device_t - previous.device_t
    if device > 0.0:  # NaN (no device clock) compares False
        return device
    host = state.t - previous.t
    return host if host > 0.0 else default


class RobotBackend:
    """One robot over ``link`` seen by ``source`` through the ``camera`` model.

    ``task`` gives Ts; ``lost_frames`` consecutive fresh frames without the path end an
    episode; ``link_timeout`` [s] without a valid wheel state, ``camera_timeout`` [s]
    without a fresh frame or ``max_overruns`` late steps in a row cut it short
    (``fault``); ``frame_timeout`` [s] is the wait for a fresh frame after each
    deadline. ``sim_path``: the dry run's path (its truth). The link's I/O runs in its
    own thread (:class:`~vpf_gym.real.links.worker.LinkWorker`): a step hands it the
    command without waiting for the device, the thread keeps the device's lease alive
    and stops the motors when no new command comes within the lease, and the wheels are
    read afresh at the end of each step (ros_control's read, then update, then write).
    """

    num = 1
    extra_info = EXTRA_INFO
    reports_truth = False  # info holds what the robot sees, in a dry run too

    def __init__(
        self,
        link: Link,
        source: FrameSource,
        camera: Camera,
        task: TaskConfig,
        lost_frames: int,
        link_timeout: float,
        camera_timeout: float,
        frame_timeout: float,
        sim_path: Path | None,
        max_overruns: int = 5,
    ) -> None:
        self.link, self.source, self.camera, self.task = link, source, camera, task
        self.loop_stats = LoopStats(task.dt, max_overruns)  # raises on a bad count
        self.io = LinkWorker(link)  # the link's I/O, apart from the agent's compute
        self.lost_frames = lost_frames
        self.link_timeout, self.camera_timeout = link_timeout, camera_timeout
        self.frame_timeout = frame_timeout
        self.sim_path = sim_path if isinstance(link, SimLink) else None
        self.has_truth = self.sim_path is not None
        self.frame: Frame | None = None
        self._fresh = False
        self._overrun = 0.0
        self._deadline = time.monotonic()
        self._last_fresh = time.monotonic()
        self._started = self._last_fresh  # [s] when the episode's steps began
        self._frame_timeouts = 0
        self._angles = np.zeros((2, 1))  # [rad] at the last measurement
        self._state_used: WheelState | None = None  # the last wheel state measured from
        self._state: WheelState | None = None  # read at the end of the last step
        self._last_command = math.nan  # [s] when the previous step's command went out
        self._steps = 0  # steps (commands sent) since the reset

    # ------------------------------------------------------------------ episodes
    def wait_for_path(self, timeout: float, estimator: FeatureEstimator) -> Any:
        """After the reset routine: read frames until one shows the path or ``timeout``
        [s] passes; restart the step schedule. Returns the last ``PathFeatures`` (None
        without any frame)."""
        deadline = time.monotonic() + timeout
        features = None
        while time.monotonic() < deadline:
            frame = self.source.read(timeout=min(0.5, max(0.0, deadline - time.monotonic())))
            if frame is None:
                continue
            self.frame = frame
            features = estimator.update(self._resized(frame.image))
            if estimator.visible:
                break
        self._state = self.io.fresh_state()
        # the schedule (and the link's and camera's timeouts) start after that read
        now = time.monotonic()
        self._deadline = self._last_fresh = self._started = now
        self._fresh, self._overrun = self.frame is not None, 0.0
        self.loop_stats.start()
        self._last_command, self._steps = math.nan, 0
        return features

    # ------------------------------------------------------------------ the protocol
    def advance(self, refs: np.ndarray | None, switch: float, rows: np.ndarray) -> None:
        if refs is not None:
            if switch > 0:
                time.sleep(switch)  # the modelled compute time: hold the command back
            self.io.command(float(refs[0, 0]), float(refs[1, 0]))  # the I/O thread sends it
            self._steps += 1
        # Fixed-rate schedule on the monotonic clock; an overrun re-anchors the schedule
        # instead of trying to catch up with a burst of short steps.
        self._deadline += self.task.dt
        now = time.monotonic()
        if refs is not None:
            if not math.isnan(self._last_command):
                self.loop_stats.record(now - self._last_command, now - self._deadline)
            self._last_command = now
        self._overrun = max(0.0, now - self._deadline)
        if self._overrun > 0:
            self._deadline = now
        else:
            time.sleep(self._deadline - now)
        frame = self.source.read(timeout=self.frame_timeout)
        self._fresh = frame is not None
        if frame is not None:
            self.frame = frame
            self._last_fresh = time.monotonic()
        else:
            self._frame_timeouts += 1

    def measure(self, rows: np.ndarray) -> Measurement:
        # the wheels read at the end of the step, waiting at most a quarter period: a
        # dead link must not make the loop overrun
        measured = self.io.fresh_state(min(self.io.fresh_timeout, self.task.dt / 4))
        self._state = state = measured or self.io.latest_state()
        now = time.monotonic()
        fault = ""
        # no valid wheel state for link_timeout: counted from the episode's start while
        # none has come yet (a slow first reply under load is not yet a dead link)
        if now - (state.t if state is not None else self._started) > self.link_timeout:
            fault = "link"
        elif now - self._last_fresh > self.camera_timeout:
            fault = "camera"
        elif self.loop_stats.persistent:
            fault = "overrun"
        elapsed = self.task.dt
        speeds = np.zeros((2, 1))
        if state is not None:
            elapsed = odometry_interval(self._state_used, state, elapsed)
            self._state_used = state
            self._angles = np.array([[state.tacho1], [state.tacho2]])
            speeds = np.array([[state.speed1], [state.speed2]])
        pose = np.full((1, 3), np.nan)
        truth = None
        if isinstance(self.link, SimLink):  # a dry run knows where its robot is
            snap = self.link.drive.snapshot()
            pose[0] = snap.x, snap.y, snap.theta
            if self.sim_path is not None:
                truth = self._truth(self.sim_path, (snap.x, snap.y, snap.theta))
        st = self.link.stats
        frame_age = now - self.frame.t if self.frame is not None else math.inf
        extra = {
            "overrun": np.array([self._overrun]),
            "frame_age": np.array([frame_age]),
            "frame_fresh": np.array([self._fresh]),
            "rtt": np.array([st.last_rtt]),
            "crc_errors": np.array([st.crc_errors + st.device_crc_errors]),
            "link_timeouts": np.array([st.timeouts]),
            "io_errors": np.array([st.io_errors]),
            "reconnects": np.array([st.reconnects]),
            "frames_unread": np.array([self.source.dropped]),
            "frame_timeouts": np.array([self._frame_timeouts]),
            "fault": np.array([fault]),
            "tacho1": self._angles[0].copy(),
            "tacho2": self._angles[1].copy(),
            "odometry_dt": np.array([elapsed]),
            "fault_code": np.array([FAULT_CODES[fault]]),
            "odometry_age": np.array([now - state.t if state else math.inf]),
            "rtt_p50": np.array([self.link.rtt.percentile(50)]),
            "rtt_p99": np.array([self.link.rtt.percentile(99)]),
            "overruns": np.array([self.loop_stats.overruns]),
            "max_period": np.array([self.loop_stats.max_period]),
            "steps": np.array([self._steps]),
            "frames": np.array([self.source.delivered]),
            "framing_errors": np.array([st.framing_errors]),
            "saturated": np.array([st.saturated]),
            "bad_frames": np.array([st.device_bad_frames]),
            "command_expiries": np.array([self.io.command_expiries]),
        }
        return Measurement(
            angles=self._angles.copy(),
            elapsed=np.array([elapsed]),
            wheel_speeds=speeds,
            pose=pose,
            truth=truth,
            fresh=np.array([self._fresh]),
            fault=np.array([fault]),
            extra=extra,
        )

    def _truth(self, path: Path, pose: tuple[float, float, float]) -> dict[str, np.ndarray]:
        truth = horizon_truth(path, pose, self.camera, self.task.view_window)
        out = {key: np.array([truth[key]]) for key in ("Z", "theta_r", "curvature", "s")}
        out["visible"] = np.array([truth["visible"]])
        out["length"] = np.array([path.length])
        return out

    def stop(self) -> None:
        """Stop the motors (before a reset routine, at the end of an episode)."""
        self.io.stop()

    def close(self) -> None:
        """Stop the motors and end the I/O thread (the link is closed by its owner)."""
        self.io.stop()
        self.io.close()

    def images(self, rows: np.ndarray, gray: bool) -> dict[int, np.ndarray]:
        if self.frame is None:
            raise RuntimeError("no camera frame yet: call reset() first")
        image = self._resized(self.frame.image)
        return {0: cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if gray else image}

    def end_episode(self, rows: np.ndarray) -> None:
        # inside the last step: the I/O thread sends the STOP at once, but the step does
        # not wait for its acknowledgement (up to stop_wait); reset() and close() do
        self.io.request_stop()

    def _resized(self, image: np.ndarray) -> np.ndarray:
        """``image`` at the calibration's size (a webcam may deliver another mode)."""
        if image.shape[:2] != (self.camera.height, self.camera.width):
            image = cv2.resize(
                image, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA
            )
        return image
