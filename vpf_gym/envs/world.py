"""The pymunk world: a differential-drive robot with motors and an inner-loop PID.

The paper's cascade (Fig 4): the outer loop sends wheel speed references (eq 42) and
an inner loop on the robot (an Arduino, here at ``RobotConfig.control_rate`` >= 100 Hz)
tracks them with one PID per wheel. Each inner-loop tick:

1. PID per wheel on the *measured* wheel speed (step 5 of the previous tick) -> PWM
   duty in [-1, 1] (conditional integration: the integrator is frozen while the output
   saturates).
2. DC motor torque at the wheel, ``tau = tau_stall (u - w / w_no_load)``, acting on the
   rotor + gear inertia implied by the motor's time constant.
3. Tyre forces from a velocity-level no-slip condition solved implicitly over the tick
   (the two wheels coupled through the body), each clamped by Coulomb friction
   ``mu m g / 2``; a lateral force cancels side-slip at the axle, also friction-limited.
   Solving at velocity level keeps the tick stable for any rate and makes the robot
   follow the unicycle kinematics of eq 1 exactly while no tyre slips.
4. pymunk integrates the body under those forces: it moves the pose with the
   start-of-tick velocity, then updates the velocity (semi-implicit Euler over ticks).
5. Wheel encoders: each wheel's true angle [rad] is integrated from its true speed at
   the start of the tick, as pymunk moves the body (so ``r * angle`` is the distance
   the contact point rolled, exactly while the tyre does not slip), and read as an
   integer tacho count ``floor(angle / encoder_resolution)`` (floor, so a negative
   angle counts down correctly; EV3 large motors: 1 count per degree). The wheel speed
   is estimated, as the Arduino does, from count differences over ``speed_window`` = k
   ticks: ``(n_now - n_k_ago) * resolution / (k * tick)`` [rad/s].

So the robot has inertia, motor lag, saturation and wheel slip under hard
acceleration, not an instantaneous response. The drive axle passes through the
centre of mass P. Wheel 1 is the right wheel, wheel 2 the left one (eqs 2-3, 42).

Each wheel rolls on its own true radius (:meth:`DiffDriveRobot.set_wheel_radii`;
``RobotConfig.wheel_radius`` both by default, a per-run draw with
``RandomizationConfig.wheel_radius``): r_i enters the rim speed r_i w_i of the slip,
the tyre force's torque on the wheel and K's diagonal (:func:`tyre_solve`). The host
keeps the nominal radius, so with r1 != r2 equal wheel speeds make the robot turn at
omega = (r1 w1 - r2 w2) / l while it reads omega = r (w1 - w2) / l = 0.

Why model the encoders: the paper reports the total variation of the *measured* v and
omega, e.g. v_TV of 0.8-1.3 m/s over a run at a constant commanded v, so its
measurements are noisy; with exact wheel speeds v_TV would be just the start-up step.
Encoder quantisation gives that noise: at 100 Hz one count per tick is 1.75 rad/s of
wheel speed (0.024 m/s of v per wheel), and at v = 0.1 m/s a wheel turns 2.05 counts
per tick, so its speed reads as 2 counts most ticks and 3 counts now and then. The PID
acts on the same quantised speed, so the true wheel speed dithers around the
reference too, while the integrator keeps it right on average (it integrates the
count error, i.e. the angle error). ``speed_window`` > 1 trades that noise for lag.
``encoder_resolution = 0`` gives ideal encoders: the true wheel speeds are measured
and the trajectory is exactly the one of the model without encoders.

The host (the env) does not read the inner loop's speed estimate: like a PC that reads
the EV3's tacho counts once per camera frame, it measures (v, omega) from the count
differences over the control period Ts (:attr:`DiffDriveRobot.measured_angles`). At
Ts = 0.2 s one count is 0.087 rad/s of wheel speed, 20 times finer than per tick.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import pymunk
from pymunk._chipmunk import lib

from vpf_gym.config import RobotConfig
from vpf_gym.kinematics import forward_kinematics

GRAVITY = 9.81  # [m/s^2]
# The C calls behind pymunk's Body properties and Space.step, for the tick's hot loop.
_get_angle, _get_velocity = lib.cpBodyGetAngle, lib.cpBodyGetVelocity
_get_angular_velocity = lib.cpBodyGetAngularVelocity
_set_force, _set_torque, _space_step = lib.cpBodySetForce, lib.cpBodySetTorque, lib.cpSpaceStep


class TickConstants(NamedTuple):
    """The constants of one inner-loop tick, derived once from a :class:`RobotConfig`.

    Both implementations of the tick read them from here: the scalar
    :meth:`DiffDriveRobot._step_tick` (plain floats, the fast path for one robot) and the
    batched :meth:`vpf_gym.envs.batch_world.RobotBatch.tick` (compiled, over N robots), which
    repeats its equations in the same order, so the two agree bit for bit.
    """

    tick: float  # [s] tick length, 1 / control_rate
    r: float  # [m] nominal wheel radius (the true radii: DiffDriveRobot.set_wheel_radii)
    jw: float  # [kg m^2] rotor + gear inertia at the wheel
    kp: float  # [PWM per rad/s] PID proportional gain
    ki: float  # [PWM per rad] PID integral gain
    kd: float  # [PWM s per rad] PID derivative gain
    stall: float  # [N m] motor stall torque at the wheel
    w_nl: float  # [rad/s] motor no-load speed
    mass: float  # [kg]
    half: float  # [m] half the track width
    k_diag: float  # [s/kg] diagonal of the implicit tyre-solve matrix K, nominal radii
    k_off: float  # [s/kg] off-diagonal of K
    det: float  # [(s/kg)^2] determinant of K, nominal radii
    f_max: float  # [N] Coulomb limit of each wheel's longitudinal force, mu m g / 2
    f_lat_max: float  # [N] Coulomb limit of the lateral force at the axle, mu m g
    res: float  # [rad/count] encoder resolution; 0: ideal encoders
    window: int  # [ticks] count-difference window k of the speed estimate
    quantum: float  # [rad/s] speed of one count over the window, res / (k dt)
    a: float  # [1/kg] 1/m + (l/2)^2/I, K's diagonal / dt without the wheel's r^2/Jw


def tick_constants(cfg: RobotConfig) -> TickConstants:
    """The tick constants of ``cfg`` (see :class:`TickConstants` and the module docstring).

    The tyre solve (step 3): with a = 1/m + (l/2)^2/I and b = 1/m - (l/2)^2/I,
    K = dt [[r1^2/Jw + a, b], [b, r2^2/Jw + a]] maps the wheel forces to the change of
    slip over the tick; here both wheels on the nominal radius r (per-wheel radii:
    :func:`tyre_solve`).
    """
    dt = 1.0 / cfg.control_rate
    half = cfg.track_width / 2.0
    r, jw = cfg.wheel_radius, cfg.rotor_inertia
    a = 1.0 / cfg.mass + half * half / cfg.inertia
    b = 1.0 / cfg.mass - half * half / cfg.inertia
    k_off = dt * b
    k_diag, _, det = tyre_solve(dt, jw, a, k_off, r, r)
    res, k = cfg.encoder_resolution, cfg.speed_window
    return TickConstants(
        tick=dt,
        r=r,
        jw=jw,
        kp=cfg.pid_kp,
        ki=cfg.pid_ki,
        kd=cfg.pid_kd,
        stall=cfg.motor_stall_torque,
        w_nl=cfg.motor_no_load_speed,
        mass=cfg.mass,
        half=half,
        k_diag=k_diag,
        k_off=k_off,
        det=det,
        f_max=cfg.friction * cfg.mass * GRAVITY / 2.0,
        f_lat_max=cfg.friction * cfg.mass * GRAVITY,
        res=res,
        window=k,
        quantum=res / (k * dt),
        a=a,
    )


def tyre_solve(
    dt: float, jw: float, a: float, k_off: float, right: float, left: float
) -> tuple[float, float, float]:
    """K's diagonal (k1, k2) [s/kg] and determinant [(s/kg)^2] for wheels rolling on the
    radii ``right``, ``left`` [m]: k_i = dt (r_i^2/Jw + a), det = k1 k2 - k_off^2.

    The one definition both ticks use (plain floats, so the batched tick's per-row
    values are the scalar tick's bit for bit). Equal radii keep the symmetric form
    k1**2 - k_off**2 of the nominal solve: CPython's ``x**2`` (libm's pow) and ``x * x``
    differ in the last bit for some x, and nominal runs stay what they were.
    """
    k1 = dt * (right * right / jw + a)
    k2 = dt * (left * left / jw + a)
    det = k1**2 - k_off**2 if k1 == k2 else k1 * k2 - k_off**2
    return k1, k2, det


class DiffDriveRobot:
    """A pymunk body driven by two PID-controlled DC motors.

    Use :meth:`reset` to place it, :meth:`set_wheel_refs` to command wheel speeds and
    :meth:`advance` to simulate. The pose is in the world frame {W}: metres, radians.

    State after each inner-loop tick, all (right, left):

    - ``wheel_speeds`` [rad/s]: the true wheel speeds (ground truth);
    - ``wheel_angles`` [rad]: the true wheel angles since :meth:`reset`;
    - ``tacho_counts`` [counts]: the integer encoder counts,
      ``floor(wheel_angle / encoder_resolution)``; stay (0, 0) with ideal encoders;
    - ``measured_wheel_speeds`` [rad/s]: the count-difference speed estimate the PID
      acts on, a multiple of ``encoder_resolution / (speed_window * tick)``; equal to
      ``wheel_speeds`` with ideal encoders (``encoder_resolution = 0``).

    ``wheel_radii`` [m] (right, left): the true rolling radii (:meth:`set_wheel_radii`).
    """

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.config = cfg = config or RobotConfig()
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.body = pymunk.Body(cfg.mass, cfg.inertia)
        self.space.add(self.body)
        self.space.step(0.0)  # pymunk's checks of the new body; _step_tick steps in C
        # One definition of the tick's constants, shared with the batched tick
        # (vpf_gym.envs.batch_world.RobotBatch): same parameters, same derived values.
        k = self.constants = tick_constants(cfg)
        self.tick = k.tick  # [s]
        self._half = k.half
        # r, k_diag and det here are the nominal ones; the tick rolls on _wheels.
        self._k_diag, self._k_off, self._det = k.k_diag, k.k_off, k.det
        self._f_max, self._f_lat_max = k.f_max, k.f_lat_max
        self._constants = (k.r, k.jw, k.kp, k.ki, k.kd, k.stall, k.w_nl, k.mass)
        # Encoder model: resolution [rad/count], window k [ticks], speed quantum [rad/s].
        self._encoder = (k.res, k.window, k.quantum)
        self.set_wheel_radii(k.r, k.r)
        self.reset(0.0, 0.0, 0.0)

    def set_wheel_radii(self, right: float, left: float) -> None:
        """Set the true rolling radii [m] of the right and the left wheel (both
        ``RobotConfig.wheel_radius`` until set): what the simulated tyres roll on. They
        stay through :meth:`reset`; the host's kinematics keep the nominal radius."""
        right, left = float(right), float(left)
        if not (0.0 < right < math.inf and 0.0 < left < math.inf):
            raise ValueError(f"wheel radii must be finite and > 0 m, got ({right}, {left})")
        k = self.constants
        k1, k2, det = tyre_solve(k.tick, k.jw, k.a, k.k_off, right, left)
        self.wheel_radii = (right, left)  # [m] (right, left), true
        self._wheels = (right, left, k1, k2, det)

    def reset(self, x: float, y: float, theta: float) -> None:
        """Place the robot at rest at (x, y) [m] with heading ``theta`` [rad].

        Also zeroes the wheel angles, the tacho counts and the count history of the speed
        estimate (the wheels were at rest before, so the past counts are all 0).
        """
        self.body.position = (x, y)
        self.body.angle = theta
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.body)
        self.wheel_speeds = (0.0, 0.0)  # [rad/s] (right, left), true
        self.measured_wheel_speeds = (0.0, 0.0)  # [rad/s] encoder estimate the PID uses
        self.wheel_angles = (0.0, 0.0)  # [rad] true wheel angles since reset
        self.tacho_counts = (0, 0)  # [counts] of encoder_resolution; (0, 0) if ideal
        self._count_history = [(0, 0)] * self._encoder[1]  # last k counts, ring buffer
        self._count_index = 0  # slot of the oldest count in _count_history
        self.wheel_refs = (0.0, 0.0)  # [rad/s]
        self.pwm = (0.0, 0.0)  # [-] motor duty cycles
        self._integral = (0.0, 0.0)  # [rad]
        self._prev_error = (0.0, 0.0)  # [rad/s]
        self.time = 0.0  # [s]

    def set_wheel_refs(self, right: float, left: float) -> None:
        """Set the wheel speed references [rad/s], clipped to ``wheel_speed_limit``."""
        lim = self.config.wheel_speed_limit
        self.wheel_refs = (min(max(right, -lim), lim), min(max(left, -lim), lim))

    def advance(self, duration: float) -> None:
        """Simulate ``duration`` [s], rounded to a whole number (>= 1) of inner-loop ticks."""
        self.advance_ticks(max(1, self.ticks_in(duration)))

    def advance_ticks(self, ticks: int) -> None:
        """Simulate ``ticks`` inner-loop periods."""
        for _ in range(ticks):
            self._step_tick()

    def ticks_in(self, duration: float) -> int:
        """Number of inner-loop ticks nearest to ``duration`` [s]."""
        return round(duration / self.tick)

    # The hot loop of the simulator: plain floats and local names on purpose.
    def _step_tick(self) -> None:
        dt, body = self.tick, self.body
        _, jw, kp, ki, kd_pid, stall, w_nl, mass = self._constants
        r1, r2, k1, k2, det = self._wheels  # true radii, K's diagonal and determinant
        (w1, w2), (ref1, ref2) = self.wheel_speeds, self.wheel_refs
        (i1, i2), (p1, p2) = self._integral, self._prev_error
        m1, m2 = self.measured_wheel_speeds
        # True wheel angles: pymunk moves the body with its start-of-tick velocity (the
        # forces act on the velocity only), so the wheels turn with their start-of-tick
        # speed too and r * angle stays the distance each contact point rolled.
        a1, a2 = self.wheel_angles
        a1 += w1 * dt
        a2 += w2 * dt

        # PID per wheel on the measured speed, conditional integration (anti-windup).
        e1, e2 = ref1 - m1, ref2 - m2
        u1 = kp * e1 + ki * (i1 + e1 * dt) + kd_pid * (e1 - p1) / dt
        u2 = kp * e2 + ki * (i2 + e2 * dt) + kd_pid * (e2 - p2) / dt
        if -1.0 < u1 < 1.0:
            i1 += e1 * dt
        if -1.0 < u2 < 1.0:
            i2 += e2 * dt
        u1 = -1.0 if u1 < -1.0 else (1.0 if u1 > 1.0 else u1)  # min(max(u, -1), 1)
        u2 = -1.0 if u2 < -1.0 else (1.0 if u2 > 1.0 else u2)
        # DC motors: wheel speed before the tyre forces act.
        w1 += dt * stall * (u1 - w1 / w_nl) / jw
        w2 += dt * stall * (u2 - w2 / w_nl) / jw

        # Resolve the tyre forces along the heading at the middle of the tick: pymunk
        # moves the body along the new velocity while it turns by omega dt, so the
        # start-of-tick heading would leave a side-slip of v omega dt / 2 every tick.
        ptr = body._body  # the C body: pymunk's property wrappers cost more than the math
        om = _get_angular_velocity(ptr)
        angle = _get_angle(ptr) + 0.5 * om * dt
        c, s = math.cos(angle), math.sin(angle)
        vel = _get_velocity(ptr)
        vx, vy = vel.x, vel.y
        om_half = om * self._half
        v_long = vx * c + vy * s
        v_lat = vy * c - vx * s
        # No-slip at both contacts after the tick: K [F1, F2] = r w - v_contact.
        slip_r = r1 * w1 - (v_long + om_half)
        slip_l = r2 * w2 - (v_long - om_half)
        ko, fmax = self._k_off, self._f_max
        f1 = (k2 * slip_r - ko * slip_l) / det
        f1 = -fmax if f1 < -fmax else (fmax if f1 > fmax else f1)
        f2 = (k1 * slip_l - ko * slip_r) / det
        f2 = -fmax if f2 < -fmax else (fmax if f2 > fmax else f2)
        f_lat, flmax = -mass * v_lat / dt, self._f_lat_max
        f_lat = -flmax if f_lat < -flmax else (flmax if f_lat > flmax else f_lat)

        w1 -= dt * r1 * f1 / jw
        w2 -= dt * r2 * f2 / jw
        self.wheel_speeds = (w1, w2)
        # Encoders (step 5): integer tacho counts, count-difference speed estimate.
        self.wheel_angles = (a1, a2)
        res, k, quantum = self._encoder
        if res > 0.0:
            n1, n2 = math.floor(a1 / res), math.floor(a2 / res)
            if k == 1:
                o1, o2 = self.tacho_counts
            else:  # ring buffer of the last k counts; idx holds the oldest
                history, idx = self._count_history, self._count_index
                o1, o2 = history[idx]
                history[idx] = (n1, n2)
                self._count_index = idx + 1 if idx + 1 < k else 0
            self.tacho_counts = (n1, n2)
            self.measured_wheel_speeds = ((n1 - o1) * quantum, (n2 - o2) * quantum)
        else:
            self.measured_wheel_speeds = (w1, w2)
        self.pwm = (u1, u2)
        self._integral, self._prev_error = (i1, i2), (e1, e2)
        f_long = f1 + f2
        _set_force(ptr, (f_long * c - f_lat * s, f_long * s + f_lat * c))
        _set_torque(ptr, self._half * (f1 - f2))
        _space_step(self.space._space, dt)
        self.time += dt

    # ------------------------------------------------------------------ state
    @property
    def pose(self) -> tuple[float, float, float]:
        """(x [m], y [m], theta [rad]) of P in {W}."""
        x, y = self.body.position
        return x, y, self.body.angle

    @property
    def measured_velocity(self) -> tuple[float, float]:
        """(v [m/s], omega [rad/s]) from the measured wheel speeds, eqs 2-3.

        What the robot reports: quantised by the encoders (see the module docstring), and
        it sees spinning wheels, not the body, when a tyre slips.
        """
        m1, m2 = self.measured_wheel_speeds
        return forward_kinematics(m1, m2, self.config)

    @property
    def measured_angles(self) -> tuple[float, float]:
        """Wheel angles [rad] as the encoders report them: counts x resolution.

        The true angles with ideal encoders (``encoder_resolution = 0``). The host's
        odometry over a control period is the difference of two readings.
        """
        res = self.config.encoder_resolution
        if res > 0:
            return self.tacho_counts[0] * res, self.tacho_counts[1] * res
        return self.wheel_angles

    @property
    def body_velocity(self) -> tuple[float, float]:
        """(forward speed [m/s], yaw rate [rad/s]) of the body itself (ground truth)."""
        vx, vy = self.body.velocity
        a = self.body.angle
        return vx * math.cos(a) + vy * math.sin(a), self.body.angular_velocity
