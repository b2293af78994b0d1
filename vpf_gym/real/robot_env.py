"""RealRobotEnv: the visual path-following task on the real EV3 robot (or a dry run)."""

from __future__ import annotations

import logging
import math
import time
import weakref
from collections.abc import Mapping
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from vpf_gym.config import RobotConfig, TaskConfig
from vpf_gym.envs.core import TaskCore
from vpf_gym.kinematics import forward_kinematics
from vpf_gym.real.camera_choice import is_sim, load_camera, open_source
from vpf_gym.real.camera_source import CameraError, Frame, FrameSource
from vpf_gym.real.health import FAULT_CODES, LoopStats
from vpf_gym.real.links import Link, SimLink, WheelState, open_link
from vpf_gym.real.links.worker import LinkWorker
from vpf_gym.real.resets import ResetRoutine, SimReset, operator_reset, replay_reset
from vpf_gym.real.safety import StopGuard
from vpf_gym.recording import RecordingSource
from vpf_gym.vision.camera import Camera

logger = logging.getLogger(__name__)


class RealRobotError(RuntimeError):
    """Base of the errors RealRobotEnv raises at run time."""


class ResetError(RealRobotError):
    """The reset routine finished but the camera does not see the path (or no frames)."""


class RealRobotEnv(gym.Env):
    """
    ## Description

    The task of ``VisualPathFollow-v0`` on hardware: the paper's LEGO EV3 robot with a
    webcam. Each :meth:`step` sends the action's wheel speed references over the link
    (``EV3DirectLink``, ``BridgeLink`` or ``SimLink``), waits for the control period
    ``dt`` on the monotonic clock, then takes the **newest** camera frame and the newest
    wheel state. The image goes through the same Camera model (from the calibration
    file) and the same ``vpf_gym.vision.features`` as in simulation, so every agent
    runs unchanged.

    ## Action Space

    Identical to ``VisualPathFollow-v0`` (``vpf_gym.envs.actions``): ``omega``
    (default, v fixed at ``speed``), ``unicycle`` or ``wheels``; a ``Box(-1, 1)``;
    out-of-range values are clipped, NaN/inf raise ``ValueError``.

    ## Observation Space

    Identical to ``VisualPathFollow-v0`` (``vpf_gym.envs.observations``): ``rgb``,
    ``gray``, ``features`` or ``dict``, with the image size of the calibration. The
    ``features`` mean what they mean on the simulator: ``[Z, theta_r, c]`` from
    ``vision.features.extract`` (the last visible values are held while the path is not
    visible) and ``[v, omega]`` from the wheel speeds via eqs 2-3. ``state`` (the
    simulator's ground truth) does not exist here and is refused.

    ## Rewards

    The simulated env's terms, with progress estimated from odometry
    (``v cos(theta_r) dt``) since there is no ground truth: ``progress`` x that,
    minus ``lateral`` x |Z| / 0.1 m, ``heading`` x |theta_r| / 0.8 rad,
    ``action_change`` x |a_k - a_(k-1)|, and ``path_lost`` once on termination.

    ## Starting State

    :meth:`reset` stops the robot, runs the reset routine (default
    :func:`operator_reset`: the operator places the robot and presses Enter), then waits
    up to ``reset_timeout`` for a frame in which the path is visible (``ResetError``
    otherwise).

    ## Episode End

    * terminated: the path was not found, or lay outside the calibrated window
      ``task.view_window`` (default the paper's |Z| <= 0.1 m, |theta_r| <= 0.8 rad), in
      ``lost_frames`` consecutive fresh frames;
    * truncated: no valid wheel state for ``link_timeout`` [s] (``info["fault"] ==
      "link"``), no fresh frame for ``camera_timeout`` [s] (``"camera"``), or
      ``max_overruns`` steps in a row sent their command more than dt/2 after its
      deadline (``"overrun"``: the loop cannot keep its rate); the robot is stopped.
      Use a ``TimeLimit`` wrapper for a step budget.

    ## Info

    ``Z``, ``theta_r``, ``curvature``, ``path_visible``, ``v``, ``omega``,
    ``wheel_speeds``, ``wheel_refs``, ``is_success`` (always False: no ground truth),
    ``overrun`` [s] (how late the step's deadline was met), ``frame_age`` [s] (deadline
    minus capture time of the frame used), ``frame_fresh``, ``rtt`` [s], ``crc_errors``,
    ``link_timeouts``, ``io_errors``, ``reconnects``, ``dropped_frames`` (frames the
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
    ``"sim"`` or a :class:`Link`), ``camera`` (webcam index, video file path, a
    recording ``FILE.npz`` of :class:`vpf_gym.recording.Recorder`, replayed one frame
    per step, ``"sim"`` or a :class:`FrameSource`), ``calibration`` (path of a ``vpf-gym
    calibrate`` file or a :class:`Camera`; default: the ideal camera of
    ``CameraConfig()``, for dry runs), ``obs_type``, ``action_type``, ``robot``,
    ``task`` and TaskConfig fields (``speed``, ``dt``, ``path``), ``lost_frames`` (3),
    ``link_timeout`` (1.5 s), ``camera_timeout`` (1.0 s), ``frame_timeout`` (per-step
    wait for a fresh frame, default ``dt / 2``), ``reset_routine``, ``reset_timeout``
    (5 s), ``link_options`` (forwarded to the link constructor; ``lease`` defaults to
    ``dt + 0.1`` for every link spec), ``handle_sigint`` (True), ``max_overruns`` (5).

    A dry run without any hardware: ``RealRobotEnv(link="sim", camera="sim")``. The
    link drives a simulated robot in real time (:class:`~vpf_gym.real.links.SimLink`),
    the camera renders that robot's view of a tape laid along ``task.path`` (default
    ``"paper"``; :class:`~vpf_gym.real.camera_source.SyntheticSource`) through the
    calibration, and the default reset routine puts the robot on the path at
    ``task.start_s`` with Z = ``task.start_offset`` (:class:`SimReset`) instead of
    asking an operator. The dry run's path is ``env.sim_path``; its ``info`` also has the
    simulated robot's ``pose`` (x, y, psi).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        link: str | Link = "sim",
        camera: int | str | FrameSource = 0,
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

        # the synthetic camera *is* the ideal camera: no calibration needed or warned about
        self.camera = (
            Camera.from_config()
            if is_sim(camera) and calibration is None
            else load_camera(calibration)
        )
        self.action_type, self.obs_type = action_type, obs_type
        self._core = TaskCore(
            self.task,
            self.robot_config,
            self.camera,
            obs_type,
            action_type,
            type(self).__name__,
            has_truth=False,
        )
        self.action_space = self._core.action_space
        self.observation_space = self._core.observation_space
        self.task_spec = self._core.spec  # what agents read, as on the simulator
        self.lost_frames = lost_frames
        self.link_timeout = link_timeout
        self.camera_timeout = camera_timeout
        self.frame_timeout = self.task.dt / 2 if frame_timeout is None else frame_timeout
        self.reset_timeout = reset_timeout

        self.loop_stats = LoopStats(self.task.dt, max_overruns)  # raises on a bad count
        options = dict(link_options or {})
        if isinstance(link, str):  # the simulated link's lease too (it was a fixed 0.25 s)
            options.setdefault("lease", self.task.dt + 0.1)
        self.link = open_link(link, **options)
        self._io = LinkWorker(self.link)  # the link's I/O, apart from the agent's compute
        try:
            # sim_path: the dry run's path (camera="sim"), else None
            self.source, self.sim_path = open_source(camera, self.camera, self.link, self.task)
        except BaseException:
            self._io.close()
            self.link.close()
            raise
        if reset_routine is None and self.sim_path is not None:
            reset_routine = SimReset.on_path(
                self.link.drive,  # type: ignore[attr-defined]
                self.sim_path,
                self.camera,
                self.task.start_s,
                self.task.start_offset,
            )
        if reset_routine is None and isinstance(self.source, RecordingSource):
            reset_routine = replay_reset  # the recording starts where it started
        self.reset_routine = reset_routine or operator_reset()

        self._closed = False
        # STOP at exit and on SIGINT/SIGTERM/SIGHUP; a weak reference, so the guard does
        # not keep an abandoned env (and its link) alive
        ref = weakref.ref(self)
        self._guard = StopGuard(lambda: _stop_if_open(ref), signals=handle_sigint)
        self._frame: Frame | None = None
        self._state: WheelState | None = None  # read at the end of the last step
        self._lost = 0
        self._deadline = time.monotonic()
        self._last_fresh = time.monotonic()
        self._steps = 0
        self._frame_timeouts = 0
        self._needs_reset = True
        self.last_info: dict[str, Any] = {}  # the info of the last step
        self._last_command = math.nan  # [s] when the previous step's command went out

    @property
    def compute_delay(self) -> float:
        """[s] Extra delay from a frame to its command, in [0, 10] s (default 0).

        On the robot the agent's own computing time is real already; a non-zero value
        (``task.compute_delay``, or ``env.set_wrapper_attr("compute_delay", d)``) holds
        each command back by d more, to test an agent's margin. With d >= Ts steps
        overrun and the camera's newest frame is used, so frames are dropped as on a
        slow computer.
        """
        return self._core.compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._core.compute_delay = delay

    # ------------------------------------------------------------------ construction
    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._io.stop()
        self._core.start()
        self.reset_routine(self)
        deadline = time.monotonic() + self.reset_timeout
        features = None
        while time.monotonic() < deadline:
            frame = self.source.read(timeout=min(0.5, max(0.0, deadline - time.monotonic())))
            if frame is None:
                continue
            self._frame = frame
            features = self._extract(frame.image)
            if features.visible:
                break
        if self._frame is None:
            raise ResetError(f"no camera frame within reset_timeout = {self.reset_timeout} s")
        if features is None or not features.visible:
            reason = getattr(features, "reason", "")
            raise ResetError(
                f"the path is not visible after the reset routine ({reason}); "
                "place the robot so that the tape crosses the image centre row"
            )
        self._lost = 0
        self._steps = 0
        now = time.monotonic()
        self._deadline = now
        self._last_fresh = now
        self._needs_reset = False
        self.loop_stats.start()
        self._last_command = math.nan
        self._state = self._io.fresh_state()
        info = self._info(features, None, now, fresh=True, overrun=0.0, fault="", terms={})
        return self._observe(), info

    def step(self, action):
        if self._needs_reset:  # a step before reset() would drive a robot nobody placed
            raise RealRobotError("call reset() before step(): the robot has not been placed")
        command = self._core.command(action)  # raises ValueError on NaN / inf
        if self._core.compute_delay > 0:
            time.sleep(self._core.compute_delay)  # the modelled compute time (property)
        self._io.command(*command.wheel_refs)  # the I/O thread sends it
        # Fixed-rate schedule on the monotonic clock; an overrun re-anchors the schedule
        # instead of trying to catch up with a burst of short steps.
        self._deadline += self.task.dt
        now = time.monotonic()
        if not math.isnan(self._last_command):
            self.loop_stats.record(now - self._last_command, now - self._deadline)
        self._last_command = now
        overrun = max(0.0, now - self._deadline)
        if overrun > 0:
            self._deadline = now
        else:
            time.sleep(self._deadline - now)
        frame = self.source.read(timeout=self.frame_timeout)
        now = time.monotonic()
        fresh = frame is not None
        if fresh:
            self._frame = frame
            self._last_fresh = now
        else:
            self._frame_timeouts += 1
        features = self._extract(self._frame.image) if fresh else None  # type: ignore[union-attr]
        if features is not None:
            self._lost = 0 if self._core.estimator.visible else self._lost + 1
        self._steps += 1

        # read the wheels at the end of the step (read -> update -> write), waiting at
        # most a quarter period: a dead link must not make the loop overrun
        measured = self._io.fresh_state(min(self._io.fresh_timeout, self.task.dt / 4))
        self._state = measured or self._io.latest_state()
        state = self._state
        now = time.monotonic()
        fault = ""
        if state is None or now - state.t > self.link_timeout:
            fault = "link"
        elif now - self._last_fresh > self.camera_timeout:
            fault = "camera"
        elif self.loop_stats.persistent:
            fault = "overrun"
        terminated = self._lost >= self.lost_frames
        truncated = bool(fault)
        if terminated or truncated:
            self._io.stop()

        v, _ = self._velocities()
        z, theta_r, _ = self._core.estimator.held
        # No map of the path here: P_r's progress is estimated from the speed along it.
        progress = v * math.cos(theta_r) * self.task.dt
        terms = self._core.reward(progress, z, theta_r, command.action, terminated)
        info = self._info(features, command, now, fresh, overrun, fault, terms)
        self.last_info = info  # for the run's summary (vpf_gym.real.health.run_summary)
        return self._observe(), float(sum(terms.values())), terminated, truncated, info

    def camera_image(self) -> np.ndarray:
        """The last camera frame, RGB uint8 (height, width, 3) at the calibration's size."""
        if self._frame is None:
            raise RuntimeError("call reset() first: no camera frame yet")
        return self._image(gray=False).copy()

    def render(self):
        if self.render_mode == "rgb_array" and self._frame is not None:
            return self._image(gray=False)
        return None

    def close(self) -> None:
        """Stop the robot, release the link and the camera; idempotent."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            self._io.stop()
            self._io.close()
            self.link.close()
        finally:
            self.source.close()
            self._guard.release()

    # ------------------------------------------------------------------ helpers
    def _image(self, gray: bool) -> np.ndarray:
        assert self._frame is not None
        image = self._frame.image
        if image.shape[:2] != (self.camera.height, self.camera.width):
            image = cv2.resize(
                image, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA
            )
        if gray:
            return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        return image

    def _extract(self, image: np.ndarray):
        if image.shape[:2] != (self.camera.height, self.camera.width):
            image = cv2.resize(
                image, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA
            )
        return self._core.estimate(image)

    def _velocities(self) -> tuple[float, float]:
        state = self._state
        if state is None:
            return 0.0, 0.0
        return forward_kinematics(state.speed1, state.speed2, self.robot_config)

    def _observe(self):
        kind = self._core.obs.image
        image = self._image(kind == "gray") if kind else None
        return self._core.observe(image, self._velocities())

    def _info(
        self,
        features: Any,
        command: Any,
        now: float,
        fresh: bool,
        overrun: float,
        fault: str,
        terms: dict[str, float],
    ) -> dict[str, Any]:
        state = self._state
        v, omega = self._velocities()
        st = self.link.stats
        z, theta_r, curvature = (float(x) for x in self._core.estimator.held)
        info = {
            "Z": z,
            "theta_r": theta_r,
            "curvature": curvature,
            "path_visible": bool(features is not None and self._core.estimator.visible),
            "v": v,
            "omega": omega,
            "wheel_speeds": np.array([state.speed1, state.speed2]) if state else np.zeros(2),
            "wheel_refs": np.array(command.wheel_refs if command else (0.0, 0.0)),
            "is_success": False,
            "overrun": overrun,
            "frame_age": now - self._frame.t if self._frame is not None else math.inf,
            "frame_fresh": fresh,
            "rtt": st.last_rtt,
            "crc_errors": st.crc_errors + st.device_crc_errors,
            "link_timeouts": st.timeouts,
            "io_errors": st.io_errors,
            "reconnects": st.reconnects,
            "dropped_frames": self.source.dropped,
            "frame_timeouts": self._frame_timeouts,
            "lost_count": self._lost,
            "fault": fault,
            "fault_code": FAULT_CODES[fault],
            "time": self._steps * self.task.dt,
            "reward_terms": dict(terms),
            # health (issue 22): fresh odometry, rtt distribution, loop rate, device flags
            "odometry_age": now - state.t if state else math.inf,
            **{k: x for k, x in self.link.rtt.as_dict().items() if k in ("rtt_p50", "rtt_p99")},
            "overruns": self.loop_stats.overruns,
            "max_period": self.loop_stats.max_period,
            "steps": self._steps,
            "frames": self.source.delivered,
            "framing_errors": st.framing_errors,
            "saturated": st.saturated,
            "bad_frames": st.device_bad_frames,
            "command_expiries": self._io.command_expiries,
        }
        if isinstance(self.link, SimLink):  # a dry run knows where its robot is
            snap = self.link.drive.snapshot()
            info["pose"] = np.array([snap.x, snap.y, snap.psi])
        return info


def _stop_if_open(ref: weakref.ReferenceType[RealRobotEnv]) -> None:
    env = ref()
    if env is not None and not env._closed:
        env._io.stop()


__all__ = [
    "CameraError",
    "RealRobotEnv",
    "RealRobotError",
    "ResetError",
    "SimReset",
    "operator_reset",
]
