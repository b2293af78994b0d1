"""The link interface over the simulator's pymunk robot, in-process (``link="sim"``)."""

from __future__ import annotations

import time
from collections.abc import Callable

from vpf_gym.config import RobotConfig
from vpf_gym.real.links.base import Link, WheelState
from vpf_gym.real.sim_robot import SimDrive


class SimLink(Link):
    """The link interface over an in-process :class:`~vpf_gym.real.sim_robot.SimDrive`,
    the simulator's pymunk robot.

    The drive is advanced to the wall clock (``time.monotonic``) on every call, so it
    behaves like a robot running in real time; a STOP (or an expired lease) brakes its
    wheels to rest. Share ``drive`` with a synthetic camera
    (:class:`~vpf_gym.real.camera_source.SyntheticSource`) for full dry runs.
    ``lease`` [s] emulates the device watchdog: each command is a lease of the drive
    itself (``SimDrive.set_refs(until=...)``), so it expires whoever advances the drive
    (the synthetic camera does, between commands). ``RealRobotEnv`` sets it to
    ``dt + 0.1`` as for the serial links.
    """

    def __init__(
        self,
        drive: SimDrive | None = None,
        robot: RobotConfig | None = None,
        lease: float = 0.25,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.clock = clock
        self.drive = drive or SimDrive(robot, t0=clock())
        if not 0.02 <= lease <= 10.0:
            raise ValueError(f"lease must be in [0.02, 10] s, got {lease}")
        self.lease = lease

    @property
    def connected(self) -> bool:
        return not self._closed

    def _advance(self) -> float:
        now = self.clock()
        self.drive.advance_to(now)  # an expired lease zeroes the refs in the drive
        return now

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        w1, w2 = self._check_speeds(w1, w2)
        with self._lock:
            t_sent = self.clock()
            now = self._advance()
            self.drive.set_refs(w1, w2, until=now + self.lease)
            self.stats.requests += 1
            self.stats.replies += 1
            self.stats.last_rtt = self.clock() - t_sent
            self.rtt.add(self.stats.last_rtt)
            return self._read(now)

    def _read(self, now: float) -> WheelState:
        s = self.drive.snapshot()
        self._latest = WheelState(
            s.t, s.tacho1, s.tacho2, s.w1, s.w2, self.stats.last_rtt, received=now
        )
        return self._latest

    def read_state(self) -> WheelState | None:
        return self.latest_state()

    def latest_state(self) -> WheelState | None:
        with self._lock:
            if self._closed:
                return self._latest
            return self._read(self._advance())

    def stop(self) -> bool:
        with self._lock:
            self._advance()
            self.drive.set_refs(0.0, 0.0)
            self.stats.requests += 1
            self.stats.stop_acks += 1  # in-process: applied before returning
            return True
