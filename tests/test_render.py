"""Rendering: the single env's frames, and the vector env's (a tuple, frame i the single
env's render of sub-env i); both through ``make_any`` where the test applies to both."""

from __future__ import annotations

import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from vector_views import policy

import vpf_gym  # noqa: F401  (registers the env)


def make(**kwargs):
    return gym.make("VisualPathFollow-v1", **kwargs)


def test_render_rgb_array(make_any):
    env = make_any(path="paper", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.0], np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and max(frame.shape[:2]) == 640
    assert (frame == (220, 60, 40)).all(axis=2).any()  # the robot is drawn


def test_render_human(monkeypatch):
    """Single env only: the vector env refuses render_mode='human' (test_vector_env.py)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # headless on purpose
    human = make(path="line", render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    human.close()


@pytest.mark.parametrize("obs_type", ["rgb", "gray", "features"])
def test_render_draws_nothing_from_np_random(obs_type, make_any):
    # image noise and camera jitter draw from np_random when an image is observed; the
    # render inset must not, or watching an episode would change it (and the next reset)
    randomization = {"image_noise": 8, "camera_jitter": 0.005, "start_offset": 0.02}
    quiet, watched = (
        make_any(
            path="line", obs_type=obs_type, randomization=randomization, render_mode="rgb_array"
        )
        for _ in range(2)
    )
    a, _ = quiet.reset(seed=3)
    b, _ = watched.reset(seed=3)
    assert np.array_equal(a, b)
    for _ in range(3):
        for _ in range(3):
            watched.render()
            watched.unwrapped.camera_image()
        a, *_, info_a = quiet.step(np.array([0.1], np.float32))
        b, *_, info_b = watched.step(np.array([0.1], np.float32))
        assert np.array_equal(a, b)
    if obs_type == "rgb":  # the inset is the image the agent saw, noise included
        assert np.array_equal(watched.unwrapped.camera_image(), b)
    _, info_a = quiet.reset()
    _, info_b = watched.reset()
    assert info_a["Z"] == info_b["Z"] and np.array_equal(info_a["pose"], info_b["pose"])


def human_render_warnings(monkeypatch, sdl_videodriver):
    """Warnings of two human-mode envs run without a display, in one process."""
    from vpf_gym.envs import rendering

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sdl_videodriver is None:
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    else:
        monkeypatch.setenv("SDL_VIDEODRIVER", sdl_videodriver)
    monkeypatch.setattr(rendering, "_warned_no_display", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(2):  # a second env (a new window) in the same process: no repeat
            env = make(path="line", render_mode="human")
            env.reset(seed=0)
            env.step(np.array([0.0], np.float32))
            env.close()
    return [str(w.message) for w in caught if "render_mode" in str(w.message)]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SDL needs X11/Wayland here")
def test_human_render_without_a_display_warns_once(monkeypatch):
    messages = human_render_warnings(monkeypatch, None)  # SDL falls back to "offscreen"
    assert len(messages) == 1, messages
    assert 'no display found (SDL video driver "offscreen")' in messages[0]
    assert "nothing will be shown" in messages[0] and "DISPLAY" in messages[0]
    assert 'render_mode="rgb_array"' in messages[0]


def test_human_render_headless_on_purpose_does_not_warn(monkeypatch):
    assert human_render_warnings(monkeypatch, "dummy") == []


@pytest.mark.parametrize(
    "kwargs",
    [
        {"obs_type": "state", "path": "random", "compute_delay": 0.3},
        {"obs_type": "rgb", "randomization": {"image_noise": 6.0}, "compute_delay": 0.46},
        {"obs_type": "gray", "path": "random"},
    ],
)
def test_render_frame_i_equals_the_single_envs_render(kwargs):
    """render() is Gymnasium's VectorEnv convention (SyncVectorEnv's): a tuple of N
    frames, frame i exactly the single env's render() of sub-env i: after resets,
    steps, dropped frames, episodes ended among them and autoresets; the inset is the
    image the agent saw (noise included), or for ``state`` the noise-free view."""
    num, seed = 3, 5
    kwargs = {**kwargs, "render_mode": "rgb_array"}
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=num, **kwargs)
    singles = [gym.make("VisualPathFollow-v1", **kwargs) for _ in range(num)]
    assert vec.render_mode == "rgb_array" and vec.metadata["render_fps"] == pytest.approx(5.0)
    _, info = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    done, resets, compared = np.zeros(num, dtype=bool), 0, 0
    for k in range(30):
        action = policy(info, k % 24 + 52, num, gains=(2.0, 0.5))  # turns hard at times
        _, _, terminated, truncated, info = vec.step(action)
        for i, env in enumerate(singles):
            if done[i]:
                env.reset()
                resets += 1
            else:
                env.step(action[i])
        done = terminated | truncated
        if k % 6 == 0 or done.any():
            frames = vec.render()
            assert isinstance(frames, tuple) and len(frames) == num
            for i, env in enumerate(singles):
                assert np.array_equal(frames[i], env.render()), (k, i)
            compared += 1
    assert resets >= 2 and compared >= 6
    vec.close()


def test_render_modes_and_errors():
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv

    assert VisualPathFollowVectorEnv.metadata["render_modes"] == ["rgb_array"]
    for mode in ("human", "rgb_array_list"):
        with pytest.raises(ValueError, match=r"render_mode must be None or 'rgb_array'"):
            gym.make_vec("VisualPathFollow-v1", num_envs=2, render_mode=mode)
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=2, obs_type="state")
    vec.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert vec.render() is None
    with pytest.raises(RuntimeError, match=r"camera_images\(\) needs render_mode='rgb_array'"):
        vec.unwrapped.camera_images()
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=2, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"call reset\(\) before render\(\)"):
        vec.render()
    obs, _ = vec.reset(seed=0)
    images = vec.unwrapped.camera_images()
    assert len(images) == 2 and all(np.array_equal(a, b) for a, b in zip(images, obs, strict=True))
    vec.close()
    vec.close()  # closing twice is allowed
