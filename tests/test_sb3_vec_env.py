"""The SB3 adapter of a Gymnasium VectorEnv against SB3's own DummyVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.rl.sb3_vec_env import GymnasiumVecEnv


def _actions(obs, k):
    """Follow the path on the true state (obs_type 'state'), turn hard now and then."""
    if 30 <= k < 40:
        return np.ones((len(obs), 1), np.float32)
    return np.clip(-8.0 * obs[:, :1] - 2.0 * obs[:, 1:2], -1, 1).astype(np.float32)


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync"])
def test_adapter_matches_dummy_vec_env(mode):
    """Same obs, rewards and dones, terminal_observation and TimeLimit.truncated as
    DummyVecEnv over gym.make on the same seeds and actions, with terminations (path
    lost) and truncations (time limit) both happening."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = {"obs_type": "state", "max_episode_steps": 25}
    num, seed = 3, 7
    ours = GymnasiumVecEnv(
        gym.make_vec("VisualPathFollow-v1", num_envs=num, vectorization_mode=mode, **kwargs)
    )
    ref = DummyVecEnv([lambda: gym.make("VisualPathFollow-v1", **kwargs) for _ in range(num)])
    ours.seed(seed)
    ref.seed(seed)
    obs, ref_obs = ours.reset(), ref.reset()
    np.testing.assert_array_equal(obs, ref_obs)
    ends = {"terminated": 0, "truncated": 0}
    for k in range(90):
        action = _actions(obs, k)
        obs, rewards, dones, infos = ours.step(action)
        ref_obs, ref_rewards, ref_dones, ref_infos = ref.step(action)
        np.testing.assert_allclose(obs, ref_obs, atol=1e-6)
        np.testing.assert_allclose(rewards, ref_rewards, atol=1e-5)
        np.testing.assert_array_equal(dones, ref_dones)
        for info, ref_info in zip(infos, ref_infos, strict=True):
            assert info["TimeLimit.truncated"] == ref_info["TimeLimit.truncated"]
            assert ("terminal_observation" in info) == ("terminal_observation" in ref_info)
            if "terminal_observation" in info:
                np.testing.assert_allclose(
                    info["terminal_observation"], ref_info["terminal_observation"], atol=1e-6
                )
                ends["truncated" if info["TimeLimit.truncated"] else "terminated"] += 1
            assert info["is_success"] == ref_info["is_success"]
    assert ends["terminated"] >= 1 and ends["truncated"] >= 1
    ours.close()
    ref.close()


def test_adapter_trains_ppo_and_rejects_same_step_autoreset():
    from gymnasium.vector import AutoresetMode
    from stable_baselines3 import PPO

    venv = GymnasiumVecEnv(gym.make_vec("VisualPathFollow-v1", num_envs=4, obs_type="state"))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert model.num_timesteps == 64
    sync = gym.make_vec(
        "VisualPathFollow-v1",
        num_envs=2,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        obs_type="state",
    )
    with pytest.raises(ValueError, match="NEXT_STEP"):
        GymnasiumVecEnv(sync)


def test_adapter_passes_the_vector_envs_frames_to_sb3():
    venv = GymnasiumVecEnv(
        gym.make_vec("VisualPathFollow-v1", num_envs=2, obs_type="state", render_mode="rgb_array")
    )
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and all(f.ndim == 3 and f.dtype == np.uint8 for f in frames)
    tiled = venv.render()  # SB3 tiles the frames of all sub-envs into one picture
    assert tiled.ndim == 3 and tiled.shape[1] >= frames[0].shape[1]
    plain = GymnasiumVecEnv(gym.make_vec("VisualPathFollow-v1", num_envs=2, obs_type="state"))
    assert plain.render_mode is None and plain.get_images() == [None, None]
    venv.close()
    plain.close()
