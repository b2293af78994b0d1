"""Recordings: every frame with state, action and timings; replay as a camera."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents.baselines import PIDController
from vpf_gym.real.camera_source import CameraError
from vpf_gym.real.recording import Recorder, Recording
from vpf_gym.real.robot_env import RealRobotEnv


def test_recorder_keeps_every_frame_state_and_action(tmp_path):
    file = tmp_path / "sim.npz"
    env = Recorder(gym.make("VisualPathFollow-v1", path="line"), file)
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
    assert rec.meta["env_id"] == "VisualPathFollow-v1" and rec.meta["dt"] == 0.2
    assert rec.camera.width == 128 and np.allclose(
        rec.camera.homography, env.unwrapped.camera.homography
    )


def test_bad_recording_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"\.npz"):
        Recorder(gym.make("VisualPathFollow-v1"), tmp_path / "run.mp4")
    with pytest.raises(ValueError, match="does not exist"):
        Recorder(gym.make("VisualPathFollow-v1"), tmp_path / "no" / "run.npz")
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


def test_a_calibrated_recording_replays_its_estimates_odometry_and_actions(tmp_path):
    """A run through a non-default calibration, replayed: the replay uses the recorded
    camera model, and an agent that reads v and omega from the features sees the
    recorded odometry, so every estimate, every speed and every action comes back."""
    from vpf_gym.config import CameraConfig
    from vpf_gym.vision.camera import Camera

    calibrated = Camera.from_config(CameraConfig(tilt=0.72, z=0.21))

    def act(obs):  # uses all five features, v and omega included
        z, theta, c, v, omega = (float(x) for x in obs)
        return np.array([np.clip(-6 * z - 1.5 * theta + 0.3 * c + 2 * v - 0.2 * omega, -1, 1)])

    file = tmp_path / "calibrated.npz"
    env = Recorder(
        gym.make(
            "vpf_gym/RealRobot-v0",
            link="sim",
            source="sim",
            calibration=calibrated,
            obs_type="features",
        ),
        file,
    )
    obs, _ = env.reset(seed=0)
    recorded_obs, actions = [obs], []
    for _ in range(8):
        actions.append(act(obs).astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        recorded_obs.append(obs)
        assert not (terminated or truncated)
    env.close()
    rec = Recording(file)
    assert np.allclose(rec.camera.homography, calibrated.homography)
    assert np.any(np.abs(rec.columns["v"][1:]) > 0)  # the robot moved

    replay = gym.make("vpf_gym/RealRobot-v0", link="sim", source=str(file), obs_type="features")
    assert np.allclose(
        replay.get_wrapper_attr("task_spec").camera.homography, rec.camera.homography
    )
    obs, info = replay.reset(seed=0)
    for k in range(8):
        np.testing.assert_array_equal(obs, recorded_obs[k])  # estimates and odometry
        np.testing.assert_array_equal(act(obs).astype(np.float32), actions[k])
        obs, _, _, _, info = replay.step(actions[k])
        assert info["v"] == rec.columns["v"][k + 1] and info["omega"] == rec.columns["omega"][k + 1]
    np.testing.assert_array_equal(obs, recorded_obs[8])
    assert replay.get_wrapper_attr("backend").finished
    _, _, _, truncated, info = replay.step(actions[-1])  # past the last row
    assert truncated and info["fault"] == "camera"
    replay.close()
    with pytest.raises(ValueError, match="replays a recording, which drives no robot"):
        RealRobotEnv(link="ev3:loop://", source=str(file), handle_sigint=False)
