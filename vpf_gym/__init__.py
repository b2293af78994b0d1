"""vpf_gym: a benchmark for visual path following with a differential-drive robot.

``import vpf_gym`` registers ``VisualPathFollow-v0`` (the simulator) and
``vpf_gym/RealRobot-v0`` (the real robot, :class:`vpf_gym.real.RealRobotEnv`; a dry run
without hardware: ``gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim")``) with
Gymnasium, lazily, by string entry point, so importing the package stays cheap.
``gym.make_vec("VisualPathFollow-v0", num_envs=N, **kwargs)`` returns the native vector
env :class:`vpf_gym.envs.vector.VisualPathFollowVectorEnv` (its ``vector_entry_point``;
``vectorization_mode="sync"`` or ``"async"`` still gives Gymnasium's wrappers of N
single envs).
"""

from gymnasium.envs.registration import register, registry

from vpf_gym.config import CameraConfig, RandomizationConfig, RewardConfig, RobotConfig, TaskConfig

__version__ = "0.2.0"  # CHANGELOG.md; the env ids follow their own versions

MAX_EPISODE_STEPS = 2000  # 400 s at Ts = 0.2 s; the paper path at 0.05 m/s needs ~550

if "VisualPathFollow-v0" not in registry:
    register(
        id="VisualPathFollow-v0",
        entry_point="vpf_gym.envs.visual_path_follow:VisualPathFollowEnv",
        vector_entry_point="vpf_gym.envs.vector:VisualPathFollowVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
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
    "MAX_EPISODE_STEPS",
    "REAL_ROBOT_ID",
    "CameraConfig",
    "RandomizationConfig",
    "RewardConfig",
    "RobotConfig",
    "TaskConfig",
]
