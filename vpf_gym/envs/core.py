"""The task core: the one step loop of every env, over a backend.

:class:`TaskCore` owns the episode, after highway-env's template step: the action as a
command; the compute delay and the frames it drops; the backend's advance and
measurement; odometry; the vision estimate; progress, termination and truncation; the
reward; and the report as :mod:`~vpf_gym.envs.step_info` columns. The envs are thin
shells over it: :class:`~vpf_gym.envs.visual_path_follow.VisualPathFollowEnv` (one
simulated robot), :class:`~vpf_gym.envs.vector.VisualPathFollowVectorEnv` (N of them in
array state) and :class:`~vpf_gym.real.robot_env.RealRobotEnv` (a link and a camera),
each with its :class:`~vpf_gym.envs.backend.Backend`. The core is written over N rows
(N = 1 for the single env and the robot), so the vector env's sub-env i computes
exactly what a single env computes.

Where the robot must differ, because it has no ground truth, the backend says so once
(``Backend.has_truth``) and :meth:`TaskCore._period` reads it in one place.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from vpf_gym.config import RobotConfig, TaskConfig, check_range
from vpf_gym.envs.actions import make_action_type
from vpf_gym.envs.backend import Backend, Measurement
from vpf_gym.envs.observations import make_observation_type
from vpf_gym.envs.step_info import (
    REWARD_TERMS,
    copy_info_rows,
    frame_info,
    info_columns,
    put_step_info,
)
from vpf_gym.envs.task import TaskSpec, reward_terms
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.estimator import Estimates
from vpf_gym.vision.threads import Job, check_num_threads

if TYPE_CHECKING:
    from vpf_gym.vision.features import FeatureExtractor

# floor(d / Ts) with this tolerance keeps 0.6 / 0.2 at 3 dropped frames
DROP_TOLERANCE = 1e-9


def checked_delay(owner: str, delay: float) -> float:
    """``delay`` [s] as a float if it is a valid compute delay (``TaskConfig``'s range,
    [0, 10] s, finite); else ``ValueError`` (``TypeError`` for a non-number) naming
    ``owner``, the range and the value. NumPy scalars are accepted, bools are not."""
    lo, hi, unit, *_ = TaskConfig._ranges["compute_delay"]
    if isinstance(delay, numbers.Real) and not isinstance(delay, bool):
        delay = float(delay)
    check_range(owner, "compute_delay", delay, lo, hi, unit)
    return float(delay)


class TaskCore:
    """Spaces, commands, the step loop, observations and reward of one task over N rows.

    ``task`` and ``robot`` are the validated configurations, ``camera`` the camera
    model (simulated or calibrated), ``obs_type`` / ``action_type`` the names of
    :mod:`vpf_gym.envs.observations` / :mod:`vpf_gym.envs.actions`, ``backend`` the
    world, ``owner`` names the env in error messages. ``compute_delay`` [s] is the
    delay from a frame to its action taking effect (initially ``task.compute_delay``).
    ``num_threads`` [-]: threads the vision estimate of a step's frames is split over
    (1: the calling thread, None: one per CPU; the estimates are the same for any).
    """

    def __init__(
        self,
        task: TaskConfig,
        robot: RobotConfig,
        camera: Camera,
        obs_type: str,
        action_type: str,
        owner: str,
        backend: Backend,
        num_threads: int | None = 1,
    ) -> None:
        self.num_threads = check_num_threads(owner, num_threads)
        if task.speed > robot.v_max:
            raise ValueError(
                f"{owner}: speed must be in [0, robot.v_max = {robot.v_max}] m/s, got {task.speed}"
            )
        ticks = task.dt * robot.control_rate
        if abs(ticks - round(ticks)) > 1e-9 * max(1.0, ticks):
            raise ValueError(
                f"{owner}: dt = Ts = {task.dt} s must be a whole number of inner-loop ticks "
                f"(tick = 1 / robot.control_rate = {1.0 / robot.control_rate:g} s), got "
                f"{ticks:g} ticks"
            )
        self.task, self.robot, self.camera, self.owner = task, robot, camera, owner
        if obs_type == "state" and not backend.has_truth:
            raise ValueError(
                f"{owner}: obs_type 'state' is the simulator's ground truth, which this "
                "backend does not have; use 'features' (the vision estimate), 'rgb', "
                "'gray' or 'dict'"
            )
        self.backend = backend
        self.action = make_action_type(action_type, robot, task.speed)
        self.obs = make_observation_type(obs_type, (camera.height, camera.width), robot)
        self.spec = TaskSpec(
            camera=camera,
            robot=robot,
            speed=task.speed,
            dt=task.dt,
            action_type=action_type,
            obs_type=obs_type,
            view_window=task.view_window,
        )
        self.action_space = self.action.space()
        self.observation_space = self.obs.space()
        self.compute_delay = task.compute_delay
        n = self.num = backend.num
        self.estimates = Estimates(camera, task.view_window, n)
        # Per row, zeroed by begin(): periods Ts run, P_r's arc length [m] (true, or
        # integrated from odometry), the last action, the command driving the wheels
        # (v [m/s], omega [rad/s], wheel refs [rad/s] (2, N)), the encoder angles [rad]
        # at the last frame, the odometry (v [m/s], omega [rad/s]) over the last period,
        # and consecutive frames without the path.
        self.steps = np.zeros(n, dtype=np.int64)
        self.prev_s = np.zeros(n)
        self.prev_action = np.zeros((n, self.action_space.shape[0]))
        self.command = (np.zeros(n), np.zeros(n), np.zeros((2, n)))
        self.odometry = np.zeros((2, n))
        self.measured = np.zeros((2, n))
        self.lost = np.zeros(n, dtype=np.int64)
        self.path_length = np.full(n, np.nan)  # [m] from the truth; NaN: unknown
        # The vision estimate runs on every fresh frame where the episode or the info
        # needs it (the robot); the simulator runs it only for the observation.
        self._sees = not (backend.has_truth and backend.reports_truth)
        self._pending = np.zeros(n, dtype=bool)  # rows whose observation is deferred
        self._drawing: tuple[np.ndarray, Job[np.ndarray]] | None = None  # rows, job
        self._moved_at = math.nan  # [s] perf_counter() when the robots last moved

    @property
    def compute_delay(self) -> float:
        """[s] Delay d from a frame to its action taking effect, in [0, 10] s."""
        return self._compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._compute_delay = checked_delay(self.owner, delay)

    def new_columns(self) -> dict[str, Any]:
        """Zeroed info columns of the N rows, with the backend's extra keys."""
        return info_columns(self.num, self.backend.extra_info)

    # ------------------------------------------------------------------ episodes
    def begin(self, rows: np.ndarray, obs: Any, cols: dict[str, Any], observe: bool = True) -> None:
        """The backend has placed the robots of ``rows`` (N,) bool for a new episode:
        zero their state and write their first observation into ``obs`` and their
        reset info into ``cols`` (no STEP_KEYS, empty reward terms). ``observe`` False:
        the observation is left to :meth:`observe_pending`."""
        m = self.backend.measure(rows)
        self.estimates.reset(rows)
        self.steps[rows] = 0
        self.prev_action[rows] = 0.0
        for part in self.command:
            part[..., rows] = 0.0
        self.odometry[:, rows] = m.angles[:, rows]
        self.measured[:, rows] = 0.0
        self.lost[rows] = 0
        self.prev_s[rows] = m.truth["s"][rows] if m.truth is not None else 0.0
        if m.truth is not None:
            self.path_length[rows] = m.truth["length"][rows]
        if self._sees:
            self._estimate(rows & m.fresh)
        period = self._columns(m, rows, self.prev_s, np.zeros(self.num, dtype=bool), None)
        copy_info_rows(cols, period, rows)
        self._observe_or_defer(obs, m, rows, observe)

    def step(
        self,
        actions: np.ndarray,
        rows: np.ndarray,
        obs: Any,
        observe: bool = True,
        early: int = 0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step the rows ``rows`` (N,) bool with the clipped actions (N, n).

        The agent was busy for d = :attr:`compute_delay`: the floor(d / Ts) frames
        captured meanwhile are dropped (whole periods on the previous command, rewards
        summed, each frame's info in ``skipped_frames``; an episode that ends among
        them ends there), then the new command takes effect d mod Ts into the next
        period. Writes the rows' observations into ``obs`` (``observe`` False: those at
        the period's end are left to :meth:`observe_pending`, and a worker starts
        drawing ``early`` of them as soon as the robots have moved, for
        :meth:`finish_observing`: a backend whose images draw from no random stream);
        returns (reward (N,), terminated (N,), truncated (N,), info columns) with zeros
        outside ``rows``.
        """
        n, dt, delay = self.num, self.task.dt, self._compute_delay
        self._moved_at = math.nan  # (set when rows run the period of the new command)
        command = self.action.batch_command(actions)
        running = rows.copy()  # the rows whose step has not ended yet
        dropped = math.floor(delay / dt + DROP_TOLERANCE)
        switch = max(delay - dropped * dt, 0.0)
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        skipped: list[list[dict[str, Any]]] = [[] for _ in range(n)] if dropped else []
        cols: dict[str, Any] | None = None  # the columns of rows that ended already
        for _ in range(dropped):
            if not running.any():
                break
            self.backend.advance(None, 0.0, running)
            m = self.backend.measure(running)
            # The previous action again: no action change within dropped frames.
            period, r, ended, cut = self._period(m, self.prev_action, running, self.command)
            reward[running] += r[running]
            ended, cut = ended & running, cut & running
            if (ended | cut).any():  # these episodes ended before the new command
                if cols is None:
                    cols = self.new_columns()
                self._observe(obs, m, ended | cut)
                copy_info_rows(cols, period, ended | cut)
                terminated |= ended
                truncated |= cut & ~ended
                running &= ~(ended | cut)
            for i in np.nonzero(running)[0]:
                skipped[i].append(frame_info(period, int(i)))
        if running.any():
            self.backend.advance(command[2], switch, running)
            self._moved_at = time.perf_counter()
            if early > 0 and not observe and self.obs.image is not None:
                self.start_observing(obs, running, early)
            for mine, new in zip(self.command, command, strict=True):
                np.copyto(mine, new, where=running)
            m = self.backend.measure(running)
            period, r, ended, cut = self._period(m, actions, running, command)
            reward[running] += r[running]
            terminated |= ended & running
            truncated |= cut & ~ended & running
            self._observe_or_defer(obs, m, running, observe)
            if cols is None:
                cols = period  # every row that stepped ended its step here
            else:
                copy_info_rows(cols, period, running)
        if cols is None:  # every row ended among the dropped frames, or none stepped
            cols = self.new_columns()
        put_step_info(cols, rows, delay, skipped)
        if (terminated | truncated).any():
            self.backend.end_episode(terminated | truncated)
        return reward, terminated, truncated, cols

    # ------------------------------------------------------------------ one period
    def _period(
        self,
        m: Measurement,
        action: np.ndarray,
        rows: np.ndarray,
        command: tuple[np.ndarray, ...],
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray]:
        """Close one period Ts of ``rows`` (N,) bool driven by ``action`` (N, n) and
        ``command``: odometry, vision (without truth), progress, the end, reward.

        Returns the period's info columns (all rows; the caller keeps those of
        ``rows``), the reward (N,), whether each episode ended (terminated, N) and
        whether it must be cut short (a backend fault, N). The state of the rows
        outside ``rows`` is left as it was.
        """
        n, dt, cfg = self.num, self.task.dt, self.robot
        self.steps += rows
        # Odometry: encoder angles differenced over the period, eqs 2-3.
        with np.errstate(divide="ignore", invalid="ignore"):  # rows not measured
            rates = (m.angles - self.odometry) / m.elapsed
        v1, v2 = cfg.wheel_radius * rates[0], cfg.wheel_radius * rates[1]
        np.copyto(self.measured[0], 0.5 * (v1 + v2), where=rows)
        np.copyto(self.measured[1], (v1 - v2) / cfg.track_width, where=rows)
        np.copyto(self.odometry, m.angles, where=rows)

        prev_s = self.prev_s
        fresh = m.fresh & rows
        if self._sees:
            self._estimate(fresh)
        if m.truth is not None:
            # The simulator (and a dry run) knows P_r: progress and the end from it.
            truth = m.truth
            s, visible = truth["s"], truth["visible"]
            z, theta_r = truth["Z"], truth["theta_r"]
            length = truth["length"]
            success = (s >= length - self.task.end_tolerance) & (prev_s >= 0.5 * length)
            # A jump of P_r between branches of a self-crossing path is not progress.
            max_ds = 2.0 * cfg.wheel_speed_max * dt
            ds = np.minimum(np.maximum(s - prev_s, -max_ds), max_ds)  # np.clip, faster
            counted = rows  # the truth is known at every period
        else:
            # The robot has no map of the tape: P_r's progress is estimated from the
            # speed along it, the path is lost by the vision estimate on fresh frames,
            # and an episode never succeeds.
            z, theta_r = self.estimates.held[:, 0].copy(), self.estimates.held[:, 1].copy()
            visible = self.estimates.visible.copy()
            ds = self.measured[0] * np.cos(theta_r) * dt
            s = prev_s + ds
            success = np.zeros(n, dtype=bool)
            counted = fresh  # what the camera showed, and only when it showed something
        np.copyto(self.lost, np.where(visible, 0, self.lost + 1), where=counted)
        lost = self.lost >= self.backend.lost_frames
        change = np.abs(action - self.prev_action).sum(axis=1)
        terms = reward_terms(
            self.task.reward,
            self.spec.reward_scale,
            ds,
            z,
            theta_r,
            change,
            lost & ~success,
        )
        reward = np.zeros(n)
        for values in terms.values():
            reward = reward + values
        np.copyto(self.prev_s, s, where=rows)
        np.copyto(self.prev_action, action, where=rows[:, None])
        cols = self._columns(m, rows, s, success, command, terms)
        cut = np.zeros(n, dtype=bool) if m.fault is None else m.fault != ""
        return cols, reward, success | lost, cut

    def _columns(
        self,
        m: Measurement,
        rows: np.ndarray,
        s: np.ndarray,
        success: np.ndarray,
        command: tuple[np.ndarray, ...] | None,
        terms: dict[str, np.ndarray] | None = None,
    ) -> dict[str, Any]:
        """The info columns of one period (or a reset, with ``command`` None), in the
        order of :data:`~vpf_gym.envs.step_info.INFO_SCHEMA`, without the step keys."""
        n = self.num
        if m.truth is not None and self.backend.reports_truth:
            truth = m.truth
            z, theta_r, curvature = truth["Z"], truth["theta_r"], truth["curvature"]
            visible = truth["visible"]
        else:
            z, theta_r, curvature = self.estimates.held.T.copy()
            visible = m.fresh & self.estimates.visible
        if command is None:
            command = (np.zeros(n), np.zeros(n), np.zeros((2, n)))
        # The measurement's and the reward's arrays are new every period: kept as they
        # are; the core's own state (odometry, command) is copied.
        cols: dict[str, Any] = {
            "Z": z,
            "theta_r": theta_r,
            "curvature": curvature,
            "s": s,
            "progress": s / self.path_length,
            "path_visible": visible,
            "v": self.measured[0].copy(),
            "omega": self.measured[1].copy(),
            "wheel_speeds": m.wheel_speeds.T,
            "is_success": success,
            "v_cmd": command[0].copy(),
            "omega_cmd": command[1].copy(),
            "wheel_refs": command[2].T.copy(),
            "pose": m.pose,
            "time": self.steps * self.task.dt,
            "reward_terms": terms if terms else {name: np.zeros(n) for name in REWARD_TERMS},
        }
        for key, values in m.extra.items():
            cols[key] = np.array(values)
        if "lost_count" in self.backend.extra_info:  # a backend that reports it (the robot)
            cols["lost_count"] = self.lost.copy()
        return cols

    # ------------------------------------------------------------------ observations
    def observe_pending(self, obs: Any, threads: int | None = None) -> None:
        """Write the observations that :meth:`step` and :meth:`begin` left pending into
        ``obs``: every such row's camera image drawn (and its vision estimate run) in one
        batch, on ``threads`` threads (None: the backend's number). Each is the image
        of the robot where its step or reset left it, as when observed at once (no
        robot moves in between, and each row's random draws come from its own scene's
        stream)."""
        if self._pending.any():
            self._observe(obs, None, self._pending, threads)
            self._pending[:] = False

    def start_observing(self, obs: Any, rows: np.ndarray, count: int) -> None:
        """Start drawing the images of the first ``count`` of ``rows`` (N,) bool on a
        worker thread (``backend.start_images``: a backend whose images draw from no
        random stream) at the robots' current poses, while the caller goes on (it
        closes the period, resets other rows); :meth:`finish_observing` writes their
        observations, and they are left out of the pending ones."""
        picked = np.zeros(self.num, dtype=bool)
        picked[np.nonzero(rows)[0][:count]] = True
        gray, into = self.obs.image == "gray", self._image_target(obs)
        job = self.backend.start_images(picked, gray, into, self._reader())  # type: ignore[attr-defined]
        self._drawing = (picked, job)

    def time_since_moved(self) -> float:
        """[s] Time since the last :meth:`step` moved the robots on the new command (NaN
        if it did not: every row ended among the dropped frames): what the caller did
        meanwhile, while a worker could draw."""
        return time.perf_counter() - self._moved_at

    def abandon_observing(self) -> None:
        """Wait for :meth:`start_observing`'s worker and drop its images (the step
        failed: nothing more is written)."""
        if self._drawing is not None:
            job, self._drawing = self._drawing[1], None
            with contextlib.suppress(Exception):  # (the step's own error is the one raised)
                job.result()

    def finish_observing(self, obs: Any) -> tuple[int, float]:
        """Wait for :meth:`start_observing`'s images, then write those rows'
        observations into ``obs`` (their vision estimate on :attr:`num_threads`
        threads). Returns (the rows drawn, the worker's CPU time [s]); (0, 0) if no
        drawing was started."""
        if self._drawing is None:
            return 0, 0.0
        rows, job = self._drawing
        self._drawing = None
        drawn, seconds = job.result()
        in_place = drawn is self._image_target(obs)
        gray = self.obs.image == "gray"
        images = self.backend.frames(rows, drawn, gray, in_place)  # type: ignore[attr-defined]
        self._put(obs, images, self.num_threads)
        return int(rows.sum()), seconds

    def _observe_or_defer(self, obs: Any, m: Measurement, rows: np.ndarray, now: bool) -> None:
        """:meth:`_observe` of ``rows`` now, or (images only) at :meth:`observe_pending`."""
        if now or self.obs.image is None:  # (a vector of the truth is read from ``m``)
            self._observe(obs, m, rows)
        elif self._drawing is not None:  # (those a worker draws already are not pending)
            self._pending |= rows & ~self._drawing[0]
        else:
            self._pending |= rows

    def _estimate(self, rows: np.ndarray) -> None:
        """Run the vision estimate on the rows' current camera frames."""
        if not rows.any():
            return
        images = self.backend.images(rows, gray=self.obs.image == "gray")
        self.estimates.update(images, self.num_threads)

    def _observe(
        self, obs: Any, m: Measurement | None, rows: np.ndarray, threads: int | None = None
    ) -> None:
        """Write the observations of ``rows`` (N,) bool at measurement ``m`` into ``obs``
        (``m`` is read for the truth only: None for the image types); ``threads``: those
        the simulator draws them on (None: its number)."""
        spec = self.obs
        if spec.name == "state":
            assert m is not None and m.truth is not None  # refused in __init__ without truth
            truth = m.truth
            vector = np.stack(
                [truth["Z"], truth["theta_r"], truth["curvature"], *self.measured], axis=1
            ).astype(np.float32)
            obs[rows] = np.clip(vector[rows], spec.vector_space.low, spec.vector_space.high)
            return
        into, reader, gray = self._image_target(obs), self._reader(), spec.image == "gray"
        if reader is None and into is None:
            images = self.backend.images(rows, gray=gray)
        else:  # the simulator: it draws into the batch or reads each image as it draws
            images = self.backend.images(rows, gray, into, reader, threads)  # type: ignore[call-arg]
        self._put(obs, images, self.num_threads)

    def _reader(self) -> FeatureExtractor | None:
        """The extractor for the backend to read the observed images with as it draws
        them, where the observation holds the vision estimate and the backend does
        that (``reads_drawn``: the simulator), else None."""
        if self.obs.estimate and not self._sees and getattr(self.backend, "reads_drawn", False):
            return self.estimates.extractor
        return None

    def _image_target(self, obs: Any) -> np.ndarray | None:
        """The observation batch the images of ``rgb`` and ``gray`` observations may be
        drawn straight into, if the backend does that (``draws_into``), else None."""
        if self.obs.is_image and getattr(self.backend, "draws_into", False):
            return obs  # type: ignore[no-any-return]
        return None

    def _put(self, obs: Any, images: dict[int, np.ndarray], threads: int) -> None:
        """The observations of the rows of ``images`` (a backend's) into ``obs``: their
        vision estimate (on ``threads`` threads) where the type holds it."""
        spec = self.obs
        if getattr(images, "in_place", False):  # drawn into obs: nothing more to write
            return
        if spec.estimate and not self._sees:
            self.estimates.update(images, threads)
        indices = list(images)
        features = None
        if spec.estimate:  # (Z, theta_r, c) held by the vision estimate, then (v, omega)
            held = self.estimates.held[indices]
            features = np.concatenate([held, self.measured[:, indices].T], axis=1)
        spec.put_rows(obs, indices, list(images.values()), features, getattr(images, "batch", None))
