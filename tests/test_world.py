import math

import numpy as np
import pytest

from vpf_gym.config import RobotConfig
from vpf_gym.envs.world import GRAVITY, DiffDriveRobot
from vpf_gym.kinematics import forward_kinematics, inverse_kinematics, saturate_omega

CFG = RobotConfig()
IDEAL = CFG.replace(encoder_resolution=0.0)  # ideal encoders: true wheel speeds measured


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares circle (Kasa fit): centre and radius."""
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    b = np.sum(xy**2, axis=1)
    (cx, cy, k), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), math.sqrt(k + cx * cx + cy * cy)


def test_inverse_kinematics_is_eq_42_and_inverts_forward_kinematics():
    w1, w2 = inverse_kinematics(0.1, 0.5, CFG)
    assert w1 == pytest.approx((0.1 + 0.5 * CFG.track_width / 2) / CFG.wheel_radius)
    assert w2 == pytest.approx((0.1 - 0.5 * CFG.track_width / 2) / CFG.wheel_radius)
    assert forward_kinematics(w1, w2, CFG) == pytest.approx((0.1, 0.5))
    # Beyond the wheel limit both references shrink together: the radius v/omega is kept.
    w1, w2 = inverse_kinematics(0.3, 5.0, CFG)
    assert max(abs(w1), abs(w2)) == pytest.approx(CFG.wheel_speed_limit)
    v, om = forward_kinematics(w1, w2, CFG)
    assert v / om == pytest.approx(0.3 / 5.0)
    assert saturate_omega(9.0, CFG) == CFG.omega_max and saturate_omega(-9.0, CFG) == -2.0


def test_equal_wheel_references_drive_straight():
    robot = DiffDriveRobot(CFG)
    robot.reset(0.0, 0.0, 0.3)
    robot.set_wheel_refs(5.0, 5.0)
    robot.advance(3.0)
    x, y, theta = robot.pose
    assert theta == pytest.approx(0.3, abs=1e-9)
    assert y == pytest.approx(x * math.tan(0.3), abs=1e-9)
    # Both wheels see the same counts, so the measured omega is exactly 0; the true speed
    # dithers around the reference with the quantised feedback but is right on average.
    v_true = []
    for _ in range(100):
        robot.advance_ticks(1)
        v_true.append(robot.body_velocity[0])
        assert robot.measured_velocity[1] == 0.0
    assert np.mean(v_true) == pytest.approx(5.0 * CFG.wheel_radius, rel=1e-3)


@pytest.mark.parametrize(("v", "omega"), [(0.1, 0.5), (0.2, -1.0), (0.05, 1.5)])
def test_constant_command_settles_to_radius_v_over_omega(v, omega):
    robot = DiffDriveRobot(CFG)
    robot.set_wheel_refs(*inverse_kinematics(v, omega, CFG))
    robot.advance(2.0)  # let the inner loop settle
    xy = []
    for _ in range(100):
        robot.advance(0.05)
        xy.append(robot.pose[:2])
    _, radius = fit_circle(np.array(xy))
    assert radius == pytest.approx(v / abs(omega), rel=0.005)


def test_pid_step_response_settles_within_design_time():
    """Design: closed-loop time constant ~0.03 s, within 2% of the reference by 0.2 s.

    The controller design, so with ideal encoders; quantised feedback is tested below.
    """
    robot = DiffDriveRobot(IDEAL)
    ref = 8.0  # [rad/s]
    robot.set_wheel_refs(ref, ref)
    speeds = []
    for _ in range(60):  # 0.6 s at 100 Hz
        robot.advance(robot.tick)
        speeds.append(robot.wheel_speeds[0])
    speeds = np.array(speeds)
    assert speeds[4] > 0.5 * ref  # it does respond quickly ...
    assert speeds.max() < 1.05 * ref  # ... without large overshoot ...
    settled = np.nonzero(np.abs(speeds - ref) > 0.02 * ref)[0].max() + 1
    assert settled * robot.tick <= 0.2  # ... and settles within the design time
    assert abs(speeds[-1] - ref) < 1e-3 * ref


def test_acceleration_is_limited_by_tyre_friction():
    robot = DiffDriveRobot(CFG.replace(friction=0.1))
    robot.set_wheel_refs(CFG.wheel_speed_limit, CFG.wheel_speed_limit)
    robot.advance(0.1)
    v, _ = robot.body_velocity
    assert 0 < v <= 0.1 * GRAVITY * 0.1 + 1e-9  # a <= mu g: the wheels slip
    assert robot.measured_velocity[0] > v  # encoders see the spinning wheels


# ------------------------------------------------------------------ wheel encoders
RES = CFG.encoder_resolution
DRIVE = [(6.0, -4.0), (-8.0, 3.0), (15.0, 15.0), (-2.0, -11.0), (0.5, 0.0)]  # [rad/s]


def _reference_tick(self: DiffDriveRobot) -> None:
    """The inner-loop tick as it was before the encoder model (PID on the true speed)."""
    dt, body = self.tick, self.body
    r, jw, kp, ki, kd_pid, stall, w_nl, mass = self._constants
    (w1, w2), (ref1, ref2) = self.wheel_speeds, self.wheel_refs
    (i1, i2), (p1, p2) = self._integral, self._prev_error
    e1, e2 = ref1 - w1, ref2 - w2
    u1 = kp * e1 + ki * (i1 + e1 * dt) + kd_pid * (e1 - p1) / dt
    u2 = kp * e2 + ki * (i2 + e2 * dt) + kd_pid * (e2 - p2) / dt
    if -1.0 < u1 < 1.0:
        i1 += e1 * dt
    if -1.0 < u2 < 1.0:
        i2 += e2 * dt
    u1 = min(max(u1, -1.0), 1.0)
    u2 = min(max(u2, -1.0), 1.0)
    w1 += dt * stall * (u1 - w1 / w_nl) / jw
    w2 += dt * stall * (u2 - w2 / w_nl) / jw
    om = body.angular_velocity
    angle = body.angle + 0.5 * om * dt
    c, s = math.cos(angle), math.sin(angle)
    vx, vy = body.velocity
    om_half = om * self._half
    v_long = vx * c + vy * s
    v_lat = vy * c - vx * s
    slip_r = r * w1 - (v_long + om_half)
    slip_l = r * w2 - (v_long - om_half)
    kd, ko, det, fmax = self._k_diag, self._k_off, self._det, self._f_max
    f1 = min(max((kd * slip_r - ko * slip_l) / det, -fmax), fmax)
    f2 = min(max((kd * slip_l - ko * slip_r) / det, -fmax), fmax)
    f_lat = min(max(-mass * v_lat / dt, -self._f_lat_max), self._f_lat_max)
    self.wheel_speeds = (w1 - dt * r * f1 / jw, w2 - dt * r * f2 / jw)
    self.pwm = (u1, u2)
    self._integral, self._prev_error = (i1, i2), (e1, e2)
    f_long = f1 + f2
    body.force = (f_long * c - f_lat * s, f_long * s + f_lat * c)
    body.torque = self._half * (f1 - f2)
    self.space.step(dt)
    self.time += dt


def _state(robot: DiffDriveRobot) -> tuple:
    return (
        robot.pose,
        robot.body_velocity,
        robot.wheel_speeds,
        robot.pwm,
        robot.time,
    )


@pytest.mark.parametrize("friction", [CFG.friction, 0.15])  # 0.15: the tyres slip
def test_ideal_encoders_reproduce_the_robot_without_encoders_exactly(friction):
    cfg = IDEAL.replace(friction=friction)
    robot, reference = DiffDriveRobot(cfg), DiffDriveRobot(cfg)
    reference._step_tick = _reference_tick.__get__(reference)
    for robot_ in (robot, reference):
        robot_.reset(0.2, -0.1, 0.7)
    for refs in DRIVE:
        robot.set_wheel_refs(*refs)
        reference.set_wheel_refs(*refs)
        for _ in range(40):
            robot.advance_ticks(1)
            reference.advance_ticks(1)
            assert _state(robot) == _state(reference)  # bit for bit
            assert robot.measured_wheel_speeds == robot.wheel_speeds
            # What measured_velocity was before the encoder model: eqs 2-3 of the truth.
            assert robot.measured_velocity == forward_kinematics(*reference.wheel_speeds, cfg)
            assert robot.tacho_counts == (0, 0)
    # The reference really is different from the default, quantised robot.
    quantised = DiffDriveRobot(CFG.replace(friction=friction))
    quantised.reset(0.2, -0.1, 0.7)
    quantised.set_wheel_refs(*DRIVE[0])
    quantised.advance_ticks(40)
    reference.reset(0.2, -0.1, 0.7)
    reference.set_wheel_refs(*DRIVE[0])
    reference.advance_ticks(40)
    assert quantised.pose != reference.pose


@pytest.mark.parametrize("window", [1, 3])
def test_tacho_counts_are_integers_within_one_count_of_the_true_angle(window):
    robot = DiffDriveRobot(CFG.replace(speed_window=window))
    seen_negative = False
    for refs in DRIVE:
        robot.set_wheel_refs(*refs)
        for _ in range(40):
            before_angles, before_speeds = robot.wheel_angles, robot.wheel_speeds
            robot.advance_ticks(1)
            for n, a, a0, w0 in zip(
                robot.tacho_counts, robot.wheel_angles, before_angles, before_speeds, strict=True
            ):
                assert type(n) is int
                assert 0.0 <= a - n * RES < RES  # floor, also for negative angles
                assert a == a0 + w0 * robot.tick  # the angle integrates the true speed
                seen_negative |= a < 0.0
    assert seen_negative


def test_wheel_angles_are_the_distance_rolled():
    robot = DiffDriveRobot(CFG)
    robot.reset(0.0, 0.0, 0.0)
    robot.set_wheel_refs(6.0, 6.0)
    robot.advance(1.0)
    x, y, _ = robot.pose
    for angle in robot.wheel_angles:
        assert CFG.wheel_radius * angle == pytest.approx(x, rel=1e-9)
    count = robot.tacho_counts[0]
    assert count == math.floor(x / CFG.wheel_radius / RES) and count > 100


@pytest.mark.parametrize("window", [1, 3])
def test_measured_speed_is_quantised_and_averages_to_a_constant_true_speed(window):
    """Full PWM (+1 right, -1 left): the wheels spin at the constant no-load speed."""
    cfg = CFG.replace(speed_window=window)
    robot = DiffDriveRobot(cfg)
    robot.wheel_refs = (1e3, -1e3)  # past the clip of set_wheel_refs: saturated PWM
    robot.advance(2.0)  # 40 motor time constants
    w_true = robot.wheel_speeds
    assert w_true[0] == pytest.approx(cfg.motor_no_load_speed, rel=1e-9)
    assert w_true[1] == pytest.approx(-cfg.motor_no_load_speed, rel=1e-9)
    quantum = RES / (window * robot.tick)  # [rad/s]
    n0, ticks, measured = robot.tacho_counts, 1000, []
    for _ in range(ticks):
        robot.advance_ticks(1)
        assert robot.wheel_speeds == pytest.approx(w_true, abs=1e-9)
        measured.append(robot.measured_wheel_speeds)
        v, omega = forward_kinematics(*robot.measured_wheel_speeds, cfg)
        assert robot.measured_velocity == (v, omega)
    measured = np.array(measured)
    for i, w in enumerate(w_true):
        levels = np.unique(np.round(measured[:, i] / quantum, 6))
        # Multiples of the quantum, the two next to the true speed, both used.
        assert levels.tolist() == [math.floor(w / quantum), math.ceil(w / quantum)]
        # Telescoping sum: the mean is the count change over the run, within two counts.
        assert measured[:, i].mean() == pytest.approx(w, abs=2 * RES / (ticks * robot.tick))
    counts = np.array(robot.tacho_counts) - np.array(n0)
    assert (np.abs(counts * RES / (ticks * robot.tick) - np.array(w_true)) < 0.01).all()


@pytest.mark.parametrize("window", [1, 4])
@pytest.mark.parametrize("refs", [(8.0, -5.0), inverse_kinematics(0.1, 0.5, CFG), (2.0, 0.7)])
def test_pid_settles_on_average_with_quantised_feedback(window, refs):
    robot = DiffDriveRobot(CFG.replace(speed_window=window))
    robot.set_wheel_refs(*refs)
    robot.advance(1.0)
    a0, t0 = np.array(robot.wheel_angles), robot.time
    speeds, angle_error = [], []
    for _ in range(300):
        robot.advance_ticks(1)
        speeds.append(robot.wheel_speeds)
        angle_error.append(np.array(refs) * (robot.time - t0) - (robot.wheel_angles - a0))
    speeds, angle_error = np.array(speeds), np.array(angle_error)
    # Right on average over 3 s, and the angle never drifts off the reference angle ...
    assert speeds.mean(axis=0) == pytest.approx(refs, abs=0.01)
    assert (np.ptp(angle_error, axis=0) < 2 * RES).all()
    # ... while the true speed dithers: the feedback is quantised.
    assert (speeds.std(axis=0) > 0.05).all() and (np.abs(speeds - refs) < 1.0).all()


def test_measured_speed_total_variation_is_much_larger_than_ideal():
    """At a constant command the measured v jumps between count levels (the paper's v_TV)."""
    tv = {}
    for name, cfg in (("ideal", IDEAL), ("ev3", CFG)):
        robot = DiffDriveRobot(cfg)
        robot.set_wheel_refs(*inverse_kinematics(0.1, 0.0, cfg))
        v = []
        for _ in range(50):  # 10 s sampled at the camera period 0.2 s
            robot.advance(0.2)
            v.append(robot.measured_velocity[0])
        tv[name] = np.abs(np.diff(v)).sum()
    assert tv["ideal"] < 1e-3
    assert tv["ev3"] > 0.1  # > 100 times the ideal: several 0.024 m/s count steps


def test_reset_clears_counts_and_history():
    cfg = CFG.replace(speed_window=3)
    used, fresh = DiffDriveRobot(cfg), DiffDriveRobot(cfg)
    used.set_wheel_refs(9.0, -7.0)
    used.advance(0.5)
    assert used.tacho_counts != (0, 0)
    used.reset(0.0, 0.0, 0.0)
    assert used.tacho_counts == (0, 0) and used.wheel_angles == (0.0, 0.0)
    assert used.measured_wheel_speeds == (0.0, 0.0) and used.measured_velocity == (0.0, 0.0)
    for robot in (used, fresh):
        robot.set_wheel_refs(4.0, 5.0)
    for _ in range(30):  # a stale count history would show in the first 3 ticks
        used.advance_ticks(1)
        fresh.advance_ticks(1)
        assert used.measured_wheel_speeds == fresh.measured_wheel_speeds
        assert used.pose == fresh.pose


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("encoder_resolution", -0.01, r"RobotConfig\.encoder_resolution must be in \[0.0, 0.5\]"),
        ("encoder_resolution", 0.6, r"RobotConfig\.encoder_resolution must be in \[0.0, 0.5\]"),
        ("encoder_resolution", math.nan, r"RobotConfig\.encoder_resolution must be in"),
        ("speed_window", 0, r"RobotConfig\.speed_window must be an int in \[1, inf\) ticks"),
        ("speed_window", -2, r"RobotConfig\.speed_window must be an int in \[1, inf\)"),
        ("speed_window", 2.0, r"RobotConfig\.speed_window must be an int in \[1, inf\)"),
        ("speed_window", True, r"RobotConfig\.speed_window must be an int in \[1, inf\)"),
        ("speed_window", "3", r"RobotConfig\.speed_window must be an int in \[1, inf\)"),
    ],
)
def test_bad_encoder_config_raises_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        RobotConfig(**{field: value})


def test_encoder_config_defaults_and_edges():
    assert CFG.encoder_resolution == math.radians(1.0) and CFG.speed_window == 1
    assert RobotConfig(encoder_resolution=0.5, speed_window=50).speed_window == 50
    assert RobotConfig.from_dict({"encoder_resolution": 0}).encoder_resolution == 0
