"""A recording of the robot replayed as a backend of the task core, row by row.

:class:`ReplayBackend` plays back what :class:`~vpf_gym.real.recording.Recorder` saved
of a run on the robot: each period is the next recorded row, with its camera frame (and
whether it was fresh), its wheel encoder angles and the time they were differenced
over, and its link and camera health; the camera model is the recording's own
(its calibration). The task core then computes the same odometry, the same vision
estimate and the same reward as it did on the robot, so every agent can be
re-evaluated offline, frame for frame: one that acts as the recorded agent did gives
the recorded estimates, and policies that read v and omega get the recorded ones.
There is no clock: a replay runs as fast as the agent.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from vpf_gym.envs.backend import Measurement
from vpf_gym.real.backend import EXTRA_INFO
from vpf_gym.real.recording import Recording
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.estimator import FeatureEstimator

# Recorded columns that carry the odometry (RobotBackend's info): without them (an
# older recording) the replay reports no motion.
ODOMETRY = ("tacho1", "tacho2", "odometry_dt")


class ReplayBackend:
    """The rows of ``recording`` as a robot that drives exactly as it did.

    ``lost_frames`` consecutive fresh frames without the path end an episode, as on the
    robot. After the last row, the camera fault truncates the episode.
    """

    num = 1
    has_truth = False
    reports_truth = False
    extra_info = EXTRA_INFO

    def __init__(self, recording: Recording, lost_frames: int) -> None:
        self.recording = recording
        self.camera: Camera = recording.camera
        self.lost_frames = lost_frames
        self.row = 0
        columns = recording.columns
        n = len(recording)
        # a column the recording lacks: NaN, or 0 for counts and flags
        self._column = {
            key: columns.get(key, np.full(n, np.nan if dtype is float else 0))
            for key, dtype in EXTRA_INFO.items()
            if key != "fault"
        }
        self._angles = np.zeros((2, n))
        self._elapsed = np.full(n, math.nan)
        if all(key in columns for key in ODOMETRY):
            self._angles = np.stack([columns["tacho1"], columns["tacho2"]])
            self._elapsed = columns["odometry_dt"]

    @property
    def finished(self) -> bool:
        """Every recorded row was played."""
        return self.row >= len(self.recording) - 1

    def wait_for_path(self, timeout: float, estimator: FeatureEstimator) -> Any:
        """The first row (the recording's reset): its frame's features."""
        self.row = 0
        return estimator.update(self.recording.images[0])

    def stop(self) -> None:
        """Nothing to stop: a replay drives nothing."""

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------------ the protocol
    def advance(self, refs: np.ndarray | None, switch: float, rows: np.ndarray) -> None:
        self.row = min(self.row + 1, len(self.recording))

    def measure(self, rows: np.ndarray) -> Measurement:
        k = min(self.row, len(self.recording) - 1)
        over = self.row >= len(self.recording)
        fault = "camera" if over else ""
        fresh = bool(self._column["frame_fresh"][k] != 0) and not over
        if self.row == 0:
            fresh = True  # the reset's frame
        extra = {key: np.array([values[k]]) for key, values in self._column.items()}
        extra["frame_fresh"] = np.array([fresh])
        extra["fault"] = np.array([fault])
        extra["odometry_dt"] = np.array([self._elapsed[k]])
        elapsed = self._elapsed[k]
        return Measurement(
            angles=self._angles[:, k : k + 1].copy(),
            elapsed=np.array([elapsed if math.isfinite(elapsed) else 1.0]),
            wheel_speeds=np.full((2, 1), np.nan),
            pose=np.full((1, 3), np.nan),
            truth=None,
            fresh=np.array([fresh]),
            fault=np.array([fault]),
            extra=extra,
        )

    def images(self, rows: np.ndarray, gray: bool) -> dict[int, np.ndarray]:
        image = self.recording.images[min(self.row, len(self.recording) - 1)]
        return {0: cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if gray else image}

    def end_episode(self, rows: np.ndarray) -> None:
        """Nothing to stop."""
