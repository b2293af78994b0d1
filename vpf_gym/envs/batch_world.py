"""N differential-drive robots in one pymunk space, their inner-loop tick in NumPy.

:class:`RobotBatch` is the vector env's robot: the model of
:class:`vpf_gym.envs.world.DiffDriveRobot` (read its module docstring for the physics)
for N robots at once. The robots are N bodies in one ``pymunk.Space`` without shapes,
so they never collide; each tick reads their angles and velocities and writes their
forces and torques in bulk with ``pymunk.batch`` (one call each, not 4 N attribute
accesses), and runs the PID, motor, tyre and encoder equations as array operations.

One model, two speeds of code: both ticks take their constants from
:func:`vpf_gym.envs.world.tick_constants`, and :meth:`RobotBatch.tick` repeats the
operations of ``DiffDriveRobot._step_tick`` in the same order (each line below is the
scalar line with arrays), so robot i here and a ``DiffDriveRobot`` given the same
references follow the same trajectory bit for bit (``tests/test_vector_env.py``).
Arrays of wheel quantities have shape (2, N): row 0 the right wheel (wheel 1), row 1
the left one.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pb

from vpf_gym.config import RobotConfig
from vpf_gym.envs.world import tick_constants

_READ = pb.BodyFields.ANGLE | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_POSE = pb.BodyFields.ANGLE | pb.BodyFields.POSITION
_WRITE = pb.BodyFields.FORCE | pb.BodyFields.TORQUE


class RobotBatch:
    """``num`` robots of ``config`` (one model, see the module docstring).

    State, per robot, after each tick: ``wheel_speeds`` [rad/s] (2, N), true;
    ``wheel_angles`` [rad] (2, N) since the robot's last :meth:`reset`; ``tacho_counts``
    [counts] (2, N) int64; ``measured_wheel_speeds`` [rad/s] (2, N), the encoder
    estimate the PID acts on; ``wheel_refs`` [rad/s] (2, N); ``pwm`` [-] (2, N).
    """

    def __init__(self, num: int, config: RobotConfig | None = None) -> None:
        if num < 1:
            raise ValueError(f"RobotBatch needs num >= 1 robots, got {num}")
        self.config = cfg = config or RobotConfig()
        self.num = num
        self.constants = tick_constants(cfg)
        self.tick_length = self.constants.dt  # [s]
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.bodies = [pymunk.Body(cfg.mass, cfg.inertia) for _ in range(num)]
        self.space.add(*self.bodies)
        # pymunk.batch reads and writes in the space's native body order: find it once.
        ids = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, ids)
        native = np.frombuffer(ids.int_buf(), dtype=np.uintp)
        position = {body.id: i for i, body in enumerate(self.bodies)}
        order = np.array([position[int(b)] for b in native])
        self._order = None if np.array_equal(order, np.arange(num)) else order
        self._inverse = None if self._order is None else np.argsort(order)
        self._read = pb.Buffer()
        self._forces = np.zeros((num, 3))  # [N, N, N m] (fx, fy, torque), native order
        self._write = pb.Buffer()
        self._write.set_float_buf(self._forces)
        shape = (2, num)
        self.wheel_speeds: np.ndarray = np.zeros(shape)
        self.measured_wheel_speeds: np.ndarray = np.zeros(shape)
        self.wheel_angles: np.ndarray = np.zeros(shape)
        self.tacho_counts: np.ndarray = np.zeros(shape, dtype=np.int64)
        self.wheel_refs = np.zeros(shape)
        self.pwm: np.ndarray = np.zeros(shape)
        self._integral: np.ndarray = np.zeros(shape)
        self._prev_error: np.ndarray = np.zeros(shape)
        k = self.constants.window
        self._count_history = np.zeros((k, 2, num), dtype=np.int64)  # ring buffers
        self._count_index = np.zeros(num, dtype=np.int64)  # slot of each oldest count
        self._columns = np.arange(num)

    def reset(self, i: int, x: float, y: float, theta: float) -> None:
        """Place robot ``i`` at rest at (x, y) [m] heading ``theta`` [rad], as
        :meth:`DiffDriveRobot.reset` does (wheel angles, counts and history zeroed)."""
        body = self.bodies[i]
        body.position = (x, y)
        body.angle = theta
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        for array in (
            self.wheel_speeds,
            self.measured_wheel_speeds,
            self.wheel_angles,
            self.tacho_counts,
            self.wheel_refs,
            self.pwm,
            self._integral,
            self._prev_error,
        ):
            array[:, i] = 0
        self._count_history[:, :, i] = 0
        self._count_index[i] = 0

    def set_wheel_refs(self, refs: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Set the wheel speed references [rad/s] (2, N), clipped to ``wheel_speed_limit``;
        with ``mask`` (N,) bool only the robots where it is True."""
        lim = self.config.wheel_speed_limit
        clipped = np.clip(refs, -lim, lim)
        if mask is None:
            self.wheel_refs[:] = clipped
        else:
            self.wheel_refs[:, mask] = clipped[:, mask]

    def advance_ticks(self, ticks: int) -> None:
        """Simulate ``ticks`` inner-loop periods of all robots."""
        for _ in range(ticks):
            self.tick()

    def ticks_in(self, duration: float) -> int:
        """Number of inner-loop ticks nearest to ``duration`` [s]."""
        return round(duration / self.tick_length)

    def tick(self) -> None:
        """One inner-loop tick of every robot: ``DiffDriveRobot._step_tick`` on arrays."""
        k = self.constants
        dt, r, jw = k.dt, k.r, k.jw
        self._read.clear()
        pb.get_space_bodies(self.space, _READ, self._read)
        rec = np.frombuffer(self._read.float_buf(), dtype=np.float64).reshape(self.num, 4)
        if self._inverse is not None:
            rec = rec[self._inverse]
        body_angle, vx, vy, om = rec[:, 0], rec[:, 1], rec[:, 2], rec[:, 3]
        w = self.wheel_speeds
        # Step 5's true angles, integrated from the start-of-tick wheel speeds.
        a = self.wheel_angles + w * dt
        # Step 1: PID on the measured speed, conditional integration.
        e = self.wheel_refs - self.measured_wheel_speeds
        integral = self._integral
        u = k.kp * e + k.ki * (integral + e * dt) + k.kd * (e - self._prev_error) / dt
        integral = np.where((u > -1.0) & (u < 1.0), integral + e * dt, integral)
        u = np.clip(u, -1.0, 1.0)
        # Step 2: DC motors.
        w = w + dt * k.stall * (u - w / k.w_nl) / jw
        # Step 3: tyre forces along the mid-tick heading.
        angle = body_angle + 0.5 * om * dt
        c, s = np.cos(angle), np.sin(angle)
        om_half = om * k.half
        v_long = vx * c + vy * s
        v_lat = vy * c - vx * s
        slip = np.empty_like(w)
        slip[0] = r * w[0] - (v_long + om_half)
        slip[1] = r * w[1] - (v_long - om_half)
        f = np.clip((k.k_diag * slip - k.k_off * slip[::-1]) / k.det, -k.f_max, k.f_max)
        f_lat = np.clip(-k.mass * v_lat / dt, -k.f_lat_max, k.f_lat_max)
        w = w - dt * r * f / jw
        self.wheel_speeds = w
        # Step 5: encoders.
        self.wheel_angles = a
        if k.res > 0.0:
            n = np.floor(a / k.res).astype(np.int64)
            if k.window == 1:
                old = self.tacho_counts
            else:
                idx, cols = self._count_index, self._columns
                old = self._count_history[idx, :, cols].T
                self._count_history[idx, :, cols] = n.T
                idx += 1
                idx[idx >= k.window] = 0
            self.tacho_counts = n
            self.measured_wheel_speeds = (n - old) * k.quantum
        else:
            self.measured_wheel_speeds = w
        self.pwm = u
        self._integral, self._prev_error = integral, e
        f_long = f[0] + f[1]
        out = self._forces
        order = self._order
        fx = f_long * c - f_lat * s
        fy = f_long * s + f_lat * c
        torque = k.half * (f[0] - f[1])
        if order is None:
            out[:, 0], out[:, 1], out[:, 2] = fx, fy, torque
        else:
            out[:, 0], out[:, 1], out[:, 2] = fx[order], fy[order], torque[order]
        pb.set_space_bodies(self.space, _WRITE, self._write)
        self.space.step(dt)

    # ------------------------------------------------------------------ state
    def poses(self) -> np.ndarray:
        """(N, 3) array of (x [m], y [m], theta [rad]) of each robot's P in {W}."""
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, _POSE, buf)
        rec = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(self.num, 3)
        if self._inverse is not None:
            rec = rec[self._inverse]
        return rec[:, [1, 2, 0]].copy()  # layout: angle, x, y

    @property
    def measured_angles(self) -> np.ndarray:
        """(2, N) wheel angles [rad] as the encoders report them (counts x resolution);
        the true angles with ideal encoders."""
        res = self.config.encoder_resolution
        if res > 0:
            return self.tacho_counts * res
        return self.wheel_angles.copy()
