"""vpf_gym: a benchmark for visual path following with a differential-drive robot.

``import vpf_gym`` registers ``VisualPathFollow-v1`` (the simulator; ``-v0`` is release
0.2.0's, whose images were warped from a floor raster: ``renderer="raster"``) and
``vpf_gym/RealRobot-v0`` (the real robot, :class:`vpf_gym.real.RealRobotEnv`; a dry run
without hardware: ``gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim")``) with
Gymnasium, lazily, by string entry point, so importing the package stays cheap.
``gym.make_vec("VisualPathFollow-v1", num_envs=N, **kwargs)`` returns the native vector
env :class:`vpf_gym.envs.vector.VisualPathFollowVectorEnv` (its ``vector_entry_point``;
``vectorization_mode="sync"`` or ``"async"`` still gives Gymnasium's wrappers of N
single envs).
"""

from gymnasium.envs.registration import register, registry

from vpf_gym.config import (
    CameraConfig,
    RandomizationConfig,
    RewardConfig,
    RobotConfig,
    TaskConfig,
    WebcamConfig,
)

__version__ = "0.3.0"  # CHANGELOG.md; the env ids follow their own versions

MAX_EPISODE_STEPS = 2000  # 400 s at Ts = 0.2 s; the paper path at 0.05 m/s needs ~550
ENV_ID = "VisualPathFollow-v1"  # the simulator's current version

# Each version keeps its release's results (tests/test_env_version.py); v0's images
# were warped from a floor raster, v1's are drawn from the tape's geometry.
for _version, _kwargs in ((1, {}), (0, {"renderer": "raster"})):
    if f"VisualPathFollow-v{_version}" not in registry:
        register(
            id=f"VisualPathFollow-v{_version}",
            entry_point="vpf_gym.envs.visual_path_follow:VisualPathFollowEnv",
            vector_entry_point="vpf_gym.envs.vector:VisualPathFollowVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=_kwargs,
        )

# RealRobotEnv.spec names the same id and entry point; a robot is not reproducible
REAL_ROBOT_ID = "vpf_gym/RealRobot-v0"
if REAL_ROBOT_ID not in registry:
    register(
        id=REAL_ROBOT_ID,
        entry_point="vpf_gym.real.robot_env:RealRobotEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
        nondeterministic=True,
    )

__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "REAL_ROBOT_ID",
    "CameraConfig",
    "RandomizationConfig",
    "RewardConfig",
    "RobotConfig",
    "TaskConfig",
    "WebcamConfig",
]
