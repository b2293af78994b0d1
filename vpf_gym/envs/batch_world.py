"""N differential-drive robots in one pymunk space, their inner-loop tick compiled.

:class:`RobotBatch` is the vector env's robot: the model of
:class:`vpf_gym.envs.world.DiffDriveRobot` (read its module docstring for the physics)
for N robots at once. The robots are N bodies in one ``pymunk.Space`` without shapes,
so they never collide; each tick reads their angles and velocities and writes their
forces and torques in bulk with ``pymunk.batch`` (one call each, not 4 N attribute
accesses), and runs the PID, motor, tyre and encoder equations of every robot in one
compiled loop (:func:`_tick_wheels`) on arrays of state.

One model, two speeds of code: both ticks take their constants from
:func:`vpf_gym.envs.world.tick_constants`, and :func:`_tick_wheels` repeats the
expressions of ``DiffDriveRobot._step_tick`` operand for operand, so robot i here and a
``DiffDriveRobot`` given the same references follow the same trajectory bit for bit
(``tests/test_vector_env.py``). Arrays of wheel quantities have shape (2, N): row 0 the
right wheel (wheel 1), row 1 the left one. Each robot rolls on its own true wheel radii
(:meth:`RobotBatch.set_wheel_radii`), its tyre-solve constants per row from
:func:`vpf_gym.envs.world.tyre_solve`.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pymunk
import pymunk.batch as pb
from pymunk._chipmunk import ffi, lib

from vpf_gym.compiled import compiled_ieee
from vpf_gym.config import RobotConfig
from vpf_gym.envs.world import DiffDriveRobot, TickConstants, tick_constants, tyre_solve

_READ = pb.BodyFields.ANGLE | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_POSE = pb.BodyFields.ANGLE | pb.BodyFields.POSITION
_WRITE = pb.BodyFields.FORCE | pb.BodyFields.TORQUE
# pymunk.batch's get/set_space_bodies without their per-call Python (a new C struct,
# enum lookups): the same C iterators, called with structs built once per batch.
_each_body = lib.cpSpaceEachBody
_set_position, _set_angle = lib.cpBodySetPosition, lib.cpBodySetAngle
_set_velocity, _set_angular_velocity = lib.cpBodySetVelocity, lib.cpBodySetAngularVelocity
_GET_FN = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
_SET_FN = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")


def _address(cdata: object) -> int:
    """The address of a cffi pointer (a C struct, a function) as an int."""
    return int(ffi.cast("uintptr_t", cdata))


# The same two C functions for the compiled tick loop (numba calls ctypes functions):
# their pointer parameters as size_t, an address (the width and the calling convention
# of a pointer on every platform pymunk ships wheels for).
_C_EACH_BODY = ctypes.CFUNCTYPE(None, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t)(
    _address(ffi.addressof(lib, "cpSpaceEachBody"))
)
_C_SPACE_STEP = ctypes.CFUNCTYPE(None, ctypes.c_size_t, ctypes.c_double)(
    _address(ffi.addressof(lib, "cpSpaceStep"))
)


def _batched_data(fields: pb.BodyFields, buffer: pb.Buffer) -> object:
    data = ffi.new("pmBatchedData *")
    data.fields = fields.value
    data.floatArray = buffer._float_arr
    data.intArray = buffer._int_arr
    return data


@compiled_ieee
def _tick_wheels(
    k: TickConstants,
    slots: np.ndarray,
    rec: np.ndarray,
    refs: np.ndarray,
    radii: np.ndarray,
    dt_r: np.ndarray,
    k_other: np.ndarray,
    det: np.ndarray,
    w: np.ndarray,
    angles: np.ndarray,
    measured: np.ndarray,
    counts: np.ndarray,
    history: np.ndarray,
    index: np.ndarray,
    pwm: np.ndarray,
    integral: np.ndarray,
    prev_error: np.ndarray,
    forces: np.ndarray,
) -> None:
    """``DiffDriveRobot._step_tick`` of every robot i, in place, up to pymunk's step.

    ``k`` the tick constants; ``slots`` (N,) int: robot i's row in the space's native
    body order, of ``rec`` (N, 4) (angle [rad], vx, vy [m/s], omega [rad/s]) and of
    ``forces`` (N, 3) (fx, fy [N], torque [N m]), written; ``refs`` (2, N) [rad/s];
    the per-wheel tyre solve ``radii`` [m], ``dt_r`` [s m], ``k_other`` [s/kg] (row 0:
    k2, row 1: k1), ``det`` (N,) [(s/kg)^2]; the state (2, N) ``w`` [rad/s],
    ``angles`` [rad], ``measured`` [rad/s], ``counts`` int, the count ring buffers
    ``history`` (window, 2, N) and ``index`` (N,) (each oldest slot), ``pwm`` [-],
    ``integral`` [rad], ``prev_error`` [rad/s], updated. Each expression is the scalar
    tick's with its operands in the same order (IEEE arithmetic, no contraction), so
    the results are the same to the bit.
    """
    dt, jw, fmax, flmax = k.tick, k.jw, k.f_max, k.f_lat_max
    for i in range(slots.shape[0]):
        slot = slots[i]
        for j in range(2):  # PID on the measured speed, then the DC motor
            wj = w[j, i]
            angles[j, i] += wj * dt  # with the start-of-tick speed
            e = refs[j, i] - measured[j, i]
            acc = integral[j, i] + e * dt
            u = k.kp * e + k.ki * acc + k.kd * (e - prev_error[j, i]) / dt
            if -1.0 < u < 1.0:  # conditional integration (anti-windup)
                integral[j, i] = acc
            u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
            w[j, i] = wj + dt * k.stall * (u - wj / k.w_nl) / jw
            pwm[j, i], prev_error[j, i] = u, e
        # Tyre forces along the mid-tick heading.
        om = rec[slot, 3]
        angle = rec[slot, 0] + 0.5 * om * dt
        c, s = math.cos(angle), math.sin(angle)
        vx, vy = rec[slot, 1], rec[slot, 2]
        om_half = om * k.half
        v_long = vx * c + vy * s
        v_lat = vy * c - vx * s
        slip_r = radii[0, i] * w[0, i] - (v_long + om_half)
        slip_l = radii[1, i] * w[1, i] - (v_long - om_half)
        f1 = (k_other[0, i] * slip_r - k.k_off * slip_l) / det[i]
        f1 = -fmax if f1 < -fmax else (fmax if f1 > fmax else f1)
        f2 = (k_other[1, i] * slip_l - k.k_off * slip_r) / det[i]
        f2 = -fmax if f2 < -fmax else (fmax if f2 > fmax else f2)
        f_lat = -k.mass * v_lat / dt
        f_lat = -flmax if f_lat < -flmax else (flmax if f_lat > flmax else f_lat)
        w[0, i] -= dt_r[0, i] * f1 / jw
        w[1, i] -= dt_r[1, i] * f2 / jw
        # Encoders: integer tacho counts, the count-difference speed over the window.
        if k.res > 0.0:
            oldest = index[i]
            for j in range(2):
                n = np.int64(np.floor(angles[j, i] / k.res))
                if k.window == 1:
                    old = counts[j, i]
                else:
                    old = history[oldest, j, i]
                    history[oldest, j, i] = n
                counts[j, i] = n
                measured[j, i] = (n - old) * k.quantum
            if k.window > 1:
                index[i] = oldest + 1 if oldest + 1 < k.window else 0
        else:
            measured[0, i], measured[1, i] = w[0, i], w[1, i]
        f_long = f1 + f2
        forces[slot, 0] = f_long * c - f_lat * s
        forces[slot, 1] = f_long * s + f_lat * c
        forces[slot, 2] = k.half * (f1 - f2)


@compiled_ieee
def _advance(ticks, c, state, each_body, space_step) -> None:
    """``ticks`` inner-loop ticks of every robot and of the pymunk space, in one call
    (:meth:`RobotBatch.advance_ticks`): per tick the bulk read, :func:`_tick_wheels`,
    the bulk write and the space step, the C calls of ``pymunk.batch`` and
    ``Space.step``. ``c`` the C side (space, the get and set iterators and their data, as
    addresses; the fill counts of the read and write buffers, int32 views); ``state``
    :func:`_tick_wheels`'s arguments."""
    space, get_fn, get_data, set_fn, set_data, read_num, write_num, write_full = c
    dt = state[0].tick
    for _ in range(ticks):
        read_num[0] = 0
        each_body(space, get_fn, get_data)
        _tick_wheels(*state)
        write_num[0] = 0
        each_body(space, set_fn, set_data)
        write_num[0] = write_full
        space_step(space, dt)


class RobotBatch:
    """``num`` robots of ``config`` (one model, see the module docstring).

    State, per robot, after each tick: ``wheel_speeds`` [rad/s] (2, N), true;
    ``wheel_angles`` [rad] (2, N) since the robot's last :meth:`reset`; ``tacho_counts``
    [counts] (2, N) int64; ``measured_wheel_speeds`` [rad/s] (2, N), the encoder
    estimate the PID acts on; ``wheel_refs`` [rad/s] (2, N); ``pwm`` [-] (2, N).
    ``wheel_radii`` [m] (2, N): each robot's true rolling radii (:meth:`set_wheel_radii`).
    """

    def __init__(self, num: int, config: RobotConfig | None = None) -> None:
        if num < 1:
            raise ValueError(f"RobotBatch needs num >= 1 robots, got {num}")
        self.config = cfg = config or RobotConfig()
        self.num = num
        self.constants = tick_constants(cfg)
        self.tick_length = self.constants.tick  # [s]
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.bodies = [pymunk.Body(cfg.mass, cfg.inertia) for _ in range(num)]
        self.space.add(*self.bodies)
        self.space.step(0.0)  # pymunk's checks of the new bodies; the ticks step in C
        self._bind()
        k = self.constants
        shape = (2, num)
        self.wheel_speeds: np.ndarray = np.zeros(shape)
        self.measured_wheel_speeds: np.ndarray = np.zeros(shape)
        self.wheel_angles: np.ndarray = np.zeros(shape)
        self.tacho_counts: np.ndarray = np.zeros(shape, dtype=np.int64)
        self.wheel_refs = np.zeros(shape)
        self.pwm: np.ndarray = np.zeros(shape)
        self._integral: np.ndarray = np.zeros(shape)
        self._prev_error: np.ndarray = np.zeros(shape)
        window = self.constants.window
        self._count_history = np.zeros((window, 2, num), dtype=np.int64)  # ring buffers
        self._count_index = np.zeros(num, dtype=np.int64)  # slot of each oldest count
        # Per-wheel tyre solve (DiffDriveRobot.set_wheel_radii), all nominal until set:
        # the true radii, dt r, K's diagonal of the other wheel (row 0: k2, row 1: k1,
        # so that f = (K_other slip - k_off slip_other) / det) and det per robot.
        self.wheel_radii: np.ndarray = np.full(shape, k.r)
        self._dt_r = k.tick * self.wheel_radii
        self._k_other = np.full(shape, k.k_diag)
        self._det = np.full(num, k.det)

    # The C-side views (pymunk.batch buffers, cffi structs, the space pointer) do not
    # pickle: they are rebuilt from the unpickled space, whose bodies are self.bodies.
    _UNBOUND: tuple[str, ...] = (
        *("_order", "_inverse", "_read", "_forces", "_write", "_get_data", "_set_data"),
        *("_read_arr", "_write_arr", "_space_ptr", "_rec", "_slots"),
        *("_pose", "_pose_data", "_pose_arr", "_pose_rec", "_c"),
    )

    def _bind(self) -> None:
        """Set up the bulk reads and writes of the bodies (at construction, after unpickling)."""
        num = self.num
        # pymunk.batch reads and writes in the space's native body order: find it once.
        ids = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, ids)
        native = np.frombuffer(ids.int_buf(), dtype=np.uintp)
        position = {body.id: i for i, body in enumerate(self.bodies)}
        order = np.array([position[int(b)] for b in native])
        self._order = None if np.array_equal(order, np.arange(num)) else order
        self._inverse = None if self._order is None else np.argsort(order)
        self._slots = np.argsort(order)  # robot i's row in the native order
        self._read = pb.Buffer()
        self._forces = np.zeros((num, 3))  # [N, N, N m] (fx, fy, torque), native order
        self._write = pb.Buffer()
        self._write.set_float_buf(self._forces)
        self._get_data = _batched_data(_READ, self._read)
        self._set_data = _batched_data(_WRITE, self._write)
        self._read_arr, self._write_arr = self._read._float_arr, self._write._float_arr
        self._space_ptr = self.space._space
        # The read buffer is filled once to its size and then rewritten in place (it
        # never grows), so one NumPy view of it serves every tick.
        pb.get_space_bodies(self.space, _READ, self._read)
        self._rec = np.frombuffer(self._read.float_buf(), dtype=np.float64).reshape(num, 4)
        self._pose = pb.Buffer()  # the poses' reads, bound the same way
        self._pose_data = _batched_data(_POSE, self._pose)
        self._pose_arr = self._pose._float_arr
        pb.get_space_bodies(self.space, _POSE, self._pose)
        self._pose_rec = np.frombuffer(self._pose.float_buf(), dtype=np.float64).reshape(num, 3)
        # The compiled tick loop's C side: addresses, and the buffers' fill counts (the
        # int num at the start of each pmFloatArray) as int32 views it writes.
        count = ffi.sizeof("int")
        read_num = np.frombuffer(ffi.buffer(self._read_arr, count), dtype=np.int32)
        write_num = np.frombuffer(ffi.buffer(self._write_arr, count), dtype=np.int32)
        self._c = (
            *(_address(self._space_ptr), _address(_GET_FN), _address(self._get_data)),
            *(_address(_SET_FN), _address(self._set_data), read_num, write_num, 3 * num),
        )

    def __getstate__(self) -> dict[str, object]:
        return {k: v for k, v in self.__dict__.items() if k not in self._UNBOUND}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind()

    def reset(self, i: int, x: float, y: float, theta: float) -> None:
        """Place robot ``i`` at rest at (x, y) [m] heading ``theta`` [rad], as
        :meth:`DiffDriveRobot.reset` does (wheel angles, counts and history zeroed)."""
        self.reset_rows(np.array([i]), np.array([[x, y, theta]]))

    def reset_rows(self, rows: np.ndarray, poses: np.ndarray) -> None:
        """Place robots ``rows`` (M,) int at rest at ``poses`` (M, 3) (x [m], y [m],
        theta [rad]): :meth:`reset` of each, their state zeroed in one operation per
        array and their bodies set by the C setters pymunk's properties call."""
        zero = (0.0, 0.0)
        for i, (x, y, theta) in zip(rows.tolist(), poses.tolist(), strict=True):
            body = self.bodies[i]._body  # the setters of Body.position, angle, ...
            _set_position(body, (x, y))
            _set_angle(body, theta)
            _set_velocity(body, zero)
            _set_angular_velocity(body, 0.0)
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
            array[:, rows] = 0
        self._count_history[:, :, rows] = 0
        self._count_index[rows] = 0

    def set_wheel_radii(self, rows: np.ndarray, radii: np.ndarray) -> None:
        """Set the true rolling radii [m] (2, M) (right, left) of robots ``rows`` (M,) int,
        as :meth:`DiffDriveRobot.set_wheel_radii` does for each (the same floats, from
        :func:`~vpf_gym.envs.world.tyre_solve`); they stay through resets."""
        k, radii = self.constants, np.asarray(radii, float)
        bad = ~((radii > 0.0) & (radii < np.inf)).all(axis=0)
        if bad.any():
            right, left = radii[:, np.argmax(bad)]
            raise ValueError(f"wheel radii must be finite and > 0 m, got ({right}, {left})")
        for i, right, left in zip(rows.tolist(), *radii.tolist(), strict=True):
            k1, k2, det = tyre_solve(k.tick, k.jw, k.a, k.k_off, right, left)
            self.wheel_radii[:, i] = right, left
            self._dt_r[:, i] = k.tick * right, k.tick * left
            self._k_other[:, i] = k2, k1
            self._det[i] = det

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
        """Simulate ``ticks`` inner-loop periods of all robots, each
        ``DiffDriveRobot._step_tick`` per robot, in one compiled call (:func:`_advance`).

        Each tick reads the bodies' angles and velocities in bulk, runs the scalar
        tick's equations in its order on each robot (:func:`_tick_wheels`; at N = 64 the
        NumPy version's ~60 array calls cost ~1 us each, far more than the arithmetic),
        writes the forces back in bulk and steps the pymunk space: the C calls that
        ``pymunk.batch`` and ``Space.step`` make, without Python between them."""
        if ticks > 0:
            _advance(ticks, self._c, self._tick_state(), _C_EACH_BODY, _C_SPACE_STEP)

    def ticks_in(self, duration: float) -> int:
        """Number of inner-loop ticks nearest to ``duration`` [s]."""
        return round(duration / self.tick_length)

    def _tick_state(self) -> tuple[object, ...]:
        """The arguments of :func:`_tick_wheels`."""
        return (
            self.constants,
            self._slots,
            self._rec,
            self.wheel_refs,
            self.wheel_radii,
            self._dt_r,
            self._k_other,
            self._det,
            self.wheel_speeds,
            self.wheel_angles,
            self.measured_wheel_speeds,
            self.tacho_counts,
            self._count_history,
            self._count_index,
            self.pwm,
            self._integral,
            self._prev_error,
            self._forces,
        )

    # ------------------------------------------------------------------ state
    def poses(self) -> np.ndarray:
        """(N, 3) array of (x [m], y [m], theta [rad]) of each robot's P in {W}."""
        self._pose_arr.num = 0
        _each_body(self._space_ptr, _GET_FN, self._pose_data)
        rec = self._pose_rec if self._inverse is None else self._pose_rec[self._inverse]
        return rec[:, [1, 2, 0]]  # (a new array) from the layout angle, x, y

    @property
    def measured_angles(self) -> np.ndarray:
        """(2, N) wheel angles [rad] as the encoders report them (counts x resolution);
        the true angles with ideal encoders."""
        res = self.config.encoder_resolution
        if res > 0:
            return self.tacho_counts * res
        return self.wheel_angles.copy()


class ScalarRobots:
    """:class:`RobotBatch`'s interface over ``num`` :class:`DiffDriveRobot` (the scalar
    tick, one robot at a time): faster for a few robots, where NumPy's per-call cost
    makes one batched tick dearer than ``num`` scalar ones. The scalar tick is the
    model's reference, so the trajectories are the same as :class:`RobotBatch`'s."""

    def __init__(self, num: int, config: RobotConfig | None = None) -> None:
        if num < 1:
            raise ValueError(f"ScalarRobots needs num >= 1 robots, got {num}")
        self.config = cfg = config or RobotConfig()
        self.num = num
        self.robots = [DiffDriveRobot(cfg) for _ in range(num)]
        self.tick_length = self.robots[0].tick  # [s]

    def reset(self, i: int, x: float, y: float, theta: float) -> None:
        self.robots[i].reset(x, y, theta)

    def set_wheel_radii(self, rows: np.ndarray, radii: np.ndarray) -> None:
        for i, right, left in zip(rows.tolist(), *np.asarray(radii, float).tolist(), strict=True):
            self.robots[i].set_wheel_radii(right, left)

    @property
    def wheel_radii(self) -> np.ndarray:
        """(2, N) true rolling radii [m], as RobotBatch's."""
        return np.array([robot.wheel_radii for robot in self.robots]).T

    def reset_rows(self, rows: np.ndarray, poses: np.ndarray) -> None:
        for i, (x, y, theta) in zip(rows.tolist(), poses.tolist(), strict=True):
            self.robots[i].reset(x, y, theta)

    def set_wheel_refs(self, refs: np.ndarray, mask: np.ndarray | None = None) -> None:
        for i, robot in enumerate(self.robots):
            if mask is None or mask[i]:
                robot.set_wheel_refs(float(refs[0, i]), float(refs[1, i]))

    def advance_ticks(self, ticks: int) -> None:
        for robot in self.robots:
            robot.advance_ticks(ticks)

    def ticks_in(self, duration: float) -> int:
        return round(duration / self.tick_length)

    def poses(self) -> np.ndarray:
        return np.array([robot.pose for robot in self.robots])

    @property
    def measured_angles(self) -> np.ndarray:
        return np.array([robot.measured_angles for robot in self.robots]).T

    @property
    def wheel_speeds(self) -> np.ndarray:
        return np.array([robot.wheel_speeds for robot in self.robots]).T

    @property
    def wheel_angles(self) -> np.ndarray:
        """(2, N) true wheel angles [rad] since each robot's reset, as RobotBatch's."""
        return np.array([robot.wheel_angles for robot in self.robots]).T
