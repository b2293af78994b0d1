"""SimDrive: the simulator's pymunk robot as the drive of the links, devices and cameras."""

from __future__ import annotations

import math

import pytest

from vpf_gym.config import RobotConfig
from vpf_gym.envs.world import DiffDriveRobot
from vpf_gym.real.sim_robot import SimDrive

TICK = 1.0 / RobotConfig().control_rate  # [s]
COUNT = math.radians(1.0)  # [rad] one tacho count (EV3 large motor)


def test_it_is_the_simulators_robot() -> None:
    # one robot model: the drive's trajectory is DiffDriveRobot's, tick for tick
    drive = SimDrive(pose=(0.1, -0.2, 0.3), t0=5.0)
    robot = DiffDriveRobot()
    robot.reset(0.1, -0.2, 0.3)
    drive.set_refs(6.0, 3.0)
    robot.set_wheel_refs(6.0, 3.0)
    drive.advance_to(5.0 + 50 * TICK)
    robot.advance_ticks(50)
    snap = drive.snapshot()
    assert (snap.x, snap.y, snap.theta) == robot.pose
    assert (snap.w1, snap.w2) == robot.wheel_speeds
    assert (snap.tacho1, snap.tacho2) == robot.measured_angles  # what the encoders count
    assert snap.t == pytest.approx(5.0 + 50 * TICK)


def test_advance_to_runs_whole_ticks_however_often_it_is_called() -> None:
    coarse, fine = SimDrive(t0=1.0), SimDrive(t0=1.0)
    for drive in (coarse, fine):
        drive.set_refs(4.0, -2.0)
    coarse.advance_to(1.0 + 0.3)
    for k in range(1, 301):  # every 1 ms: most calls run no tick at all
        fine.advance_to(1.0 + k * 0.001)
    assert coarse.snapshot() == fine.snapshot()
    assert coarse.snapshot().t == pytest.approx(1.3)
    coarse.advance_to(1.3 + 0.5 * TICK)  # half a tick: nothing yet
    assert coarse.snapshot() == fine.snapshot()
    coarse.advance_to(0.0)  # the past is ignored
    assert coarse.snapshot() == fine.snapshot()


@pytest.mark.parametrize("refs", [(4.0, 4.0), (15.0, 15.0), (-8.0, -8.0), (6.0, 2.0)])
def test_the_wheels_reach_their_references(refs: tuple[float, float]) -> None:
    drive = SimDrive()
    drive.set_refs(*refs)
    drive.advance_to(0.5)  # start-up transient over
    a = drive.snapshot()
    drive.advance_to(1.5)
    b = drive.snapshot()
    # the PID tracks the reference on average (it integrates the count error), while
    # the true speed dithers around it on 1-count encoders
    assert (b.tacho1 - a.tacho1) / 1.0 == pytest.approx(refs[0], rel=0.03)
    assert (b.tacho2 - a.tacho2) / 1.0 == pytest.approx(refs[1], rel=0.03)
    assert b.w1 == pytest.approx(refs[0], abs=1.0) and b.w2 == pytest.approx(refs[1], abs=1.0)
    # the encoders report whole counts
    for angle in (b.tacho1, b.tacho2):
        assert angle / COUNT == pytest.approx(round(angle / COUNT), abs=1e-6)


@pytest.mark.parametrize("refs", [(0.5, 0.5), (3.0, 3.0), (15.0, 15.0), (15.0, -15.0), (4.0, 0.0)])
@pytest.mark.parametrize("run", [0.05, 1.0])
def test_stop_brakes_to_rest_and_holds(refs: tuple[float, float], run: float) -> None:
    # The robot's PID alone does not rest on a zero reference (its integrator holds the
    # run's effort, and it dithers on 1-count encoders); a STOP must, as on a device.
    drive = SimDrive()
    drive.set_refs(*refs)
    drive.advance_to(run)
    moving = drive.snapshot()
    drive.set_refs(0.0, 0.0)
    drive.advance_to(run + 0.3)  # braked within 0.3 s
    rest = drive.snapshot()
    assert rest.w1 == 0.0 and rest.w2 == 0.0 and rest.ref1 == rest.ref2 == 0.0
    # it braked: the wheels turned on for a fraction of a revolution only
    for before, after, speed in (
        (moving.tacho1, rest.tacho1, moving.w1),
        (moving.tacho2, rest.tacho2, moving.w2),
    ):
        assert abs(after - before) <= abs(speed) * 0.3 + 2 * COUNT
    drive.advance_to(run + 3.0)  # and stays there: no creep, no dither
    held = drive.snapshot()
    assert (held.x, held.y, held.theta, held.tacho1, held.tacho2) == (
        rest.x,
        rest.y,
        rest.theta,
        rest.tacho1,
        rest.tacho2,
    )
    assert held.w1 == 0.0 and held.w2 == 0.0


def test_repeated_stops_do_not_restart_the_braking() -> None:
    a, b = SimDrive(), SimDrive()
    for drive in (a, b):
        drive.set_refs(10.0, 10.0)
        drive.advance_to(0.5)
        drive.set_refs(0.0, 0.0)
    for k in range(1, 31):  # the bridge firmware re-applies its zero refs every tick
        b.set_refs(0.0, 0.0)
        a.advance_to(0.5 + k * TICK)
        b.advance_to(0.5 + k * TICK)
    assert a.snapshot() == b.snapshot() and a.snapshot().w1 == 0.0


def test_the_encoders_count_on_across_stops_and_teleports() -> None:
    drive = SimDrive()
    drive.set_refs(5.0, 5.0)
    drive.advance_to(0.5)
    drive.set_refs(0.0, 0.0)
    drive.advance_to(1.0)  # settled at rest
    stopped = drive.snapshot()
    assert stopped.tacho1 > 2.0  # ~2.4 rad turned, not reset by the stop
    drive.set_pose(1.0, 2.0, -0.5)  # the operator puts the robot elsewhere
    moved = drive.snapshot()
    assert (moved.x, moved.y, moved.theta) == (1.0, 2.0, -0.5)
    assert (moved.tacho1, moved.tacho2) == (stopped.tacho1, stopped.tacho2)
    drive.set_refs(5.0, 5.0)
    drive.advance_to(1.5)
    again = drive.snapshot()
    assert again.tacho1 - stopped.tacho1 == pytest.approx(5.0 * 0.5, rel=0.1)


def test_set_pose_teleports_at_rest_and_keeps_the_references() -> None:
    drive = SimDrive()
    drive.set_refs(8.0, 8.0)
    drive.advance_to(0.5)
    drive.set_pose(0.0, 1.0, math.pi / 2)
    snap = drive.snapshot()
    assert snap.w1 == snap.w2 == 0.0 and (snap.ref1, snap.ref2) == (8.0, 8.0)
    drive.advance_to(1.5)
    snap = drive.snapshot()
    # it drove off again from the new pose, along its heading (+y)
    assert snap.y > 1.1 and snap.x == pytest.approx(0.0, abs=1e-6)


def test_references_are_clipped_to_the_wheel_speed_limit() -> None:
    drive = SimDrive()
    drive.set_refs(100.0, -100.0)
    limit = drive.robot.wheel_speed_limit
    assert (drive.snapshot().ref1, drive.snapshot().ref2) == (limit, -limit)
