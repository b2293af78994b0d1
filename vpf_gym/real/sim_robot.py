"""The simulator's pymunk robot as a thread-safe drive for the links, devices and cameras.

:class:`SimDrive` puts a lock around :class:`vpf_gym.envs.world.DiffDriveRobot` -- the
robot of ``VisualPathFollow-v1``, with its motors, PID inner loop, tyre friction and
1-count encoders -- and advances it on demand to a time, so that a device thread can
command the wheels while a camera thread reads the pose. :class:`SimLink` (``link="sim"``),
the simulated EV3 brick and bridge firmware, and the synthetic camera all drive it.

Conventions: world frame x, y [m], heading theta [rad] counter-clockwise from x. Wheel 1
is the right wheel and wheel 2 the left one (eqs 2-3, 42 of the paper).

What a device adds to the bare robot:

* **STOP brakes to rest.** Both references zero is a stop (the EV3's ``opOUTPUT_STOP``
  with brake, a lease that ran out, the bridge firmware's STOP or watchdog). The
  robot's wheel PID alone does not rest on a zero reference: its integrator still holds
  the effort of the run, and on 1-count encoders it dithers around zero speed for good
  (about 0.5 rad/s). The firmware clears its PID on a stop and brakes. The drive lets
  the PID brake each wheel to its first zero crossing (2-25 ticks from 1-15 rad/s),
  then settles the robot at rest where it stands (:meth:`DiffDriveRobot.reset` at the
  current pose, which also clears the integrators) and holds it there until the next
  non-zero reference.
* **Leases expire in the drive.** ``set_refs(w1, w2, until=t)`` is a lease: the drive
  itself zeroes the references at ``t`` (a STOP, as above) while it is advanced past
  it, whoever advances it -- the link, a device thread or the synthetic camera.
* **Encoders count on.** A robot put somewhere else (:meth:`SimDrive.set_pose`) or
  settled at rest keeps its tacho counts: the drive adds the angles measured before each
  such reset, so :attr:`DriveSnapshot.tacho1` / ``tacho2`` are the robot's
  :attr:`~vpf_gym.envs.world.DiffDriveRobot.measured_angles` since the drive was made
  (counts x resolution, what an encoder reports). Each reset starts the true angle at a
  count boundary, i.e. drops its fraction of a count (< 1 count per reset).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from vpf_gym.config import RobotConfig
from vpf_gym.envs.world import DiffDriveRobot


@dataclass(frozen=True)
class DriveSnapshot:
    """Everything a device or a camera needs at one instant."""

    t: float  # [s] simulation clock
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    w1: float  # [rad/s] right wheel speed (true)
    w2: float  # [rad/s] left wheel speed (true)
    tacho1: float  # [rad] right wheel angle as its encoder reports it (counts x resolution)
    tacho2: float  # [rad] left wheel angle, likewise
    ref1: float  # [rad/s] current reference of the right wheel
    ref2: float  # [rad/s]


class SimDrive:
    """A :class:`~vpf_gym.envs.world.DiffDriveRobot` behind a lock, advanced to a time.

    ``advance_to(t)`` runs whole inner-loop ticks (``1 / robot.control_rate`` [s]) up to
    ``t``, counted from ``t0``, so results do not depend on how often it is called. All
    methods take the lock. See the module docstring for the stop and the encoders.
    """

    def __init__(
        self,
        robot: RobotConfig | None = None,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        t0: float = 0.0,
    ) -> None:
        self.robot = robot or RobotConfig()
        self._sim = DiffDriveRobot(self.robot)
        self._sim.reset(*pose)
        self._lock = threading.Lock()
        self._t0 = t0
        self._ticks = 0  # inner-loop ticks run since t0
        self._tacho_offset = (0.0, 0.0)  # [rad] measured angles before the last reset
        self._braking: tuple[float, float] | None = None  # wheel speeds at the STOP
        self._stopped = [False, False]  # wheel reached zero since the STOP
        self._at_rest = True  # settled, held at rest until a non-zero reference
        self._lease_end = math.inf  # [s] the references are zeroed at this time

    # ------------------------------------------------------------ commands
    def set_refs(self, w1: float, w2: float, until: float = math.inf) -> None:
        """Wheel speed references [rad/s], clipped to ``wheel_speed_limit``, valid until
        ``until`` [s] on the drive's clock (a lease; default: for good).

        ``(0, 0)`` is a STOP: the wheels brake to rest and stay there.
        """
        with self._lock:
            self._lease_end = until
            self._set_refs(float(w1), float(w2))

    def _set_refs(self, w1: float, w2: float) -> None:
        self._sim.set_wheel_refs(w1, w2)
        if self._sim.wheel_refs != (0.0, 0.0):
            self._braking, self._at_rest = None, False
        elif self._braking is None and not self._at_rest:
            self._braking = self._sim.wheel_speeds
            self._stopped = [False, False]
            self._check_stopped()

    def set_pose(self, x: float, y: float, theta: float) -> None:
        """Teleport (the operator lifts the robot and puts it down at rest).

        The references stay as they were; the encoders count on.
        """
        with self._lock:
            refs = self._sim.wheel_refs
            self._reset_at(float(x), float(y), float(theta))
            self._sim.set_wheel_refs(*refs)
            self._at_rest = refs == (0.0, 0.0)
            self._braking = None

    # ------------------------------------------------------------ simulation
    def advance_to(self, t: float) -> None:
        """Run the inner-loop ticks up to time ``t`` [s]; times in the past are ignored."""
        with self._lock:
            sim = self._sim
            # tolerate float error in t: a tick due at t runs at t
            due = math.floor((t - self._t0) / sim.tick + 1e-6)
            while self._ticks < due:
                if self._t0 + self._ticks * sim.tick >= self._lease_end:
                    self._lease_end = math.inf  # the lease ran out: a STOP
                    self._set_refs(0.0, 0.0)
                if self._at_rest:  # held by the brake: nothing moves
                    self._ticks = due
                    break
                sim.advance_ticks(1)
                self._ticks += 1
                if self._braking is not None:
                    self._check_stopped()

    def _check_stopped(self) -> None:
        """After a tick of braking: settle once both wheels have reached zero."""
        assert self._braking is not None
        for i, (w, w_stop) in enumerate(zip(self._sim.wheel_speeds, self._braking, strict=True)):
            if w * w_stop <= 0.0 or abs(w) < 1e-3:  # crossed (or reached) zero speed
                self._stopped[i] = True
        if all(self._stopped):
            self._reset_at(*self._sim.pose)
            self._braking, self._at_rest = None, True

    def _reset_at(self, x: float, y: float, theta: float) -> None:
        """Put the robot at rest at a pose; the encoders keep their counts."""
        (a1, a2), (o1, o2) = self._sim.measured_angles, self._tacho_offset
        self._tacho_offset = (o1 + a1, o2 + a2)
        self._sim.reset(x, y, theta)

    def snapshot(self) -> DriveSnapshot:
        with self._lock:
            sim = self._sim
            x, y, theta = sim.pose
            (w1, w2), (r1, r2) = sim.wheel_speeds, sim.wheel_refs
            (a1, a2), (o1, o2) = sim.measured_angles, self._tacho_offset
            t = self._t0 + self._ticks * sim.tick
            return DriveSnapshot(t, x, y, theta, w1, w2, o1 + a1, o2 + a2, r1, r2)
