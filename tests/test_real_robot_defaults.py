"""``RealRobotEnv(link="sim")`` without ``camera`` is the dry run, as ``--link sim`` is."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401
from vpf_gym.real.camera_source import SyntheticSource


def test_the_simulated_link_defaults_to_the_simulated_camera():
    with gym.make("vpf_gym/RealRobot-v0", link="sim") as env:
        assert isinstance(env.unwrapped.source, SyntheticSource)
        obs, info = env.reset()
        assert obs.dtype == np.uint8 and info["path_visible"]
    with gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim") as explicit:
        first, _ = explicit.reset()
    np.testing.assert_array_equal(obs, first)  # the same dry run as source="sim"
