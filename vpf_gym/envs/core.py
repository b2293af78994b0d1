"""The task core both envs are thin shells over: one validation, spaces, commands,
observations, the vision estimate and the reward.

:class:`TaskCore` is built by :class:`~vpf_gym.envs.visual_path_follow.VisualPathFollowEnv`
(the simulated backend: pymunk robot, floor raster, ground truth) and by
:class:`~vpf_gym.real.robot_env.RealRobotEnv` (the real backend: a link, a camera
source). Each backend supplies per step the camera image, the measured (v, omega) and
what it knows of the path; the core turns those into the observation and the reward
terms the same way on both, so an agent cannot tell the backends apart by the API.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from vpf_gym.config import RobotConfig, TaskConfig, check_range
from vpf_gym.envs.actions import WheelCommand, make_action_type
from vpf_gym.envs.observations import Observation, make_observation_type
from vpf_gym.envs.task import TaskSpec, reward_terms
from vpf_gym.vision.camera import Camera


def checked_delay(owner: str, delay: float) -> float:
    """``delay`` [s] as a float if it is a valid compute delay (``TaskConfig``'s range,
    [0, 10] s, finite); else ``ValueError`` (``TypeError`` for a non-number) naming
    ``owner``, the range and the value. NumPy scalars are accepted, bools are not."""
    lo, hi, unit, *_ = TaskConfig._ranges["compute_delay"]
    if isinstance(delay, numbers.Real) and not isinstance(delay, bool):
        delay = float(delay)
    check_range(owner, "compute_delay", delay, lo, hi, unit)
    return float(delay)


class FeatureEstimator:
    """The vision estimate of (Z, theta_r, c) from camera images, holding the last seen.

    ``camera`` took the images; ``window`` [m, rad] is the calibrated (|Z|, |theta_r|)
    view (:attr:`TaskConfig.view_window`). While the path is not visible the last
    visible values are held (zeros before the first), as a controller on the robot
    would; :attr:`visible` says whether the last image showed the path.
    """

    def __init__(self, camera: Camera, window: tuple[float, float] | None) -> None:
        self.camera = camera
        self.window = window
        self.held = np.zeros(3)  # [m, rad, 1/m]
        self.visible = False
        self.last: Any = None  # the last PathFeatures

    def reset(self) -> None:
        self.held = np.zeros(3)
        self.visible = False
        self.last = None

    def update(self, image: np.ndarray) -> Any:
        """Run the vision module on ``image``; returns its ``PathFeatures``."""
        from vpf_gym.vision.features import extract  # compiled front end, loaded on use

        f = extract(image, self.camera, window=self.window)
        self.last = f
        self.visible = bool(f.visible and math.isfinite(f.Z) and math.isfinite(f.theta_r))
        if self.visible:
            c = f.curvature if math.isfinite(f.curvature) else self.held[2]
            self.held = np.array([f.Z, f.theta_r, c])
        return f


class TaskCore:
    """Validation, spaces, commands, observations and reward of one task.

    ``task`` and ``robot`` are the validated configurations, ``camera`` the camera
    model (simulated or calibrated), ``obs_type`` / ``action_type`` the names of
    :mod:`vpf_gym.envs.observations` / :mod:`vpf_gym.envs.actions`. ``owner`` names the
    env in error messages; ``has_truth`` False for a backend without ground truth
    (it then refuses the ``state`` observation). ``compute_delay`` [s] is the delay from
    a frame to its action taking effect (initially ``task.compute_delay``): how a
    backend applies it is its own (the simulator in ticks, the robot by waiting).
    """

    def __init__(
        self,
        task: TaskConfig,
        robot: RobotConfig,
        camera: Camera,
        obs_type: str,
        action_type: str,
        owner: str,
        has_truth: bool = True,
    ) -> None:
        if task.speed > robot.v_max:
            raise ValueError(
                f"{owner}: speed must be in [0, robot.v_max = {robot.v_max}] m/s, got {task.speed}"
            )
        self.task, self.robot, self.camera, self.owner = task, robot, camera, owner
        if obs_type == "state" and not has_truth:
            raise ValueError(
                f"{owner}: obs_type 'state' is the simulator's ground truth, which this "
                "backend does not have; use 'features' (the vision estimate), 'rgb', "
                "'gray' or 'dict'"
            )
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
        self.estimator = FeatureEstimator(camera, task.view_window)
        self.prev_action = np.zeros(self.action_space.shape)
        self.compute_delay = task.compute_delay

    def start(self) -> None:
        """A new episode: at rest, nothing seen yet."""
        self.prev_action = np.zeros(self.action_space.shape)
        self.estimator.reset()

    def command(self, action: Any) -> WheelCommand:
        """The action as wheel references; raises ``ValueError`` if not finite."""
        return self.action.to_command(action)

    @property
    def compute_delay(self) -> float:
        """[s] Delay d from a frame to its action taking effect, in [0, 10] s."""
        return self._compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._compute_delay = checked_delay(self.owner, delay)

    def estimate(self, image: np.ndarray) -> Any:
        """Run the vision estimate on a new camera frame; returns its ``PathFeatures``."""
        return self.estimator.update(image)

    def observe(
        self,
        image: np.ndarray | None,
        measured: tuple[float, float],
        truth: tuple[float, float, float] | None = None,
    ) -> Observation:
        """The observation of one frame.

        ``image`` as :attr:`ObservationType.image` asks for (None if it asks for none),
        ``measured`` the odometry (v [m/s], omega [rad/s]), ``truth`` the true
        (Z, theta_r, c) for a ``state`` observation. The ``features`` are the
        estimator's (:meth:`estimate` the frame first).
        """
        features = np.array([*self.estimator.held, *measured]) if self.obs.estimate else None
        state = np.array([*truth, *measured]) if truth is not None else None
        return self.obs.observe(image, features, state)

    def reward(
        self, progress: float, Z: float, theta_r: float, action: np.ndarray, lost: bool
    ) -> dict[str, float]:
        """The step's reward terms (:func:`reward_terms`); remembers ``action``.

        ``progress`` [m] P_r advanced, ``Z`` [m] and ``theta_r`` [rad] after the step,
        ``lost`` the path left the view, ``action`` the clipped normalised action that
        drove the period.
        """
        change = float(np.abs(action - self.prev_action).sum())
        self.prev_action = action
        terms = reward_terms(
            self.task.reward, self.spec.reward_scale, progress, Z, theta_r, change, lost
        )
        return terms  # type: ignore[return-value]
