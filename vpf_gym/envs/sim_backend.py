"""The simulator as a backend of the task core: N pymunk robots, their scenes, the truth.

:class:`SimBackend` holds N :class:`~vpf_gym.envs.scene.Scene` s (path, floor, random
stream) and the robots in array state: for the single env one
:class:`~vpf_gym.envs.world.DiffDriveRobot` and the scalar ground truth
(:func:`~vpf_gym.envs.ground_truth.horizon_truth`), the model's reference; for the
vector env (``batched=True``) the inner-loop tick compiled over all robots
(:class:`~vpf_gym.envs.batch_world.RobotBatch`, bit-identical to the scalar tick; up to
``SCALAR_TICK_MAX`` robots the scalar tick per robot, which is faster there) and
:class:`~vpf_gym.envs.batch_truth.HorizonBatch`. Every sub-env draws from its own
scene's random stream in the single env's order, so sub-env i equals a single env.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpf_gym.config import (
    CameraConfig,
    RandomizationConfig,
    RobotConfig,
    TaskConfig,
    WebcamConfig,
)
from vpf_gym.envs.backend import Frames, Measurement
from vpf_gym.envs.batch_truth import HorizonBatch
from vpf_gym.envs.batch_world import RobotBatch, ScalarRobots
from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.envs.scene import Scene
from vpf_gym.envs.task import poses_on_paths
from vpf_gym.paths import Path, make_path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.drawn_features import DrawnFeatures, prepare_render_and_extract
from vpf_gym.vision.features import FeatureExtractor
from vpf_gym.vision.tape_render import SceneBatch, prepare_batch, render_batch
from vpf_gym.vision.threads import Job, check_num_threads, run_split, start

# Up to this many sub-envs the robots run the scalar tick one by one (ScalarRobots):
# there the compiled batched tick's fixed cost per call is dearer (same trajectories).
SCALAR_TICK_MAX = 1  # measured: scalar 1.4x faster at N = 1, batched 1.5x at N = 2, 5x at 8
TRUTH_KEYS = ("Z", "theta_r", "curvature", "s", "visible")


class ScalarTruth:
    """:class:`HorizonBatch`'s interface over :func:`horizon_truth`, one robot at a time
    (the single env's reference values, bit for bit)."""

    def __init__(self, num: int, camera: Camera, window: tuple[float, float] | None) -> None:
        self.camera, self.window = camera, window
        self.paths: list[Path | None] = [None] * num

    def set_path(self, i: int, path: Path) -> None:
        self.paths[i] = path

    def set_paths(self, rows: np.ndarray, paths: list[Path]) -> None:
        for i, path in zip(rows.tolist(), paths, strict=True):
            self.paths[i] = path

    def compute(self, poses: np.ndarray, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        del rows  # (the single env's one robot: its truth is always used)
        truths = []
        for i, path in enumerate(self.paths):
            assert path is not None, "set_path() for every slot before compute()"
            x, y, theta = (float(v) for v in poses[i])
            truths.append(horizon_truth(path, (x, y, theta), self.camera, self.window))
        return {key: np.array([row[key] for row in truths]) for key in TRUTH_KEYS}


class SimBackend:
    """N simulated robots with their scenes (:class:`~vpf_gym.envs.backend.Backend`).

    ``pictures``: keep each scene's trail and last observed image (for ``render`` and
    ``camera_image``). ``batched``: the vector env's array tick and truth (else the
    scalar reference, for the single env). ``num_threads`` [-]: threads the camera
    images of a step are drawn on (1: the calling thread, None: one per CPU); the
    images are the same for any number. ``webcam``: the webcam's image formation
    (:mod:`vpf_gym.envs.webcam`; None or disabled: the ideal camera).
    """

    has_truth = True
    draws_into = True  # images(into=...): drawn straight into the observation batch
    reads_drawn = True  # images(extractor=...): each image's vision estimate as it is drawn
    reports_truth = True
    lost_frames = 1  # the simulator's view window ends an episode at its first miss
    extra_info: dict[str, Any] = {}

    def __init__(
        self,
        num: int,
        task: TaskConfig,
        robot: RobotConfig,
        camera: Camera,
        camera_config: CameraConfig,
        randomization: RandomizationConfig,
        batched: bool,
        pictures: bool,
        num_threads: int | None = 1,
        webcam: WebcamConfig | None = None,
    ) -> None:
        self.num, self.task, self.camera = num, task, camera
        self.robot_config = robot
        self.randomization, self.pictures = randomization, pictures
        self.num_threads = check_num_threads("SimBackend", num_threads)
        self.tapes = SceneBatch(num)  # each scene's tape, packed for render_batch
        self._tape_stale = np.ones(num, dtype=bool)  # a reset since the slot was set
        # A fixed path is built once and shared; "random" draws a new one each reset.
        path = make_path(task.path, np.random.default_rng(0), task.path_options)
        self.scenes = [
            Scene(task, randomization, camera_config, path, webcam, robot) for _ in range(num)
        ]
        self.webcams = self.scenes[0].webcam is not None
        self._motion = np.zeros((num, 2))  # [m/s, rad/s] true v, omega at the last period's end
        scalar = not batched or num <= SCALAR_TICK_MAX
        self.robots: RobotBatch | ScalarRobots = (ScalarRobots if scalar else RobotBatch)(
            num, robot
        )
        self.truth: HorizonBatch | ScalarTruth = (HorizonBatch if batched else ScalarTruth)(
            num, camera, task.view_window
        )
        self.path_steps = np.zeros(num, dtype=np.int64)  # env steps on each random path
        self._ticks = self.robots.ticks_in(task.dt)
        self._poses = np.zeros((num, 3))  # [m, m, rad] read once after the last move
        self._lengths = np.ones(num)  # [m] each scene's path length
        # What every measurement of the simulator says the same: Ts exactly and a fresh
        # frame (read-only arrays, shared by the measurements).
        self._elapsed = _frozen(np.full(num, task.dt))
        self._fresh = _frozen(np.ones(num, dtype=bool))
        self._moved = False  # a period ran since the last measurement
        self._posed = False  # _poses are the robots' current poses
        rnd = randomization
        self._true_radii = rnd.wheel_radius > 0  # else every wheel rolls on the nominal r
        self._plain = not (
            self.webcams
            or task.renderer == "raster"
            or rnd.camera_jitter
            or rnd.image_noise
            or rnd.blur
            or rnd.brightness
            or rnd.contrast
        )

    # ------------------------------------------------------------------ episodes
    def reset(
        self, i: int, rng: np.random.Generator, seeded: bool, options: dict[str, Any] | None
    ) -> None:
        """Scene ``i``'s new episode drawn from ``rng``: its path and floor, the robot at
        its start (``options``: the reset options overriding the task's start)."""
        self.scenes[i].np_random = rng
        self.reset_rows(np.array([i]), np.array([seeded]), options)

    def reset_rows(
        self, rows: np.ndarray, seeded: np.ndarray, options: dict[str, Any] | None
    ) -> None:
        """New episodes of scenes ``rows`` (M,) int, each drawn from its scene's own
        random stream in the single env's order (its path and floor, then its start;
        ``seeded`` (M,) bool: that reset was given a seed), then all robots placed at
        once (:meth:`place_rows`). ``options``: the reset options of every row."""
        starts = np.empty((len(rows), 3))  # s [m], Z [m], theta_r [rad]
        steps = self.path_steps
        for k, i in enumerate(rows.tolist()):
            scene = self.scenes[i]
            scene.path_steps_used = int(steps[i])
            starts[k] = scene.reset(bool(seeded[k]), options)
            steps[i] = scene.path_steps_used
        self.place_rows(rows, starts[:, 0], starts[:, 1], starts[:, 2])
        self._tape_stale[rows] = True  # a tape is built when an image first needs it

    def share_floor(self, i: int) -> None:
        """Scene ``i`` uses scene 0's tape and raster (a fixed floor is drawn once)."""
        if i > 0 and not self.scenes[i].floor_varies and self.scenes[i].recipe is None:
            self.scenes[i].share_floor(self.scenes[0])

    def place(self, i: int, s: float, offset: float, heading: float) -> None:
        """Robot ``i`` at rest where the horizon crosses its path at arc length ``s`` [m]
        with Z = ``offset`` [m] and theta_r = ``heading`` [rad] (eq 4 solved for P)."""
        self.place_rows(np.array([i]), np.array([s]), np.array([offset]), np.array([heading]))

    def place_rows(
        self, rows: np.ndarray, s: np.ndarray, offset: np.ndarray, heading: np.ndarray
    ) -> None:
        """:meth:`place` of robots ``rows`` (M,) int at ``s``, ``offset``, ``heading``
        (M,) [m, m, rad], in one batch: the poses by :func:`poses_on_paths`, the bodies
        by ``reset_rows`` (with each scene's true wheel radii, drawn at its reset), the
        paths into the ground truth's tables."""
        scenes = [self.scenes[i] for i in rows.tolist()]
        paths = [scene.path for scene in scenes]
        lengths = np.array([path.length for path in paths])
        end = lengths - self.task.end_tolerance
        s0 = np.minimum(np.maximum(np.asarray(s, dtype=float), 0.0), end)
        poses = poses_on_paths(paths, s0, self.camera.H, offset, heading)
        self.robots.reset_rows(rows, poses)
        self._posed = False
        if self._true_radii:
            self.robots.set_wheel_radii(rows, np.array([scene.wheel_radii for scene in scenes]).T)
        self._motion[rows] = 0.0
        self.truth.set_paths(rows, paths)
        self._lengths[rows] = lengths
        if self.pictures:
            for scene, (x, y) in zip(scenes, poses[:, :2].tolist(), strict=True):
                scene.start_episode((x, y))

    def count_steps(self, rows: np.ndarray) -> None:
        """An env step of ``rows`` (for ``path_steps``)."""
        self.path_steps += rows

    # ------------------------------------------------------------------ the protocol
    def advance(self, refs: np.ndarray | None, switch: float, rows: np.ndarray) -> None:
        robots, total = self.robots, self._ticks
        if refs is None:
            robots.advance_ticks(total)
        else:
            late = min(robots.ticks_in(switch), total)
            robots.advance_ticks(late)
            robots.set_wheel_refs(refs, mask=rows)
            robots.advance_ticks(total - late)
        self._moved = True
        self._posed = False
        if self.webcams:  # the camera masts move with the robots
            r, track = self.robot_config.wheel_radius, self.robot_config.track_width
            right, left = np.asarray(robots.wheel_speeds)
            if self._true_radii:  # the body rolls on each wheel's true radius
                rim_right, rim_left = np.asarray(robots.wheel_radii) * (right, left)
                self._motion[:, 0] = (rim_right + rim_left) / 2.0
                self._motion[:, 1] = (rim_right - rim_left) / track
            else:
                self._motion[:, 0] = r * (right + left) / 2.0
                self._motion[:, 1] = r * (right - left) / track
            for i in np.nonzero(rows)[0]:
                scene = self.scenes[i]
                assert scene.webcam is not None
                scene.webcam.advance(self._motion[i, 0], self._motion[i, 1], scene.rng)

    def measure(self, rows: np.ndarray) -> Measurement:
        poses = self._current_poses()
        if self.pictures and self._moved:  # the trails of the robots that moved
            for i in np.nonzero(rows)[0]:
                self.scenes[i].moved((poses[i, 0], poses[i, 1]))
        self._moved = False
        truth = self.truth.compute(poses, rows)
        truth["length"] = self._lengths
        return Measurement(
            angles=self.robots.measured_angles,
            elapsed=self._elapsed,
            wheel_speeds=np.array(self.robots.wheel_speeds),  # RobotBatch ticks it in place
            pose=poses,
            truth=truth,
            fresh=self._fresh,
            fault=None,
        )

    @property
    def images_are_pure(self) -> bool:
        """Whether :meth:`images` draws nothing from any random stream (no camera jitter,
        photometric noise or webcam): then images of some rows may be drawn while
        other rows are reset."""
        return self._plain

    def start_images(
        self,
        rows: np.ndarray,
        gray: bool,
        into: np.ndarray | None = None,
        extractor: FeatureExtractor | None = None,
    ) -> Job[np.ndarray | DrawnFeatures]:
        """Start drawing the images of ``rows`` on a worker thread (one compiled call,
        :func:`vpf_gym.vision.threads.start`) at the robots' current poses, for images
        that draw from no random stream (:attr:`images_are_pure`) of rows whose tapes
        are set; ``into`` and ``extractor`` (then each image is read as it is drawn) as
        for :meth:`images`. The job gives (the images' array, or with ``extractor`` the
        images and features to come, the worker's CPU time [s]): :meth:`frames` of it."""
        indices = np.nonzero(rows)[0]
        assert self._plain and not self._tape_stale[indices].any()
        # Checked and packed here: the worker then runs hardly any Python, so it does
        # not wait for the GIL that this thread holds while it closes the period.
        if extractor is not None and into is None:
            return start(self._reading(indices, gray, extractor).run_all)
        return start(prepare_batch(**self._drawing(indices, gray, into)))

    def _current_poses(self) -> np.ndarray:
        """[m, m, rad] (N, 3) the robots' poses now, read once after they moved (a new
        array each time: a worker may still draw from the last one)."""
        if not self._posed:
            self._poses, self._posed = self.robots.poses(), True
        return self._poses

    def frames(
        self,
        rows: np.ndarray,
        drawn: np.ndarray | DrawnFeatures,
        gray: bool,
        in_place: bool = False,
    ) -> Frames:
        """The images of ``rows`` drawn as ``drawn``: their batch (M, H, W, C), or
        (``in_place``) the observation batch (N, H, W, C) they were drawn into, or the
        images read as they were drawn (their vision estimate then the frames'
        ``features``)."""
        indices = np.nonzero(rows)[0]
        features = None
        if isinstance(drawn, DrawnFeatures):
            drawn, features = drawn.result()
        if not in_place:
            images = Frames(zip(indices.tolist(), drawn[..., 0] if gray else drawn, strict=True))
            images.batch, images.features = drawn, features
        else:
            images = Frames((i, drawn[i, :, :, 0] if gray else drawn[i]) for i in indices.tolist())
            images.in_place = True
        if self.pictures:
            for i, image in images.items():
                self.scenes[i].observed_image = image
        return images

    def _drawing(self, indices: np.ndarray, gray: bool, into: np.ndarray | None) -> dict[str, Any]:
        """The arguments of the ``render_batch`` call of the images of robots
        ``indices``: straight into ``into`` unless pictures are kept (a kept image must
        not be the caller's array)."""
        into = into if not self.pictures else None
        return {
            "scenes": self.tapes,
            "poses": self._current_poses(),
            "camera": self.camera,
            "gray": gray,
            "rows": indices,
            "out": into,
            "by_robot": into is not None,
        }

    def images(
        self,
        rows: np.ndarray,
        gray: bool,
        into: np.ndarray | None = None,
        extractor: FeatureExtractor | None = None,
        num_threads: int | None = None,
    ) -> dict[int, np.ndarray]:
        """:meth:`Backend.images`; ``into``: the observation batch (N, H, W, C) to draw
        the images straight into, where they are drawn in one batch (no random draws,
        no pictures kept): the returned :class:`Frames` then say ``in_place``.
        ``extractor``: read each image as it is drawn (more than one, drawn in one
        batch, not ``into``), the :class:`Frames` then holding their ``features``.
        ``num_threads``: threads to draw on (None: :attr:`num_threads`)."""
        indices = np.nonzero(rows)[0]
        poses, camera = self._current_poses(), self.camera
        if not self._plain:  # jitter and photometric noise from each scene's stream
            return {
                int(i): self.scenes[i].observe(
                    camera,
                    (poses[i, 0], poses[i, 1], poses[i, 2]),
                    gray,
                    (self._motion[i, 0], self._motion[i, 1]),
                )
                for i in indices
            }
        for i in indices[self._tape_stale[indices]]:
            self.tapes.set(i, self.scenes[i].tape)
            self._tape_stale[i] = False
        threads = self.num_threads if num_threads is None else num_threads
        # The single env's image (tape_render.render) of every row, in one batch call,
        # and with an extractor its vision estimate (extract_batch) in the same loop
        # (one image alone costs less as render_batch, then extract).
        if extractor is not None and into is None and len(indices) > 1:
            job = self._reading(indices, gray, extractor)
            run_split(job.run, job.count, threads)
            return self.frames(rows, job, gray)
        drawn = render_batch(**self._drawing(indices, gray, into), num_threads=threads)
        return self.frames(rows, drawn, gray, in_place=drawn is into)

    def _reading(
        self, indices: np.ndarray, gray: bool, extractor: FeatureExtractor
    ) -> DrawnFeatures:
        """The images of robots ``indices`` and their vision estimate, prepared."""
        kw = self._drawing(indices, gray, None)
        del kw["out"], kw["by_robot"]
        return prepare_render_and_extract(**kw, extractor=extractor)

    def end_episode(self, rows: np.ndarray) -> None:
        """Nothing to stop: a finished robot ticks on until its reset."""


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array
