"""Reset routines of :class:`~vpf_gym.real.robot_env.RealRobotEnv`: how a robot gets
back to the start of the path before an episode.

A routine is a callable ``routine(env)``, run by ``reset()`` after the robot stopped;
``reset()`` then waits for a frame in which the path is visible.

* :func:`operator_reset` (the default on hardware): the operator places the robot and
  presses Enter;
* :class:`SimReset` (the default of a ``link="sim", source="sim"`` dry run): the
  simulated robot is put at a pose on the path;
* :func:`replay_reset` (the default when the camera replays a recording): nothing to
  place, the recording starts where it started.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vpf_gym.envs.task import pose_on_path
from vpf_gym.vision.camera import Camera

# A routine gets the RealRobotEnv (its ``link`` and ``source``); typed loosely, since
# the env is built on this module, not the other way round.
RealRobotEnv = Any
ResetRoutine = Callable[[RealRobotEnv], None]


def operator_reset(prompt: Callable[[str], str] = input) -> ResetRoutine:
    """Ask the operator to place the robot, wait for Enter.

    Without an operator (stdin closed or not a terminal: ``EOFError``) this raises
    :class:`~vpf_gym.real.errors.ResetError` saying so, instead of the bare EOFError.
    """

    def routine(env: RealRobotEnv) -> None:
        try:
            prompt("vpf_gym: place the robot at the start of the path, then press Enter ")
        except EOFError:
            from vpf_gym.real.errors import ResetError

            raise ResetError(
                "the reset waits for the operator to press Enter, but stdin is closed "
                "(not a terminal); run it from a terminal, or give the env a reset_routine"
            ) from None

    return routine


def replay_reset(env: RealRobotEnv) -> None:
    """Reset routine of a replayed recording: nothing to place."""


class SimReset:
    """Put the simulated robot at a pose on the path (dry runs).

    ``drive`` is the :class:`~vpf_gym.real.sim_robot.SimDrive` of the ``SimLink``;
    ``pose`` is (x, y, theta) in the world frame; :meth:`on_path` computes the pose whose
    horizon line crosses ``path`` at arc length ``s`` with Z = ``offset`` [m] (eq 4).
    Waits for a frame taken after the move.
    """

    def __init__(self, drive: Any, pose: tuple[float, float, float]) -> None:
        self.drive = drive
        self.pose = pose

    @classmethod
    def on_path(
        cls, drive: Any, path: Any, camera: Camera, s: float = 0.05, offset: float = 0.0
    ) -> SimReset:
        return cls(drive, pose_on_path(path, s, camera.H, offset))

    def __call__(self, env: RealRobotEnv) -> None:
        env.link.stop()
        self.drive.set_pose(*self.pose)
        # frames already captured (or being rendered) may predate the move: skip two
        env.source.read(timeout=0.0)
        env.source.read(timeout=0.5)
