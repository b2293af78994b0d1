"""A small, thread-safe simulated robot for the links and the device simulators.

Until the lead's pymunk robot (``vpf_gym.envs.world``) can be driven from a device
thread, the dry runs use this model: a kinematic unicycle whose wheels are first-order
voltage-driven DC motors with a PI speed loop at ``RobotConfig.control_rate``.

Conventions: world frame x, y [m], heading psi [rad] counter-clockwise from x. Wheel 1
is the right wheel and wheel 2 the left one (eqs 2-3, 42 of the paper)::

    v = r (w1 + w2) / 2,   omega = r (w1 - w2) / l

Motor model (per wheel, duty d in [-1, 1]): ``dw/dt = (d * w_no_load - w) / tau``. A
zero duty shorts the windings, i.e. brakes with the same time constant tau; this is
how both the EV3's ``brake`` and the bridge firmware stop the wheels.

:class:`PymunkDrive` offers the same interface over the simulated env's pymunk robot
(``vpf_gym.envs.world``) for dry runs with the full physics.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from vpf_gym.config import RobotConfig


@dataclass(frozen=True)
class DriveSnapshot:
    """Everything a device or a camera needs at one instant."""

    t: float  # [s] simulation clock
    x: float  # [m]
    y: float  # [m]
    psi: float  # [rad]
    w1: float  # [rad/s] right wheel speed
    w2: float  # [rad/s] left wheel speed
    tacho1: float  # [rad] right wheel angle
    tacho2: float  # [rad] left wheel angle
    ref1: float  # [rad/s] current reference of the right wheel
    ref2: float  # [rad/s]


class SimDrive:
    """Unicycle + two PI-regulated first-order motors, advanced on demand to a time.

    All methods take the internal lock, so a device thread can command the wheels while
    the camera thread reads the pose. ``advance_to(t)`` integrates in fixed steps of
    ``1 / control_rate`` [s] (the last partial step is carried over), so results do not
    depend on how often it is called.
    """

    def __init__(
        self,
        robot: RobotConfig | None = None,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        t0: float = 0.0,
    ) -> None:
        self.robot = robot or RobotConfig()
        self._lock = threading.Lock()
        self._t = t0
        self._x, self._y, self._psi = pose
        self._w = [0.0, 0.0]
        self._theta = [0.0, 0.0]
        self._ref = [0.0, 0.0]
        self._integral = [0.0, 0.0]
        self._dt = 1.0 / self.robot.control_rate

    # ------------------------------------------------------------ commands
    def set_refs(self, w1: float, w2: float) -> None:
        """Wheel speed references [rad/s], clipped to ``wheel_speed_limit``."""
        lim = self.robot.wheel_speed_limit
        with self._lock:
            self._ref = [max(-lim, min(lim, float(w1))), max(-lim, min(lim, float(w2)))]
            if w1 == 0.0 and w2 == 0.0:
                self._integral = [0.0, 0.0]  # a stop resets the PI, as the firmware does

    def set_pose(self, x: float, y: float, psi: float) -> None:
        """Teleport (the operator lifts the robot and puts it down at rest)."""
        with self._lock:
            self._x, self._y, self._psi = float(x), float(y), float(psi)
            self._w = [0.0, 0.0]
            self._integral = [0.0, 0.0]

    # ------------------------------------------------------------ simulation
    def advance_to(self, t: float) -> None:
        """Integrate up to time ``t`` [s]; times in the past are ignored."""
        with self._lock:
            while self._t + self._dt <= t + 1e-9:  # tolerate float drift of the sum
                self._step(self._dt)
                self._t += self._dt

    def _step(self, dt: float) -> None:
        cfg = self.robot
        tau, w_nl = cfg.motor_time_constant, cfg.motor_no_load_speed
        for i in range(2):
            ref = self._ref[i]
            if ref == 0.0:
                duty = 0.0  # stopped: windings shorted (brake), PI idle
            else:
                err = ref - self._w[i]
                trial = self._integral[i] + err * dt
                duty = cfg.pid_kp * err + cfg.pid_ki * trial
                if -1.0 <= duty <= 1.0:
                    self._integral[i] = trial  # conditional integration anti-windup
                duty = max(-1.0, min(1.0, duty))
            a = math.exp(-dt / tau)
            w_new = duty * w_nl + (self._w[i] - duty * w_nl) * a
            self._theta[i] += 0.5 * (self._w[i] + w_new) * dt
            self._w[i] = w_new
        v, omega = self._body(self._w[0], self._w[1])
        # exact integration along the arc for constant v, omega over the step
        if abs(omega) < 1e-9:
            self._x += v * dt * math.cos(self._psi)
            self._y += v * dt * math.sin(self._psi)
        else:
            psi1 = self._psi + omega * dt
            self._x += v / omega * (math.sin(psi1) - math.sin(self._psi))
            self._y -= v / omega * (math.cos(psi1) - math.cos(self._psi))
            self._psi = psi1

    def _body(self, w1: float, w2: float) -> tuple[float, float]:
        r, track = self.robot.wheel_radius, self.robot.track_width
        return r * (w1 + w2) / 2.0, r * (w1 - w2) / track

    def body_speeds(self, snap: DriveSnapshot) -> tuple[float, float]:
        """(v [m/s], omega [rad/s]) of a snapshot's wheel speeds."""
        return self._body(snap.w1, snap.w2)

    def snapshot(self) -> DriveSnapshot:
        with self._lock:
            return DriveSnapshot(
                self._t,
                self._x,
                self._y,
                self._psi,
                self._w[0],
                self._w[1],
                self._theta[0],
                self._theta[1],
                self._ref[0],
                self._ref[1],
            )


class PymunkDrive:
    """The simulated env's pymunk robot (``vpf_gym.envs.world.DiffDriveRobot``) behind the
    :class:`SimDrive` interface, so links, device simulators and the synthetic camera can
    use the same physics as ``VisualPathFollow-v0`` (tyre friction, motor torque limits).

    Wheel angles are integrated here (trapezoidal rule per inner-loop tick) because the
    pymunk robot keeps wheel speeds only.
    """

    def __init__(
        self,
        robot: RobotConfig | None = None,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        t0: float = 0.0,
    ) -> None:
        from vpf_gym.envs.world import DiffDriveRobot

        self.robot = robot or RobotConfig()
        self._sim = DiffDriveRobot(self.robot)
        self._sim.reset(*pose)
        self._lock = threading.Lock()
        self._t = t0
        self._theta = [0.0, 0.0]

    def set_refs(self, w1: float, w2: float) -> None:
        with self._lock:
            self._sim.set_wheel_refs(float(w1), float(w2))

    def set_pose(self, x: float, y: float, psi: float) -> None:
        with self._lock:
            refs = self._sim.wheel_refs
            self._sim.reset(float(x), float(y), float(psi))
            self._sim.set_wheel_refs(*refs)

    def advance_to(self, t: float) -> None:
        with self._lock:
            tick = self._sim.tick
            while self._t + tick <= t + 1e-9:
                before = self._sim.wheel_speeds
                self._sim.advance_ticks(1)
                after = self._sim.wheel_speeds
                for i in range(2):
                    self._theta[i] += 0.5 * (before[i] + after[i]) * tick
                self._t += tick

    def body_speeds(self, snap: DriveSnapshot) -> tuple[float, float]:
        r, track = self.robot.wheel_radius, self.robot.track_width
        return r * (snap.w1 + snap.w2) / 2.0, r * (snap.w1 - snap.w2) / track

    def snapshot(self) -> DriveSnapshot:
        with self._lock:
            x, y, psi = self._sim.pose
            (w1, w2), (r1, r2) = self._sim.wheel_speeds, self._sim.wheel_refs
            return DriveSnapshot(self._t, x, y, psi, w1, w2, self._theta[0], self._theta[1], r1, r2)


Drive = SimDrive | PymunkDrive  # what links, device simulators and cameras accept
