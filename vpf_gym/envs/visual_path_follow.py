"""VisualPathFollow-v1: follow a tape line on the floor with a downward-tilted camera."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from vpf_gym.config import (
    CameraConfig,
    RandomizationConfig,
    RobotConfig,
    TaskConfig,
    WebcamConfig,
)
from vpf_gym.envs.core import TaskCore
from vpf_gym.envs.ground import Floor
from vpf_gym.envs.observations import Observation
from vpf_gym.envs.scene import Scene
from vpf_gym.envs.sim_backend import SimBackend
from vpf_gym.envs.step_info import ONE, first_row, frame_info, new_obs, step_info
from vpf_gym.envs.world import DiffDriveRobot
from vpf_gym.paths import Path
from vpf_gym.vision.camera import Camera

if TYPE_CHECKING:
    from vpf_gym.envs.rendering import TopDownRenderer


class VisualPathFollowEnv(gym.Env[Observation, np.ndarray]):
    """
    ## Description

    A differential-drive robot (the paper's LEGO EV3 platform) follows a dark tape path
    on a light floor using only a camera pitched down at the floor, as in "Nonlinear
    Model Predictive Visual Path Following Control to Autonomous Mobile Robots". The
    robot is a pymunk body driven by two PID-controlled DC motors (inner loop at
    ``robot.control_rate`` >= 100 Hz); each env step lasts ``dt`` = Ts = 0.2 s, during
    which the commanded (v, omega) goes through the saturation of eq 41 and the inverse
    kinematics of eq 42 to wheel speed references. The image is drawn from the tape's
    geometry through the camera's homography (:mod:`vpf_gym.vision.tape_render`).

    The paper's errors are measured on the *horizon line*, the ground line seen by the
    image's centre row, at H ~ 0.25 m ahead of the robot: ``Z`` is the lateral offset
    of the point P_r where the path crosses it (Z > 0 on the right), ``theta_r`` the
    robot heading minus the path heading at P_r, ``c`` the path curvature there (> 0
    turning left). When the path crosses the horizon twice, P_r is the crossing closest
    to the robot's longitudinal axis (section 2).

    The computer in the loop is part of the task: an action takes effect
    ``compute_delay`` = d [s] after the frame it was computed from (``task.compute_delay``,
    or the :attr:`compute_delay` property between steps, e.g. through wrappers with
    ``env.set_wrapper_attr("compute_delay", d)``). Until then the previous command keeps
    driving the wheels. With d >= Ts the agent misses frames, as the paper's NC and SC
    did at 0.2 m/s (section 4.4, Fig 12): one ``step`` then runs floor(d / Ts) whole
    periods on the previous command (their frames are never observed, their rewards are
    summed; an episode that ends among them ends there) and the new command starts
    d mod Ts into the next period. Delays are rounded to the inner-loop tick (10 ms).

    ## Action Space

    A ``Box(-1, 1)`` of float32, picked by ``action_type``:

    | action_type | shape | meaning |
    |---|---|---|
    | ``omega`` (default) | (1,) | omega / omega_max; forward speed fixed at ``speed`` (the paper) |
    | ``unicycle`` | (2,) | (v / v_max, omega / omega_max) |
    | ``wheels`` | (2,) | (right, left) wheel speed references / wheel_speed_limit |

    Values outside [-1, 1] are clipped; NaN or infinite values raise ``ValueError``.

    ## Observation Space

    Picked by ``obs_type``: ``rgb`` (default) a uint8 image (height, width, 3);
    ``gray`` uint8 (height, width, 1); ``features`` float32
    ``[Z, theta_r, c, v, omega]``: (Z, theta_r, c) as the vision module estimates them
    from the camera image (m, rad, 1/m; the last visible values held while the path is
    not seen), exactly as on the real robot, and the speeds measured by odometry over
    the last period (1 degree encoder counts differenced over Ts, in m/s, rad/s);
    ``state`` the same vector with the *true* (Z, theta_r, c) at the horizon line
    (privileged information, e.g. for training a teacher; no image is rendered);
    ``dict`` with keys ``image`` (rgb) and ``features``. The default image is 96 x 128
    (``camera={"width":..., "height":...}``). The true values are in ``info`` always.

    ## Rewards

    Per step: ``progress`` x (metres P_r advanced along the path) minus ``lateral`` x
    |Z| / 0.1 m, minus ``heading`` x |theta_r| / 0.8 rad, minus ``action_change`` x
    |a_k - a_(k-1)|, and ``path_lost`` once when the path leaves the view. Weights in
    ``TaskConfig.reward`` (``reward={"path_lost": ...}``), by default 10 per metre, 0.1,
    0.05, 0.05 and 100 (so losing the path scores below even a jittery completion). Each
    term is in ``info["reward_terms"]`` (of the last period when a step drops frames;
    the step's reward is the sum over its periods).

    ## Starting State

    At rest, placed so that the horizon line crosses the path at arc length
    ``start_s`` with Z = ``start_offset`` and theta_r = ``start_heading`` (plus
    uniform noise of ``randomization.start_offset`` / ``start_heading``). The three
    may be overridden per episode with ``reset(options={"start_s": ..., ...})``;
    ``env.unwrapped.place(s, Z, theta_r)`` restarts at a chosen error without
    redrawing a random path.

    ## Episode End

    ``terminated`` with ``info["is_success"] = True`` when P_r reaches the path's end
    (within ``end_tolerance``); ``terminated`` with ``is_success = False`` when no part
    of the path crosses the horizon line inside the image, or P_r leaves the calibrated
    window ``task.view_window`` (the paper's "path lost"; the window defaults to the
    paper's |Z| <= 0.1 m, |theta_r| <= 0.8 rad of section 4, None: the whole image);
    ``truncated`` at ``max_episode_steps`` (2000 steps, 400 s, for the registered id).

    ## Arguments

    ``gymnasium.make("VisualPathFollow-v1", speed=0.1, path="paper", obs_type="rgb",
    action_type="omega", render_mode=None, robot=None, camera=None,
    randomization=None, task=None, webcam=None, **task_fields)``: ``path`` is a name
    (``"paper"``, ``"paper_sharp"``, ``"paper_family"`` - a seeded member of a family
    of paper-like paths, ``path_options={"c_peak": ..., "curvature_rate": ...,
    "seed": ...}`` -, ``"line"``, ``"circle"``, ``"s_curve"``, ``"figure_eight"``,
    ``"random"`` - a new random path per reset, or with ``path_steps=k > 0`` one kept
    for the resets until k env steps were spent on it; a seeded reset always draws a
    new one), a :class:`vpf_gym.paths.Path` or (N, 2) waypoints [m];
    ``robot``, ``camera``, ``randomization``, ``task`` and ``webcam`` take the dataclasses of
    :mod:`vpf_gym.config` or dicts of their fields; any :class:`TaskConfig` field may
    also be given directly (``speed``, ``dt``, ``path_options``, ``line_width``, ...).
    Unknown keys and out-of-range values raise errors naming them.

    ``info`` always has ``Z``, ``theta_r``, ``curvature``, ``s``, ``progress``,
    ``path_visible``, ``v``, ``omega``, ``wheel_speeds``, ``is_success`` plus the
    commanded ``v_cmd``, ``omega_cmd``, ``wheel_refs``, the ``pose`` (x, y, theta) and
    ``reward_terms``, the env ``time`` [s] (every period counted), the ``compute_delay``
    [s] of the step, ``frames_dropped`` (frames the agent never saw in this step) and
    ``skipped_frames``: for each dropped period, a dict of the same ground-truth keys
    (no nested ``skipped_frames``), so a recorder sees every frame. The camera model is
    ``env.unwrapped.camera`` and the path ``env.unwrapped.path``.

    ## Version History

    Gymnasium's rule applies from the first release on: a change that alters results
    registers the next version, and ``tests/test_env_version.py`` pins seeded rollouts
    of each version so that no such change goes in unnoticed. Every version stays
    registered with its release's behaviour.

    * v1 (vpf_gym 0.3.0): the camera images are drawn from the tape's geometry
      (:mod:`vpf_gym.vision.tape_render`: the tape exactly ``line_width`` wide with
      edges antialiased over each pixel's footprint, the floor's mottling a hashed
      random field of the same scale and strength) instead of warped from a 2 mm floor
      raster, so a random path costs ~3 kB instead of ~20 MB. ``state`` observations,
      the dynamics, rewards and episode ends are v0's; images and so ``features``
      differ slightly (``benchmarks/results/tape_render.md``). New, off by default:
      ``webcam`` (:class:`~vpf_gym.config.WebcamConfig`) and the per-run mount,
      exposure and wheel-radius draws of :class:`~vpf_gym.config.RandomizationConfig`.
      ``gym.make("VisualPathFollow-v0")`` is ``renderer="raster"``.

    * v0 (vpf_gym 0.2.0, the first release): the behaviour every committed result was
      produced with. Its pre-release history did not bump the id, because nothing was
      released or published under the earlier behaviours (CHANGELOG.md says why): the
      ``paper`` path came to follow the paper's evidence (its sharp predecessor is
      ``paper_sharp``); the path counts as visible only inside the paper's calibrated
      view window; the encoders count 1 degree tacho steps and (v, omega) are odometry
      over each period; ``compute_delay`` drops frames beyond Ts; ``path_lost`` = 100;
      ``features`` became the vision estimate (as on the robot) and the ground-truth
      vector the ``state`` observation.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 5}
    action_space: spaces.Box  # every action type is a Box(-1, 1)

    def __init__(
        self,
        render_mode: str | None = None,
        obs_type: str = "rgb",
        action_type: str = "omega",
        robot: RobotConfig | Mapping[str, Any] | None = None,
        camera: CameraConfig | Mapping[str, Any] | None = None,
        randomization: RandomizationConfig | Mapping[str, Any] | None = None,
        task: TaskConfig | Mapping[str, Any] | None = None,
        webcam: WebcamConfig | Mapping[str, Any] | None = None,
        **task_fields: Any,
    ) -> None:
        unknown = sorted(set(task_fields) - set(TaskConfig.field_names()))
        if unknown:
            own = "render_mode obs_type action_type robot camera randomization task webcam"
            allowed = [*own.split(), *TaskConfig.field_names()]
            raise TypeError(
                f"unknown VisualPathFollowEnv argument(s) {unknown}; allowed: {', '.join(allowed)}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of "
                f"{self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.task = TaskConfig.coerce(task).replace(**task_fields)
        self.robot_config = RobotConfig.coerce(robot)
        self.camera_config = CameraConfig.coerce(camera)
        self.randomization = RandomizationConfig.coerce(randomization)
        self.webcam_config = WebcamConfig.coerce(webcam)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}

        self.camera = Camera.from_config(self.camera_config)
        self.backend = SimBackend(
            1,
            self.task,
            self.robot_config,
            self.camera,
            self.camera_config,
            self.randomization,
            batched=False,
            pictures=True,
            webcam=self.webcam_config,
        )
        self._core = TaskCore(
            self.task,
            self.robot_config,
            self.camera,
            obs_type,
            action_type,
            type(self).__name__,
            self.backend,
        )
        self.action_type, self.obs_type = action_type, obs_type
        self.task_spec = self._core.spec  # what agents read: get_wrapper_attr("task_spec")
        self.action_space = self._core.action_space  # type: ignore[assignment]
        self.observation_space = self._core.observation_space
        self._batch_space = batch_space(self.observation_space, 1)
        self.scene: Scene = self.backend.scenes[0]
        self.robot: DiffDriveRobot = self.backend.robots.robots[0]  # type: ignore[union-attr]
        self._renderer: TopDownRenderer | None = None
        self._last_info: dict[str, Any] | None = None  # of the last reset or step

    @property
    def path(self) -> Path:
        """The path of the current episode (a new one per reset for ``path="random"``)."""
        return self.scene.path

    @property
    def floor(self) -> Floor:
        """The top-down floor raster of the current path, for the human view of
        :meth:`render` (drawn when first asked for; the camera images are drawn from
        ``scene.tape``, the path's geometry)."""
        return self.scene.floor

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        self.backend.reset(0, self.np_random, seed is not None, options)
        return self._begin()

    def place(
        self, s: float, offset: float = 0.0, heading: float = 0.0
    ) -> tuple[Observation, dict[str, Any]]:
        """Put the robot at rest where the horizon crosses the path at arc length ``s``.

        ``offset`` [m] is the resulting Z and ``heading`` [rad] the resulting theta_r
        (eq 4 solved for P: P = P_r - H x_R + Z y_R). Starts a new episode on the
        current path and floor without redrawing them; returns ``(obs, info)`` like
        :meth:`reset`. Call :meth:`reset` once first.
        """
        if self._last_info is None:
            raise RuntimeError("call reset() before place()")
        self.backend.place(0, s, offset, heading)
        return self._begin()

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        if self._last_info is None:
            raise RuntimeError("call reset() before step(): the episode has not started")
        actions = self._core.action.validate(action)[None, :]  # raises on NaN / inf
        self.scene.np_random = self.np_random  # a user may have replaced the stream
        self.backend.count_steps(ONE)
        obs = new_obs(self._batch_space)
        reward, terminated, _, cols = self._core.step(actions, ONE, obs)
        info = self._last_info = step_info(cols, 0)
        if self.render_mode == "human":
            self.render()
        return first_row(obs), float(reward[0]), bool(terminated[0]), False, info

    def _begin(self) -> tuple[Observation, dict[str, Any]]:
        """The first observation and info of an episode the backend has just placed."""
        self.scene.np_random = self.np_random
        obs, cols = new_obs(self._batch_space), self._core.new_columns()
        self._core.begin(ONE, obs, cols)
        info = self._last_info = frame_info(cols, 0)
        info["reward_terms"] = {}
        if self.render_mode == "human":
            self.render()
        return first_row(obs), info

    @property
    def compute_delay(self) -> float:
        """[s] Delay d from a frame to its action taking effect, in [0, 10] s.

        Initialised from ``task.compute_delay``; set it between steps (through wrappers:
        ``env.set_wrapper_attr("compute_delay", d)``) to model the agent's compute time.
        d < Ts: the previous command runs for d (rounded to the inner-loop tick), the new
        one for the rest of the period; d >= Ts also drops floor(d / Ts) frames.
        """
        return self._core.compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._core.compute_delay = delay

    def render(self) -> np.ndarray | None:
        """A top-down view of floor, path, trail and robot, with the camera image inset.

        The inset is :meth:`camera_image`: the last observed image (noise-free when the
        observation has none), so rendering draws nothing from ``np_random`` and never
        changes the episode. ``rgb_array`` returns the frame; ``human`` shows it.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        info = self._last_info
        if info is None:
            raise RuntimeError("call reset() before render(): there is no episode to draw")
        from vpf_gym.envs.rendering import TopDownRenderer

        if self._renderer is None or self._renderer.floor is not self.floor:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = TopDownRenderer(
                self.floor, self.path, self.robot_config, self.render_mode
            )
        truth = {"visible": info["path_visible"], "Z": info["Z"]}
        frame = self._renderer.draw(
            self.robot.pose, self.scene.trail, self.camera, self.camera_image(), truth
        )
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def camera_image(self) -> np.ndarray:
        """The camera image at the current pose, RGB uint8 (height, width, 3); a copy.

        It is the image last rendered for the observation (with any configured
        randomization; a grey one converted to RGB) when the robot has not moved since;
        otherwise (``state`` observations, or frames dropped by ``compute_delay``) it is
        the noise-free view through the nominal camera, without
        camera jitter or photometric randomization. Either way it draws nothing from
        ``np_random``, so calling it (or :meth:`render`, whose inset it is) never changes
        the episode. Call :meth:`reset` first.
        """
        if self._last_info is None:
            raise RuntimeError("call reset() first")
        return self.scene.camera_image(self.camera, self.robot.pose)
