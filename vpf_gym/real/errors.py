"""The errors :class:`~vpf_gym.real.robot_env.RealRobotEnv` raises at run time."""


class RealRobotError(RuntimeError):
    """Base of the errors RealRobotEnv raises at run time."""


class ResetError(RealRobotError):
    """The reset routine finished but the camera does not see the path (or no frames)."""
