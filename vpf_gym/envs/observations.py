"""Observation types: the camera image, the path features, the true state, or both.

Each type has ``space()`` and ``observe(image, features, state) -> obs``. Images are
uint8 H x W x C (C = 3 for ``rgb``, 1 for ``gray``), the layout Stable-Baselines3's
CnnPolicy expects. The two vector types share one layout, float32
``[Z, theta_r, c, v, omega]`` ([m], [rad], [1/m], [m/s], [rad/s]), clipped to the
space's bounds, and differ in where (Z, theta_r, c) come from:

* ``features``: what the vision module estimates from the camera image
  (:class:`vpf_gym.vision.estimator.FeatureEstimator`), on the simulator as on the robot;
* ``state``: the simulator's ground truth at the horizon line (privileged information,
  for privileged training; the real robot has none).

(v, omega) are the robot's measured velocities from its wheel encoders in both.
"""

from __future__ import annotations

import math
from typing import Any, TypeAlias

import numpy as np
from gymnasium import spaces

from vpf_gym.config import RobotConfig
from vpf_gym.envs.step_info import put_obs

# What an env's reset/step return: an image or a vector (np.ndarray), or a dict of both
Observation: TypeAlias = np.ndarray | dict[str, np.ndarray]

FEATURE_NAMES = ("Z", "theta_r", "curvature", "v", "omega")
Z_BOUND = 1.0  # [m]
CURVATURE_BOUND = 50.0  # [1/m]


def feature_space(robot: RobotConfig) -> spaces.Box:
    """The Box of a ``[Z, theta_r, c, v, omega]`` vector for ``robot``."""
    v_lim = robot.wheel_speed_max  # [m/s]
    w_lim = 2.0 * robot.wheel_speed_max / robot.track_width  # [rad/s]
    high = np.array([Z_BOUND, math.pi, CURVATURE_BOUND, v_lim, w_lim], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


class ObservationType:
    """Base: ``image_size`` is (height, width) [pixels] of the camera image.

    ``image``: the env must render the camera image for it (``"rgb"``, ``"gray"``,
    ``None``: no image); ``estimate``: it holds the vision estimate (the env runs the
    vision module on the image); ``truth``: it holds the ground truth.
    """

    name = ""
    image: str | None = "rgb"
    estimate = False
    truth = False
    is_image = False  # the observation is the camera image itself (rgb, gray)

    def __init__(self, image_size: tuple[int, int], robot: RobotConfig) -> None:
        self.height, self.width = (int(n) for n in image_size)
        self.vector_space = feature_space(robot)

    def space(self) -> spaces.Space[Any]:
        raise NotImplementedError

    def observe(
        self, image: np.ndarray | None, features: np.ndarray | None, state: np.ndarray | None
    ) -> Observation:
        """The observation from the image, the estimated and the true vectors."""
        raise NotImplementedError

    def put_rows(
        self,
        obs: Any,
        rows: list[int],
        images: list[np.ndarray],
        features: np.ndarray | None,
        batch: np.ndarray | None = None,
    ) -> None:
        """Write :meth:`observe` of each row k (its image ``images[k]``, its estimated
        vector ``features[k]``, no state) into the batch ``obs`` at sub-env ``rows[k]``;
        ``batch``: the images as one (K, H, W, C) array, if they are (copied at once)."""
        if self.is_image and batch is not None:
            obs[rows] = batch
            return
        for k, (i, image) in enumerate(zip(rows, images, strict=True)):
            put_obs(obs, i, self.observe(image, None if features is None else features[k], None))

    def _image_space(self, channels: int) -> spaces.Box:
        return spaces.Box(0, 255, (self.height, self.width, channels), np.uint8)

    def _vector(self, vector: np.ndarray | None) -> np.ndarray:
        low, high = self.vector_space.low, self.vector_space.high
        return np.clip(np.asarray(vector, dtype=np.float32), low, high)


class RGBObservation(ObservationType):
    name = "rgb"

    def space(self) -> spaces.Box:
        return self._image_space(3)

    is_image = True

    def observe(self, image, features, state):
        return image


class GrayObservation(ObservationType):
    name = "gray"
    image = "gray"

    def space(self) -> spaces.Box:
        return self._image_space(1)

    is_image = True

    def observe(self, image, features, state):
        return image.reshape(self.height, self.width, 1)


class FeaturesObservation(ObservationType):
    name = "features"
    image = "gray"  # the vision module reads grey levels
    estimate = True

    def space(self) -> spaces.Box:
        return self.vector_space

    def observe(self, image, features, state):
        return self._vector(features)

    def put_rows(self, obs, rows, images, features, batch=None):
        obs[rows] = self._vector(features)  # observe() of every row in one clip


class StateObservation(ObservationType):
    name = "state"
    image = None
    truth = True

    def space(self) -> spaces.Box:
        return self.vector_space

    def observe(self, image, features, state):
        return self._vector(state)


class DictObservation(ObservationType):
    name = "dict"
    estimate = True

    def space(self) -> spaces.Dict:
        return spaces.Dict({"image": self._image_space(3), "features": self.vector_space})

    def observe(self, image, features, state):
        return {"image": image, "features": self._vector(features)}

    def put_rows(self, obs, rows, images, features, batch=None):
        if batch is None:
            super().put_rows(obs, rows, images, features)
        else:
            obs["image"][rows] = batch
            obs["features"][rows] = self._vector(features)


OBSERVATION_TYPES: dict[str, type[ObservationType]] = {
    cls.name: cls
    for cls in (
        RGBObservation,
        GrayObservation,
        FeaturesObservation,
        StateObservation,
        DictObservation,
    )
}


def make_observation_type(
    name: str, image_size: tuple[int, int], robot: RobotConfig
) -> ObservationType:
    """The observation type ``name`` for images of ``image_size`` = (height, width)."""
    if name not in OBSERVATION_TYPES:
        raise ValueError(f"unknown obs_type {name!r}; allowed: {', '.join(OBSERVATION_TYPES)}")
    return OBSERVATION_TYPES[name](image_size, robot)
