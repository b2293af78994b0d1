"""Recordings: every frame with state, action and timings; replay as a camera."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents.baselines import PIDController
from vpf_gym.real.camera_source import CameraError
from vpf_gym.real.recording import Recorder, Recording


def test_recorder_keeps_every_frame_state_and_action(tmp_path):
    file = tmp_path / "sim.npz"
    env = Recorder(gym.make("VisualPathFollow-v0", path="line"), file)
    obs, info = env.reset(seed=0)
    images, zs = [obs], [info["Z"]]
    actions = [np.array([0.3 * (-1) ** k], np.float32) for k in range(6)]
    for a in actions:
        obs, _, _, _, info = env.step(a)
        images.append(obs)
        zs.append(info["Z"])
    env.close()
    rec = Recording(file)
    assert len(rec) == 7 and rec.images.shape == (7, 96, 128, 3)
    assert all(np.array_equal(rec.images[k], images[k]) for k in range(7))  # rgb obs = frame
    assert np.array_equal(rec.columns["Z"], zs)
    assert np.isnan(rec.action[0]).all() and np.allclose(rec.action[1:, 0], [a[0] for a in actions])
    assert np.all(np.diff(rec.columns["wall_time"]) >= 0)
    assert rec.meta["env_id"] == "VisualPathFollow-v0" and rec.meta["dt"] == 0.2
    assert rec.camera.width == 128 and np.allclose(
        rec.camera.homography, env.unwrapped.camera.homography
    )


def test_bad_recording_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"\.npz"):
        Recorder(gym.make("VisualPathFollow-v0"), tmp_path / "run.mp4")
    with pytest.raises(ValueError, match="does not exist"):
        Recorder(gym.make("VisualPathFollow-v0"), tmp_path / "no" / "run.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(CameraError, match="not a vpf_gym recording"):
        Recording(tmp_path / "other.npz")
    with pytest.raises(CameraError, match="cannot read"):
        Recording(tmp_path / "missing.npz")


def test_a_robot_run_replays_frame_for_frame(tmp_path):
    """Record a dry run of the robot stack, replay its frames as the camera: the vision
    estimates and an agent's actions on the replay are those of the run."""
    file = tmp_path / "robot.npz"
    env = Recorder(gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim", obs_type="rgb"), file)
    agent = PIDController.from_env(env)
    obs, info = env.reset(seed=0)
    for _ in range(8):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        assert not (terminated or truncated)
    env.close()
    rec = Recording(file)

    replay = gym.make("vpf_gym/RealRobot-v0", link="sim", source=str(file), obs_type="rgb")
    agent = PIDController.from_env(replay)
    obs, info = replay.reset(seed=0)
    z, theta, actions = [info["Z"]], [info["theta_r"]], []
    for k in range(8):
        assert np.array_equal(obs, rec.images[k])
        action = agent.predict(obs)[0]
        actions.append(action)
        obs, _, _, _, info = replay.step(action)
        z.append(info["Z"])
        theta.append(info["theta_r"])
    assert replay.get_wrapper_attr("backend").finished
    replay.close()
    assert np.array_equal(z, rec.columns["Z"]) and np.array_equal(theta, rec.columns["theta_r"])
    assert np.array_equal(np.array(actions), rec.action[1:])
