"""Observation types: the camera image, the ground-truth features, or both.

Each type has ``space()`` and ``observe(image, features) -> obs``. Images are uint8
H x W x C (C = 3 for ``rgb``, 1 for ``gray``), the layout Stable-Baselines3's CnnPolicy
expects. ``features`` is float32 ``[Z, theta_r, c, v, omega]``: the ground truth at the
horizon line ([m], [rad], [1/m]) and the robot's measured velocities from its wheel
encoders ([m/s], [rad/s]), clipped to the space's bounds.
"""

from __future__ import annotations

import math
from typing import TypeAlias

import numpy as np
from gymnasium import spaces

from vpf_gym.config import CameraConfig, RobotConfig

# What an env's reset/step return: an image or the features (np.ndarray), or a dict of both
Observation: TypeAlias = np.ndarray | dict[str, np.ndarray]

FEATURE_NAMES = ("Z", "theta_r", "curvature", "v", "omega")
Z_BOUND = 1.0  # [m]
CURVATURE_BOUND = 50.0  # [1/m]


def feature_space(robot: RobotConfig) -> spaces.Box:
    v_lim = robot.wheel_speed_max  # [m/s]
    w_lim = 2.0 * robot.wheel_speed_max / robot.track_width  # [rad/s]
    high = np.array([Z_BOUND, math.pi, CURVATURE_BOUND, v_lim, w_lim], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


class ObservationType:
    name = ""

    def __init__(self, camera: CameraConfig, robot: RobotConfig) -> None:
        self.camera = camera
        self.features_space = feature_space(robot)

    @property
    def needs_image(self) -> bool:
        return True

    @property
    def gray(self) -> bool:
        return False

    def space(self) -> spaces.Space:
        raise NotImplementedError

    def observe(self, image: np.ndarray | None, features: np.ndarray) -> Observation:
        raise NotImplementedError

    def _features(self, features: np.ndarray) -> np.ndarray:
        low, high = self.features_space.low, self.features_space.high
        return np.clip(np.asarray(features, dtype=np.float32), low, high)


class RGBObservation(ObservationType):
    name = "rgb"

    def space(self) -> spaces.Box:
        return spaces.Box(0, 255, (self.camera.height, self.camera.width, 3), np.uint8)

    def observe(self, image, features):
        return image


class GrayObservation(ObservationType):
    name = "gray"

    @property
    def gray(self) -> bool:
        return True

    def space(self) -> spaces.Box:
        return spaces.Box(0, 255, (self.camera.height, self.camera.width, 1), np.uint8)

    def observe(self, image, features):
        return image.reshape(self.camera.height, self.camera.width, 1)


class FeaturesObservation(ObservationType):
    name = "features"

    @property
    def needs_image(self) -> bool:
        return False

    def space(self) -> spaces.Box:
        return self.features_space

    def observe(self, image, features):
        return self._features(features)


class DictObservation(ObservationType):
    name = "dict"

    def space(self) -> spaces.Dict:
        image = spaces.Box(0, 255, (self.camera.height, self.camera.width, 3), np.uint8)
        return spaces.Dict({"image": image, "features": self.features_space})

    def observe(self, image, features):
        return {"image": image, "features": self._features(features)}


OBSERVATION_TYPES: dict[str, type[ObservationType]] = {
    cls.name: cls for cls in (RGBObservation, GrayObservation, FeaturesObservation, DictObservation)
}


def make_observation_type(name: str, camera: CameraConfig, robot: RobotConfig) -> ObservationType:
    if name not in OBSERVATION_TYPES:
        raise ValueError(f"unknown obs_type {name!r}; allowed: {', '.join(OBSERVATION_TYPES)}")
    return OBSERVATION_TYPES[name](camera, robot)
