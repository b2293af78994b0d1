"""The native vector env and its batched parts against the scalar simulator."""

from __future__ import annotations

import numpy as np
import pytest

from vpf_gym.config import PAPER_VIEW_WINDOW, CameraConfig, RobotConfig
from vpf_gym.envs.batch_truth import HorizonBatch
from vpf_gym.envs.batch_world import RobotBatch
from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.envs.task import pose_on_path
from vpf_gym.envs.world import DiffDriveRobot
from vpf_gym.paths import make_path
from vpf_gym.vision.camera import Camera


@pytest.mark.parametrize(
    "robot",
    [{}, {"speed_window": 3}, {"encoder_resolution": 0.0}, {"friction": 0.1, "pid_kd": 0.002}],
)
def test_batched_tick_equals_scalar_tick_bit_for_bit(robot):
    """One model, two speeds of code: robot i of a RobotBatch and a DiffDriveRobot with
    the same references follow the same trajectory exactly, slipping tyres included."""
    cfg = RobotConfig(**robot)
    num, rng = 5, np.random.default_rng(1)
    batch = RobotBatch(num, cfg)
    singles = [DiffDriveRobot(cfg) for _ in range(num)]
    for i, single in enumerate(singles):
        pose = rng.uniform(-1.0, 1.0, 3)
        batch.reset(i, *pose)
        single.reset(*pose)
    for tick in range(400):
        if tick % 20 == 0:
            refs = rng.uniform(-16.0, 16.0, (2, num))  # beyond the limit: clipped
            batch.set_wheel_refs(refs)
            for i, single in enumerate(singles):
                single.set_wheel_refs(*refs[:, i])
        batch.tick()
        for single in singles:
            single._step_tick()
    poses = batch.poses()
    for i, single in enumerate(singles):
        assert tuple(poses[i]) == single.pose
        assert tuple(batch.wheel_speeds[:, i]) == single.wheel_speeds
        assert tuple(batch.tacho_counts[:, i]) == single.tacho_counts
        assert tuple(batch.measured_angles[:, i]) == single.measured_angles
        assert tuple(batch._integral[:, i]) == single._integral
    assert np.abs(batch.wheel_speeds).max() > 1.0  # the robots did move


def test_batched_ground_truth_matches_horizon_truth():
    """HorizonBatch finds the same P_r as the scalar ground truth on mixed paths,
    self-crossing and out-of-view poses included."""
    camera = Camera.from_config(CameraConfig())
    rng = np.random.default_rng(0)
    paths = [make_path("random", rng, {}) for _ in range(4)]
    paths += [make_path(name, rng, {}) for name in ("figure_eight", "paper", "circle")]
    num = 32
    batch = HorizonBatch(num, camera, PAPER_VIEW_WINDOW)
    visible = 0
    for _ in range(8):
        poses = []
        for i in range(num):
            path = paths[rng.integers(len(paths))]
            batch.set_path(i, path)
            s = rng.uniform(0.0, path.length)
            poses.append(
                pose_on_path(path, s, camera.H, rng.uniform(-0.15, 0.15), rng.uniform(-1, 1))
            )
        poses_arr = np.array(poses)
        out = batch.compute(poses_arr)
        for i in range(num):
            truth = horizon_truth(batch.paths[i], poses[i], camera, PAPER_VIEW_WINDOW)
            assert out["visible"][i] == truth["visible"]
            for key in ("Z", "theta_r", "curvature", "s"):
                assert out[key][i] == pytest.approx(truth[key], abs=1e-9)
            visible += int(truth["visible"])
    assert 0 < visible < 8 * num  # both cases were exercised
