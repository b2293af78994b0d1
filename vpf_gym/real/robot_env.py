"""RealRobotEnv: the visual path-following task on the real EV3 robot (or a dry run)."""

from __future__ import annotations

import logging
import weakref
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector.utils import batch_space

from vpf_gym.config import RobotConfig, TaskConfig
from vpf_gym.envs.core import TaskCore
from vpf_gym.envs.step_info import ONE, first_row, frame_info, new_obs, step_info
from vpf_gym.paths import Path
from vpf_gym.real.backend import RobotBackend
from vpf_gym.real.camera_choice import is_recording, is_sim, load_camera, open_source
from vpf_gym.real.camera_source import CameraError, FrameSource
from vpf_gym.real.errors import RealRobotError, ResetError
from vpf_gym.real.links import Link, SimLink, open_link
from vpf_gym.real.recording import Recording
from vpf_gym.real.replay import ReplayBackend
from vpf_gym.real.resets import ResetRoutine, SimReset, operator_reset, replay_reset
from vpf_gym.real.safety import StopGuard
from vpf_gym.vision.camera import Camera

logger = logging.getLogger(__name__)


class RealRobotEnv(gym.Env):
    """
    ## Description

    The task of ``VisualPathFollow-v1`` on hardware: the paper's LEGO EV3 robot with a
    webcam. Each :meth:`step` sends the action's wheel speed references over the link
    (``EV3DirectLink``, ``BridgeLink`` or ``SimLink``), waits for the control period
    ``dt`` on the monotonic clock, then takes the **newest** camera frame and the newest
    wheel state. The image goes through the same Camera model (from the calibration
    file) and the same ``vpf_gym.vision.features`` as in simulation, so every agent
    runs unchanged.

    ## Action Space

    Identical to ``VisualPathFollow-v1`` (``vpf_gym.envs.actions``): ``omega``
    (default, v fixed at ``speed``), ``unicycle`` or ``wheels``; a ``Box(-1, 1)``;
    out-of-range values are clipped, NaN/inf raise ``ValueError``.

    ## Observation Space

    Identical to ``VisualPathFollow-v1`` (``vpf_gym.envs.observations``): ``rgb``,
    ``gray``, ``features`` or ``dict``, with the image size of the calibration. The
    ``features`` mean what they mean on the simulator: ``[Z, theta_r, c]`` from
    ``vision.features.extract`` (the last visible values are held while the path is not
    visible) and ``[v, omega]`` from the wheel speeds via eqs 2-3. ``state`` (the
    simulator's ground truth) does not exist here and is refused.

    ## Rewards

    The simulated env's terms (the same task core computes them), with progress
    estimated from odometry (``v cos(theta_r) Ts``) since there is no ground truth:
    ``progress`` x that, minus ``lateral`` x |Z| / 0.1 m, ``heading`` x |theta_r| /
    0.8 rad, ``action_change`` x |a_k - a_(k-1)|, and ``path_lost`` once on
    termination. A dry run on the simulated link and camera knows its robot's pose on
    the path, so there progress, the end of the path and success are the simulator's.

    ## Starting State

    :meth:`reset` stops the robot, runs the reset routine (default
    :func:`operator_reset`: the operator places the robot and presses Enter), then waits
    up to ``reset_timeout`` for a frame in which the path is visible (``ResetError``
    otherwise).

    ## Episode End

    * terminated: the path was not found, or lay outside the calibrated window
      ``task.view_window`` (default the paper's |Z| <= 0.1 m, |theta_r| <= 0.8 rad), in
      ``lost_frames`` consecutive fresh frames; in a dry run also when P_r reaches the
      path's end (``is_success``), as in the simulator;
    * truncated: no valid wheel state for ``link_timeout`` [s] (``info["fault"] ==
      "link"``), no fresh frame for ``camera_timeout`` [s] (``"camera"``), or
      ``max_overruns`` steps in a row sent their command more than dt/2 after its
      deadline (``"overrun"``: the loop cannot keep its rate); the robot is stopped.
      Use a ``TimeLimit`` wrapper for a step budget.

    ## Info

    The simulator's keys (:data:`vpf_gym.envs.step_info.INFO_SCHEMA`): ``Z``,
    ``theta_r``, ``curvature`` (the vision estimate), ``s`` (integrated from odometry),
    ``progress`` (NaN: the path's length is unknown), ``path_visible``, ``v``, ``omega``
    (odometry: encoder angles differenced over the link's time stamps), ``wheel_speeds``,
    ``is_success`` (False: no ground truth), ``v_cmd``, ``omega_cmd``, ``wheel_refs``,
    ``pose`` (NaN), ``time``, ``reward_terms``, the step's ``compute_delay``,
    ``frames_dropped`` and ``skipped_frames``; then the robot's own:
    ``overrun`` [s] (how late the step's deadline was met), ``frame_age`` [s] (deadline
    minus capture time of the frame used), ``frame_fresh``, ``rtt`` [s], ``crc_errors``,
    ``link_timeouts``, ``io_errors``, ``reconnects``, ``frames_unread`` (frames the
    grabber replaced unread -- normal at 30 fps), ``frame_timeouts`` (steps without a
    fresh frame), ``lost_count``, ``fault`` ("" or "link"/"camera"/"overrun") and
    ``fault_code`` (``health.FAULT_CODES``: 0 none, 1 link, 2 camera, 3 overrun),
    ``time`` [s]; the health of the run: ``odometry_age`` [s] (how old the wheel
    measurement is when ``step`` returns: it is read at the end of the step),
    ``rtt_p50``/``rtt_p99`` [s], ``overruns``, ``max_period`` [s], ``steps``, ``frames``,
    ``framing_errors``, ``saturated``, ``bad_frames`` (frames the device dropped),
    ``command_expiries`` (commands the I/O thread stopped because no new one came).

    ## Timing

    The link's I/O runs in its own thread (:class:`~vpf_gym.real.links.worker.LinkWorker`):
    ``step`` hands it the command without waiting for the device, the thread repeats it
    to keep the device's lease alive and stops the motors if the agent gives no new
    command within the lease; at the end of ``step`` the wheels are read afresh.

    ## Safety

    ``close()``, the context-manager exit, SIGINT, SIGTERM and SIGHUP (when built in the
    main thread; the previous handler then runs, so Ctrl-C still raises
    ``KeyboardInterrupt`` and a SIGTERM still ends the process) and interpreter exit
    (``atexit``) all send STOP. Each command is a lease (``lease`` [s],
    default ``dt + 0.1``): the device stops the motors by itself if the host goes silent.

    ## Errors

    Construction: ``LinkError``, ``CameraError``, ``ValueError``/``TypeError`` for bad
    arguments. ``reset``: ``ResetError``. ``step``: ``ValueError`` for a non-finite
    action. Transient link and camera faults never raise; they are reported in
    ``info`` and end the episode (truncation) if they last.

    ## Arguments

    ``link`` (spec string ``"ev3:/dev/rfcomm0"``, ``"bridge:socket://host:5000"``,
    ``"sim"`` or a :class:`Link`), ``source`` (the image source: webcam index, video file
    path, a recording ``FILE.npz`` of :class:`vpf_gym.real.recording.Recorder`, replayed
    one frame per step, ``"sim"`` or a :class:`FrameSource`; default ``"sim"`` on the
    simulated link, webcam 0 otherwise), ``calibration`` (path of a ``vpf-gym
    calibrate`` file or a :class:`Camera`; default: the ideal camera of
    ``CameraConfig()``, for dry runs), ``obs_type``, ``action_type``, ``robot``,
    ``task`` and TaskConfig fields (``speed``, ``dt``, ``path``), ``lost_frames`` (3),
    ``link_timeout`` (1.5 s), ``camera_timeout`` (1.0 s), ``frame_timeout`` (per-step
    wait for a fresh frame, default ``dt / 2``), ``reset_routine``, ``reset_timeout``
    (5 s), ``link_options`` (forwarded to the link constructor; ``lease`` defaults to
    ``dt + 0.1`` for every link spec), ``handle_sigint`` (True), ``max_overruns`` (5).

    A dry run without any hardware: ``RealRobotEnv(link="sim", source="sim")``. The
    link drives a simulated robot in real time (:class:`~vpf_gym.real.links.SimLink`),
    the camera renders that robot's view of a tape laid along ``task.path`` (default
    ``"paper"``; :class:`~vpf_gym.real.camera_source.SyntheticSource`) through the
    calibration, and the default reset routine puts the robot on the path at
    ``task.start_s`` with Z = ``task.start_offset`` (:class:`SimReset`) instead of
    asking an operator. The dry run's path is ``env.sim_path``.

    ## Version History

    * v0 (vpf_gym 0.2.0, the first release): the robot env as released; its spaces,
      reward and episode end are those of ``VisualPathFollow-v1``, and a change to them
      that alters results bumps both ids. ``link="sim"`` without ``camera`` now
      defaults to the simulated camera (before the release: webcam 0).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        link: str | Link = "sim",
        source: int | str | FrameSource | None = None,
        calibration: str | Camera | None = None,
        obs_type: str = "rgb",
        action_type: str = "omega",
        robot: RobotConfig | Mapping[str, Any] | None = None,
        task: TaskConfig | Mapping[str, Any] | None = None,
        lost_frames: int = 3,
        link_timeout: float = 1.5,
        camera_timeout: float = 1.0,
        frame_timeout: float | None = None,
        reset_routine: ResetRoutine | None = None,
        reset_timeout: float = 5.0,
        link_options: Mapping[str, Any] | None = None,
        handle_sigint: bool = True,
        render_mode: str | None = None,
        max_overruns: int = 5,
        **task_fields: Any,
    ) -> None:
        if "camera" in task_fields:
            raise TypeError(
                "RealRobotEnv: camera= is now source= (the image source: a webcam index, a "
                "video file, a recording FILE.npz or 'sim'); the camera model comes from "
                "calibration="
            )
        self.task = TaskConfig.coerce(task).replace(**task_fields)
        self.robot_config = RobotConfig.coerce(robot)
        if not isinstance(lost_frames, int) or lost_frames < 1:
            raise ValueError(f"lost_frames must be an int >= 1, got {lost_frames!r}")
        for name, value in (
            ("link_timeout", link_timeout),
            ("camera_timeout", camera_timeout),
            ("reset_timeout", reset_timeout),
        ):
            if not 0.0 < value <= 60.0:
                raise ValueError(f"{name} must be in (0, 60] s, got {value}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        # A robot in the real world is not reproducible: declare it, so that checkers
        # do not demand identical observations from identical seeds.
        self.spec = EnvSpec(
            "vpf_gym/RealRobot-v0", "vpf_gym.real.robot_env:RealRobotEnv", nondeterministic=True
        )

        if source is None:  # a dry run's link gets the synthetic camera, a robot webcam 0
            source = "sim" if isinstance(link, SimLink) or is_sim(link) else 0
        if obs_type == "state":
            raise ValueError(
                "RealRobotEnv: obs_type 'state' is the simulator's ground truth, which this "
                "backend does not have; use 'features' (the vision estimate), 'rgb', "
                "'gray' or 'dict'"
            )
        self.action_type, self.obs_type = action_type, obs_type
        self.lost_frames = lost_frames
        self._max_overruns = max_overruns
        self.link_timeout = link_timeout
        self.camera_timeout = camera_timeout
        self.frame_timeout = self.task.dt / 2 if frame_timeout is None else frame_timeout
        self.reset_timeout = reset_timeout
        self.link: Link | None = None
        self.source: FrameSource | None = None
        self.sim_path: Path | None = None  # the dry run's path (source="sim")
        self.backend: RobotBackend | ReplayBackend
        if is_recording(source):
            self.backend = self._replay(str(source), link, calibration)
            self.camera = self.backend.camera
            reset_routine = reset_routine or replay_reset  # it starts where it started
        else:
            # the synthetic camera *is* the ideal camera: no calibration needed or warned
            self.camera = (
                Camera.from_config()
                if is_sim(source) and calibration is None
                else load_camera(calibration)
            )
            self.backend = self._robot(link, source, link_options)
        self._core = TaskCore(
            self.task,
            self.robot_config,
            self.camera,
            obs_type,
            action_type,
            type(self).__name__,
            self.backend,
        )
        self.action_space = self._core.action_space
        self.observation_space = self._core.observation_space
        self._batch_space = batch_space(self.observation_space, 1)
        self.task_spec = self._core.spec  # what agents read, as on the simulator
        if reset_routine is None and self.sim_path is not None:
            reset_routine = SimReset.on_path(
                self.link.drive,  # type: ignore[union-attr]
                self.sim_path,
                self.camera,
                self.task.start_s,
                self.task.start_offset,
            )
        self.reset_routine = reset_routine or operator_reset()

        self._closed = False
        # STOP at exit and on SIGINT/SIGTERM/SIGHUP; a weak reference, so the guard does
        # not keep an abandoned env (and its link) alive
        ref = weakref.ref(self)
        self._guard = StopGuard(lambda: _stop_if_open(ref), signals=handle_sigint)
        self._started = False
        self.last_info: dict[str, Any] = {}  # the info of the last step

    def _robot(
        self, link: str | Link, source: int | str | FrameSource, options: Any
    ) -> RobotBackend:
        """The robot's backend: the link opened, then the image source."""
        options = dict(options or {})
        if isinstance(link, str):  # the simulated link's lease too
            options.setdefault("lease", self.task.dt + 0.1)
        self.link = open_link(link, **options)
        try:
            self.source, self.sim_path = open_source(source, self.camera, self.link, self.task)
        except BaseException:
            self.link.close()
            raise
        return RobotBackend(
            self.link,
            self.source,
            self.camera,
            self.task,
            self.lost_frames,
            self.link_timeout,
            self.camera_timeout,
            self.frame_timeout,
            self.sim_path,
            self._max_overruns,
        )

    def _replay(self, file: str, link: str | Link, calibration: Any) -> ReplayBackend:
        """A recording's backend: its frames, odometry and calibration; no link."""
        if not (isinstance(link, str) and is_sim(link)):
            raise ValueError(
                f"source={file!r} replays a recording, which drives no robot: use "
                f"link='sim' (got link={link!r})"
            )
        if calibration is not None:
            raise ValueError(
                f"source={file!r} replays a recording with its own calibration; "
                "leave calibration out"
            )
        return ReplayBackend(Recording(file), self.lost_frames)

    @property
    def compute_delay(self) -> float:
        """[s] Extra delay from a frame to its command, in [0, 10] s (default 0).

        On the robot the agent's own computing time is real already; a non-zero value
        (``task.compute_delay``, or ``env.set_wrapper_attr("compute_delay", d)``) holds
        each command back by d more, to test an agent's margin. With d >= Ts the frames
        captured meanwhile are dropped, floor(d / Ts) whole periods on the previous
        command, as in the simulator.
        """
        return self._core.compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._core.compute_delay = delay

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.backend.stop()
        self._started = False
        self.reset_routine(self)
        estimator = self._core.estimates[0]
        estimator.reset()
        features = self.backend.wait_for_path(self.reset_timeout, estimator)
        if features is None:
            raise ResetError(f"no camera frame within reset_timeout = {self.reset_timeout} s")
        if features is None or not estimator.visible:
            reason = getattr(features, "reason", "")
            raise ResetError(
                f"the path is not visible after the reset routine ({reason}); "
                "place the robot so that the tape crosses the image centre row"
            )
        obs, cols = new_obs(self._batch_space), self._core.new_columns()
        self._core.begin(ONE, obs, cols)
        self._started = True
        info = frame_info(cols, 0)
        info["reward_terms"] = {}
        return first_row(obs), info

    def step(self, action):
        if not self._started:  # a step before reset() would drive a robot nobody placed
            raise RealRobotError("call reset() before step(): the robot has not been placed")
        actions = self._core.action.validate(action)[None, :]  # raises on NaN / inf
        obs = new_obs(self._batch_space)
        reward, terminated, truncated, cols = self._core.step(actions, ONE, obs)
        info = self.last_info = step_info(cols, 0)  # for the run's summary (real.health)
        return first_row(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def camera_image(self) -> np.ndarray:
        """The last camera frame, RGB uint8 (height, width, 3) at the calibration's size."""
        if not self._started:
            raise RuntimeError("call reset() first: no camera frame yet")
        return self.backend.images(ONE, gray=False)[0].copy()

    def render(self):
        if self.render_mode == "rgb_array" and self._started:
            return self.backend.images(ONE, gray=False)[0]
        return None

    def close(self) -> None:
        """Stop the robot, release the link and the camera; idempotent."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            self.backend.close()
            if self.link is not None:
                self.link.close()
        finally:
            if self.source is not None:
                self.source.close()
            self._guard.release()


def _stop_if_open(ref: weakref.ReferenceType[RealRobotEnv]) -> None:
    env = ref()
    if env is not None and not env._closed:
        env.backend.stop()


__all__ = [
    "CameraError",
    "RealRobotEnv",
    "RealRobotError",
    "ResetError",
    "SimReset",
    "operator_reset",
]
