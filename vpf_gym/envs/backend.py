"""What the task core asks of a backend: advance the world by a command, then measure it.

A backend is the part of an env that differs between the simulator, the vector env,
the robot and a replay: :class:`vpf_gym.envs.sim_backend.SimBackend` (pymunk robots,
floor rasters, ground truth; one robot or N), :class:`vpf_gym.real.backend.RobotBackend`
(a link and an image source, on the wall clock). The core
(:class:`vpf_gym.envs.core.TaskCore`) owns the episode: the command, the compute delay
and the frames it drops, odometry, the vision estimate, progress, termination, reward
and the :mod:`~vpf_gym.envs.step_info` report. Every method takes ``rows``, an (N,)
bool mask of the sub-envs it concerns (the single env and the robot have N = 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from vpf_gym.vision.path_features import FeatureBatch


@dataclass
class Measurement:
    """What a backend measured at the end of one period, for all N rows.

    ``angles`` (2, N) [rad] the wheel encoders' angles (right, left), ``elapsed`` (N,)
    [s] the time they were differenced over since the previous measurement (the
    simulator: Ts exactly; the robot: the device's clock), ``wheel_speeds`` (2, N)
    [rad/s], ``pose`` (N, 3) [m, m, rad] (NaN where unknown), ``truth`` the ground truth
    at the horizon line (``Z``, ``theta_r``, ``curvature``, ``s``, ``visible``, ``length``
    arrays (N,)) or None for a backend without it, ``fresh`` (N,) bool: a new camera
    frame arrived this period (always, on the simulator), ``fault`` (N,) str: "" or why
    the episode must be truncated (the robot's "link" / "camera"; None for a backend
    that has no faults, the simulator), ``extra`` further
    (N,) info columns of the backend (the robot's link and camera health).
    """

    angles: np.ndarray
    elapsed: np.ndarray
    wheel_speeds: np.ndarray
    pose: np.ndarray
    truth: dict[str, np.ndarray] | None
    fresh: np.ndarray
    fault: np.ndarray | None
    extra: dict[str, np.ndarray] = field(default_factory=dict)


class Frames(dict[int, np.ndarray]):
    """Camera images by row index (what :meth:`Backend.images` returns). ``batch``: the
    same images as one array (M, h, w, C) in the dict's order, when the backend drew
    them so (the simulator), else None; a batch of frames is then copied and read by
    the vision module in one piece. ``features``: their vision estimate, when the
    backend read each image as it drew it (the simulator, given an extractor)."""

    batch: np.ndarray | None = None
    in_place: bool = False  # drawn straight into the observation batch given to the backend
    features: FeatureBatch | None = None  # their vision estimate, read as they were drawn


class Backend(Protocol):
    """The world behind the task core (N sub-envs).

    ``num`` N; ``has_truth`` whether :meth:`measure` reports ground truth (then
    progress and the end of the path come from it; without, progress is odometry's
    v cos(theta_r) Ts and an episode never succeeds: the robot has no map of the tape);
    ``reports_truth`` whether ``info``'s ``Z``, ``theta_r``, ``curvature`` and
    ``path_visible`` are the truth (the simulator) or the vision estimate (the robot,
    a dry run included, so that every recording of the robot replays alike);
    ``lost_frames`` how many consecutive frames without the path end an episode;
    ``extra_info`` the dtypes of the backend's extra info columns.
    """

    num: int
    has_truth: bool
    reports_truth: bool
    lost_frames: int
    extra_info: dict[str, Any]

    def advance(self, refs: np.ndarray | None, switch: float, rows: np.ndarray) -> None:
        """Run one period Ts on the rows' current wheel references; with ``refs`` (2, N)
        [rad/s] switch to them ``switch`` [s] into the period (the compute delay)."""

    def measure(self, rows: np.ndarray) -> Measurement:
        """The state of the world at the end of the period just run."""

    def images(self, rows: np.ndarray, gray: bool) -> dict[int, np.ndarray]:
        """The camera images of ``rows`` at the last measurement, by row index: RGB uint8
        (h, w, 3) or grey (h, w), as a dict or :class:`Frames`. The simulator draws them
        now (from each scene's random stream); the robot returns the last frame it
        received."""

    def end_episode(self, rows: np.ndarray) -> None:
        """The episodes of ``rows`` ended (the robot stops its motors)."""
