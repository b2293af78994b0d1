"""Each wheel's true rolling radius (RandomizationConfig.wheel_radius): the physics rolls
on it, the host keeps the nominal radius, and the draw leaves every other stream alone."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.config import RandomizationConfig, RobotConfig
from vpf_gym.envs.batch_world import RobotBatch, ScalarRobots
from vpf_gym.envs.world import DiffDriveRobot

CFG = RobotConfig()
IDEAL = CFG.replace(encoder_resolution=0.0)
R, L = CFG.wheel_radius, CFG.track_width
ENV_ID = "VisualPathFollow-v1"


# ------------------------------------------------------------------ the physics
@pytest.mark.parametrize("cfg", [IDEAL, CFG], ids=["ideal", "encoders"])
def test_equal_references_with_mismatched_radii_turn_at_the_rim_speed_difference(cfg):
    """Open loop, equal wheel references: the body's yaw rate is (r1 w1 - r2 w2) / l
    once settled (the rims roll on the floor), about 0 on the nominal radii, while the
    host's odometry (nominal radius, equal counts) sees almost no turn."""
    eps, w_ref = 0.03, 8.0  # [-], [rad/s]
    rates = {}
    for name, radii in (("mismatched", (R * (1 + eps), R * (1 - eps))), ("nominal", (R, R))):
        robot = DiffDriveRobot(cfg)
        robot.set_wheel_radii(*radii)
        robot.reset(0.0, 0.0, 0.0)
        robot.set_wheel_refs(w_ref, w_ref)
        robot.advance(1.0)  # settle
        om, expected, measured = [], [], []
        for _ in range(200):
            robot.advance_ticks(1)
            w1, w2 = robot.wheel_speeds
            om.append(robot.body_velocity[1])
            expected.append((radii[0] * w1 - radii[1] * w2) / L)
            measured.append(robot.measured_velocity[1])
        rates[name] = np.mean(om)
        assert np.mean(om) == pytest.approx(np.mean(expected), rel=1e-3, abs=1e-9)
        assert abs(np.mean(measured)) < 0.02 * 2 * eps * R * w_ref / L
    assert rates["mismatched"] == pytest.approx(2 * eps * R * w_ref / L, rel=0.01)  # 0.112
    assert abs(rates["nominal"]) < 1e-9
    # the radii stay through resets
    robot = DiffDriveRobot(cfg)
    robot.set_wheel_radii(0.03, 0.027)
    robot.reset(1.0, 2.0, 3.0)
    assert robot.wheel_radii == (0.03, 0.027)


def _tick_and_slip(robot: DiffDriveRobot) -> tuple[float, float]:
    """One tick; then each wheel's slip r_i w_i - v_contact_i along the tick's mid heading."""
    om0, angle0 = robot.body.angular_velocity, robot.body.angle
    robot.advance_ticks(1)
    heading = angle0 + 0.5 * om0 * robot.tick
    vx, vy = robot.body.velocity
    v_long = vx * math.cos(heading) + vy * math.sin(heading)
    om_half = robot.body.angular_velocity * L / 2
    (r1, r2), (w1, w2) = robot.wheel_radii, robot.wheel_speeds
    return r1 * w1 - (v_long + om_half), r2 * w2 - (v_long - om_half)


def test_the_tyre_solve_leaves_no_slip_on_each_wheels_own_radius():
    """While no tyre saturates, each tick's implicit solve zeroes the slip r_i w_i -
    v_contact_i along the tick's mid heading (to rounding): K has each wheel's own
    r_i^2 / Jw on its diagonal and the force turns the wheel by dt r_i f_i / Jw. A
    tick with the nominal K on the same radii leaves a slip of the mismatch's order."""
    radii = (R * 1.05, R * 0.95)
    robot, wrong = DiffDriveRobot(IDEAL), DiffDriveRobot(IDEAL)
    for robot_ in (robot, wrong):
        robot_.set_wheel_radii(*radii)
        robot_.set_wheel_refs(6.0, 2.0)  # accelerating and turning
    k = wrong.constants
    wrong._wheels = (*radii, k.k_diag, k.k_diag, k.det)  # the solve forgets the radii
    worst, off = 0.0, 0.0
    for _ in range(40):
        worst = max(worst, *map(abs, _tick_and_slip(robot)))
        off = max(off, *map(abs, _tick_and_slip(wrong)))
    assert worst < 1e-12
    assert off > 1e-7


@pytest.mark.parametrize(
    "robot",
    [{}, {"speed_window": 3}, {"encoder_resolution": 0.0}, {"friction": 0.1, "pid_kd": 0.002}],
)
def test_batched_tick_equals_scalar_tick_bit_for_bit_with_mismatched_radii(robot):
    """RobotBatch and DiffDriveRobot roll on per-row radii with the same floats: robot
    i's trajectory is the scalar one exactly, slipping tyres and mid-run resets
    included (the radii stay through the resets), and ScalarRobots passes them on."""
    cfg = RobotConfig(**robot)
    num, rng = 6, np.random.default_rng(4)
    radii = cfg.wheel_radius * (1.0 + rng.uniform(-0.05, 0.05, (2, num)))
    radii[:, 0] = cfg.wheel_radius  # one nominal row
    radii[1, 1] = radii[0, 1]  # equal, but not nominal
    batch, scalar = RobotBatch(num, cfg), ScalarRobots(num, cfg)
    singles = [DiffDriveRobot(cfg) for _ in range(num)]
    rows = np.arange(num)
    batch.set_wheel_radii(rows, radii)
    scalar.set_wheel_radii(rows, radii)
    poses = rng.uniform(-1.0, 1.0, (num, 3))
    batch.reset_rows(rows, poses)
    scalar.reset_rows(rows, poses)
    for i, single in enumerate(singles):
        single.set_wheel_radii(*radii[:, i])
        single.reset(*poses[i])
    for tick in range(300):
        if tick % 20 == 0:
            refs = rng.uniform(-16.0, 16.0, (2, num))  # beyond the limit: clipped
            batch.set_wheel_refs(refs)
            scalar.set_wheel_refs(refs)
            for i, single in enumerate(singles):
                single.set_wheel_refs(*refs[:, i])
        if tick == 150:  # a mid-run reset of every other robot
            half = rows[::2]
            batch.reset_rows(half, poses[half])
            scalar.reset_rows(half, poses[half])
            for i in half:
                singles[i].reset(*poses[i])
        batch.advance_ticks(1)
        scalar.advance_ticks(1)
        for single in singles:
            single._step_tick()
    assert np.array_equal(batch.wheel_radii, radii)
    assert np.array_equal(scalar.wheel_radii, radii)
    np.testing.assert_array_equal(batch.poses(), scalar.poses())
    for i, single in enumerate(singles):
        assert tuple(batch.poses()[i]) == single.pose
        assert tuple(batch.wheel_speeds[:, i]) == single.wheel_speeds
        assert tuple(batch.tacho_counts[:, i]) == single.tacho_counts
        assert tuple(batch.measured_angles[:, i]) == single.measured_angles
        assert tuple(batch._integral[:, i]) == single._integral
    # the radii change the trajectory: the nominal batch drifts apart
    nominal = RobotBatch(num, cfg)
    nominal.reset_rows(rows, poses)
    nominal.set_wheel_refs(np.full((2, num), 8.0))
    batch.reset_rows(rows, poses)
    batch.set_wheel_refs(np.full((2, num), 8.0))
    nominal.advance_ticks(50)
    batch.advance_ticks(50)
    moved = np.abs(batch.poses() - nominal.poses()).max(axis=1)
    assert moved[0] == 0.0 and (moved[1:] > 1e-6).all()


def test_bad_wheel_radii_raise():
    for bad in ((0.0, 0.028), (0.028, -0.01), (math.nan, 0.028), (0.028, math.inf)):
        with pytest.raises(ValueError, match="wheel radii must be finite and > 0 m"):
            DiffDriveRobot().set_wheel_radii(*bad)
        with pytest.raises(ValueError, match="wheel radii must be finite and > 0 m"):
            RobotBatch(2).set_wheel_radii(np.array([1]), np.array([[bad[0]], [bad[1]]]))


# ------------------------------------------------------------------ the env
def _single(tolerance: float, **kwargs):
    rnd = {"start_offset": 0.02, "wheel_radius": tolerance}
    return gym.make(ENV_ID, obs_type="state", randomization=rnd, **kwargs)


def test_radii_are_drawn_per_seed_within_the_tolerance_and_reach_the_robot():
    tol = 0.02
    env = _single(tol)
    drawn = {}
    for seed in (0, 1, 2, 0):
        env.reset(seed=seed)
        radii = env.unwrapped.scene.wheel_radii
        assert env.unwrapped.robot.wheel_radii == radii  # the physics rolls on them
        assert all(R * (1 - tol) <= r <= R * (1 + tol) for r in radii)
        assert radii[0] != radii[1]
        assert drawn.setdefault(seed, radii) == radii  # same seed, same radii
    assert len(set(drawn.values())) == 3  # different seeds, different radii
    env.reset()  # an unseeded reset is a new run: new radii
    assert env.unwrapped.scene.wheel_radii not in drawn.values()
    # place() starts an episode of the same run: the radii stay
    kept = env.unwrapped.scene.wheel_radii
    env.unwrapped.place(0.5)
    assert env.unwrapped.robot.wheel_radii == kept
    # the host keeps the nominal radius (odometry, the action mapping)
    assert env.unwrapped.robot_config.wheel_radius == R
    env.close()
    # off: the nominal radius on both wheels
    env = _single(0.0)
    env.reset(seed=0)
    assert env.unwrapped.scene.wheel_radii == env.unwrapped.robot.wheel_radii == (R, R)
    env.close()


def test_the_webcams_mast_moves_with_the_true_rim_speeds():
    """The webcam's motion (blur, mast) is the body's: each wheel's true radius."""
    from vpf_gym.experiments.paper_setup import WEBCAM

    env = _single(0.05, webcam=WEBCAM)
    env.reset(seed=1)
    env.step(np.array([0.3], np.float32))
    robot, backend = env.unwrapped.robot, env.unwrapped.backend
    (r1, r2), (w1, w2) = robot.wheel_radii, robot.wheel_speeds
    assert r1 != r2
    assert tuple(backend._motion[0]) == ((r1 * w1 + r2 * w2) / 2.0, (r1 * w1 - r2 * w2) / L)
    env.close()


def test_the_draw_comes_after_every_other_draw_of_the_reset():
    """With the wheel radii the reset draws what it draws without them, then the two
    radii (right, left) from the same stream: the same start, path and floor."""
    from vpf_gym.experiments.paper_setup import WEBCAM

    rnd = {**RANDOMIZED, "wheel_radius": 0.0}
    kwargs = {"obs_type": "state", "path": "random", "webcam": WEBCAM}
    off = gym.make(ENV_ID, randomization=rnd, **kwargs)
    on = gym.make(ENV_ID, randomization={**rnd, "wheel_radius": 0.04}, **kwargs)
    for seed in (5, 6):
        obs_off, _ = off.reset(seed=seed)
        obs_on, _ = on.reset(seed=seed)
        a, b = off.unwrapped, on.unwrapped
        assert a.robot.pose == b.robot.pose and np.array_equal(obs_off, obs_on)
        assert a.scene.recipe == b.scene.recipe
        assert np.array_equal(a.scene.path.xy, b.scene.path.xy)
        assert a.scene.webcam.mount == b.scene.webcam.mount
        u = a.np_random.uniform(-0.04, 0.04, 2)
        assert b.scene.wheel_radii == (R * (1 + u[0]), R * (1 + u[1]))
        assert a.np_random.bit_generator.state == b.np_random.bit_generator.state
    off.close()
    on.close()


RANDOMIZED = {
    "start_offset": 0.02,
    "start_heading": 0.1,
    "line_width": 0.05,
    "floor_texture": 4.0,
    "tape_deviation": 0.0015,
    "mount_pitch": 0.02,
    "mount_height": 0.003,
    "exposure": 0.5,
}
# Written by the code before RandomizationConfig.wheel_radius existed: per seed, the
# start pose, the first state observation and the stream's next random() after reset.
BEFORE = {
    3: (
        (-0.20016789553294792, 0.00515442884506928, 0.018794294230874677),
        [0.010088936425745487, 0.013395574875175953, -0.8140010833740234, 0.0, 0.0],
        0.9643577208942796,
    ),
    4: (
        (-0.1997465212041674, 0.013049050738306516, -0.06568947974441358),
        [-0.004199579358100891, -0.03852841630578041, -0.12849582731723785, 0.0, 0.0],
        0.9176424148326532,
    ),
}


@pytest.mark.parametrize("extra", [{}, {"wheel_radius": 0.0}])
def test_off_leaves_the_random_stream_as_it_was(extra):
    """wheel_radius = 0 draws nothing: a randomized config (random path, laid tape,
    floor, start, webcam mount and exposure) resets to the start pose, observation and
    stream state the code before the field gave."""
    from vpf_gym.experiments.paper_setup import WEBCAM

    env = gym.make(
        ENV_ID,
        obs_type="state",
        path="random",
        randomization={**RANDOMIZED, **extra},
        webcam=WEBCAM,
    )
    for seed, (pose, obs, after) in BEFORE.items():
        o, _ = env.reset(seed=seed)
        assert env.unwrapped.robot.pose == pytest.approx(pose, rel=1e-12, abs=1e-15)
        assert o.tolist() == pytest.approx(obs, rel=1e-6, abs=1e-7)
        assert env.unwrapped.np_random.random() == after
    env.close()


@pytest.mark.parametrize("tick", ["batched", "scalar"])
def test_vector_env_draws_the_single_envs_radii_and_follows_its_trajectories(tick, monkeypatch):
    """Sub-env i of the native vector env draws the radii of a single env reset with
    seed + i (at autoresets too) and follows the same trajectory."""
    from vector_views import policy

    from vpf_gym.envs import sim_backend

    # (SimBackend reads its own module's SCALAR_TICK_MAX, not vector's re-export)
    monkeypatch.setattr(sim_backend, "SCALAR_TICK_MAX", 0 if tick == "batched" else 3)
    num, seed, tol = 3, 21, 0.03
    rnd = {"start_offset": 0.02, "wheel_radius": tol}
    vec = gym.make_vec(ENV_ID, num_envs=num, obs_type="state", path="random", randomization=rnd)
    singles = [
        gym.make(ENV_ID, obs_type="state", path="random", randomization=rnd) for _ in range(num)
    ]
    robots = vec.unwrapped.robots
    assert isinstance(robots, RobotBatch if tick == "batched" else ScalarRobots)
    obs, info = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=seed + i)
        assert np.abs(o - obs[i]).max() <= 1e-6
        assert tuple(robots.wheel_radii[:, i]) == env.unwrapped.robot.wheel_radii
    assert len({env.unwrapped.robot.wheel_radii for env in singles}) == num
    done, resets = np.zeros(num, dtype=bool), 0
    for k in range(120):
        action = policy(info, k, num)
        obs, reward, terminated, truncated, info = vec.step(action)
        for i, env in enumerate(singles):
            if done[i]:
                o, _ = env.reset()
                resets += 1
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, _ = env.step(action[i])
            # (the truth to rounding: HorizonBatch sums in another order)
            assert np.abs(o - obs[i]).max() <= 1e-6, (k, i)
            assert reward[i] == pytest.approx(r, abs=1e-9)
            assert (terminated[i], truncated[i]) == (term, trunc), (k, i)
            assert tuple(robots.wheel_radii[:, i]) == env.unwrapped.robot.wheel_radii
            assert tuple(robots.poses()[i]) == env.unwrapped.robot.pose, (k, i)
            done[i] = term or trunc
    assert resets >= num  # the autoresets drew new radii, the same as the singles'
    vec.close()
    for env in singles:
        env.close()


# ------------------------------------------------------------------ the config
def test_config_field_validation_names_the_field_and_the_range():
    assert RandomizationConfig().wheel_radius == 0.0
    assert RandomizationConfig(wheel_radius=0.1).enabled
    for bad in (0.2, -0.01, math.nan):
        with pytest.raises(
            ValueError, match=r"RandomizationConfig.wheel_radius must be in \[0.0, 0.1\]"
        ):
            RandomizationConfig(wheel_radius=bad)
    with pytest.raises(ValueError, match=r"RandomizationConfig.wheel_radius must be in"):
        gym.make(ENV_ID, randomization={"wheel_radius": 0.5})
