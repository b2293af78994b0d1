"""The webcam's image formation (vpf_gym.envs.webcam, WebcamConfig) and its env wiring."""

import math

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg

import vpf_gym  # noqa: F401
from vpf_gym.config import CameraConfig, RandomizationConfig, WebcamConfig
from vpf_gym.envs.webcam import (
    Webcam,
    _lens_maps,
    _oscillator_transition,
    mounted_homography,
    pose_before,
)
from vpf_gym.paths import make_path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import extract
from vpf_gym.vision.tape_render import TapeScene, render

PATH = make_path("paper")
TAPE = TapeScene.from_path(PATH, 0.019)
POSE = np.array([PATH.xy[30, 0] - 0.2, PATH.xy[30, 1], 0.1])
CAMERA = Camera.from_config(CameraConfig())


def test_a_webcam_with_nothing_set_is_the_ideal_camera():
    assert not WebcamConfig().enabled
    cam = Webcam(WebcamConfig(), CameraConfig(), 0.2)
    image = cam.image(TAPE, POSE, 0.2, 1.0, np.random.default_rng(0), False)
    assert np.array_equal(image, render(TAPE, POSE, CAMERA))


def test_a_still_rolling_shutter_draws_the_image_of_a_global_one():
    cam = Webcam(WebcamConfig(readout=0.03, shutter_bands=7), CameraConfig(), 0.2)
    image = cam.image(TAPE, POSE, 0.0, 0.0, np.random.default_rng(0), False)
    whole = render(TAPE, POSE, CAMERA)
    # bands of rows at the same pose: the same image, but for the whole image's last
    # rows past its floor grid's last node, which it extrapolates and a band interpolates
    assert np.array_equal(image[:92], whole[:92])
    assert np.abs(image.astype(int) - whole).max() <= 8


def test_a_turning_rolling_shutter_bends_the_tape_and_the_curvature_estimate():
    """Rows read later see the robot turned further: a straight tape looks curved."""
    line = make_path("line")
    tape = TapeScene.from_path(line, 0.019, texture_std=0)
    pose = np.array([0.3, 0.0, 0.0])
    still = Webcam(WebcamConfig(), CameraConfig(), 0.2)
    rolling = Webcam(WebcamConfig(readout=0.03, shutter_bands=12), CameraConfig(), 0.2)
    rng = np.random.default_rng(0)
    c_still = extract(still.image(tape, pose, 0.2, 2.0, rng, False), CAMERA).curvature
    c_rolling = extract(rolling.image(tape, pose, 0.2, 2.0, rng, False), CAMERA).curvature
    assert abs(c_still) < 0.05
    assert abs(c_rolling) > 4 * max(abs(c_still), 0.02)


def test_the_pose_before_is_on_the_unicycle_arc():
    pose = np.array([1.0, 2.0, 0.3])
    v, omega, age = 0.2, 1.5, 0.1
    before = pose_before(pose, v, omega, age)
    # integrating forward from `before` over `age` returns to `pose`
    x, y, th = before
    n = 10000
    for _ in range(n):
        x += v * math.cos(th) * age / n
        y += v * math.sin(th) * age / n
        th += omega * age / n
    assert np.allclose([x, y, th], pose, atol=1e-5)
    assert np.allclose(
        pose_before(pose, v, 0.0, age),
        [1.0 - 0.02 * math.cos(0.3), 2.0 - 0.02 * math.sin(0.3), 0.3],
    )


def test_the_mounted_homography_is_the_configured_camera_turned():
    cfg = CameraConfig()
    assert np.allclose(
        Camera(128, 96, mounted_homography(cfg, 0, 0, 0)).homography, CAMERA.homography
    )
    pitched = Camera(128, 96, mounted_homography(cfg, 0.05, 0.0, 0.0))
    assert np.allclose(
        pitched.homography, Camera.from_config(cfg.replace(tilt=cfg.tilt + 0.05)).homography
    )
    # a pitch down brings the horizon line nearer; a roll turns the image about its centre
    assert pitched.H < CAMERA.H
    rolled = Camera(128, 96, mounted_homography(cfg, 0.0, 0.1, 0.0))
    centre = CAMERA.image_to_ground(np.array([[63.5, 47.5]]))
    assert np.allclose(rolled.ground_to_image(centre), [[63.5, 47.5]], atol=1e-6)


def test_the_mast_transition_is_the_matrix_exponential():
    wn, zeta, dt = 2 * math.pi * 6.0, 0.1, 0.2
    a = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    assert np.allclose(_oscillator_transition(wn, zeta, dt), scipy.linalg.expm(a * dt), atol=1e-12)
    assert np.allclose(_oscillator_transition(wn, zeta, -dt), scipy.linalg.expm(-a * dt), atol=1e-9)


def test_the_mast_shakes_with_the_floor_as_its_law_says_and_leans_into_turns():
    cfg = WebcamConfig(roughness=0.02, mast_frequency=6.0, mast_damping=0.1)
    for v in (0.05, 0.2):
        cam = Webcam(cfg, CameraConfig(), 0.2)
        rng = np.random.default_rng(1)
        angles = []
        for _ in range(4000):
            cam.advance(v, 0.0, rng)
            angles.append(cam.mast[:, 0].copy())
        std = np.std(angles, axis=0)
        assert np.allclose(std, 0.02 * math.sqrt(v), rtol=0.08), (v, std)
    lean = Webcam(WebcamConfig(mast_lean=0.02), CameraConfig(), 0.2)
    for _ in range(30):  # a steady left turn at 0.2 m/s, 1 rad/s: rest at 0.02 * 0.2
        lean.advance(0.2, 1.0, np.random.default_rng(0))
    assert lean.mast[1, 0] == pytest.approx(0.004, rel=1e-3)
    assert lean.mast[0, 0] == pytest.approx(0.0, abs=1e-6)


def test_the_lens_maps_bend_lines_and_grow_the_canvas():
    assert _lens_maps(CameraConfig(), 0.0) == (0, None)
    margin, (mu, mv) = _lens_maps(CameraConfig(), -0.1)
    assert 2 <= margin <= 20 and mu.shape == (96, 128)
    # barrel: a corner of the image sees further out than it would undistorted
    assert mu[0, 0] < margin and mv[0, 0] < margin
    assert mu[48, 64] == pytest.approx(64 + margin, abs=0.6)


def test_the_noise_follows_the_runs_exposure():
    cfg = WebcamConfig(noise=4.0, exposure=0.02)
    cam = Webcam(cfg, CameraConfig(), 0.2)
    flat = TapeScene.from_path(make_path("line"), 0.019, texture_std=0)
    away = np.array([-5.0, 5.0, 0.0])  # nothing of the tape in view
    clean = render(flat, away, CAMERA).astype(float)
    noisy = cam.image(flat, away, 0.0, 0.0, np.random.default_rng(0), False) - clean
    assert np.std(noisy) == pytest.approx(4.0, rel=0.05)
    cam.exposure = 0.005  # a darker room: 4 x the gain, 2 x the noise
    noisy = cam.image(flat, away, 0.0, 0.0, np.random.default_rng(0), False) - clean
    assert np.std(noisy) == pytest.approx(8.0, rel=0.05)


def test_each_run_draws_its_mount_and_exposure_from_its_seed():
    rnd = RandomizationConfig(mount_pitch=0.02, mount_roll=0.01, mount_height=0.003, exposure=0.5)
    kwargs = {"webcam": {"exposure": 0.02, "noise": 1.0}, "randomization": rnd}
    env = gym.make("VisualPathFollow-v1", **kwargs)
    draws = []
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        cam = env.unwrapped.scene.webcam
        draws.append((*cam.mount, cam.exposure))
    assert draws[0] == draws[2] and draws[0] != draws[1]
    pitch, roll, height, exposure = draws[1]
    assert abs(pitch) <= 0.02 and abs(roll) <= 0.01 and abs(height) <= 0.003
    assert 0.01 <= exposure <= 0.03


def test_the_env_with_a_webcam_is_seeded_and_the_vector_env_agrees():
    kwargs = {
        "obs_type": "gray",
        "webcam": {
            "exposure": 0.02,
            "lag": 0.05,
            "readout": 0.03,
            "noise": 2.0,
            "distortion": -0.08,
            "mast_lean": 0.02,
            "roughness": 0.02,
        },
        "randomization": {"mount_pitch": 0.02},
        "speed": 0.2,
    }
    runs = []
    for _ in range(2):
        env = gym.make("VisualPathFollow-v1", **kwargs)
        obs, _ = env.reset(seed=3)
        frames = [obs]
        for _ in range(5):
            frames.append(env.step(np.array([0.1], np.float32))[0])
        runs.append(np.stack(frames))
    assert np.array_equal(runs[0], runs[1])
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=2, **kwargs)
    obs, _ = vec.reset(seed=2)
    frames = [obs[1]]
    for _ in range(5):
        frames.append(vec.step(np.full((2, 1), 0.1, np.float32))[0][1])
    assert np.array_equal(np.stack(frames), runs[0])


def test_bad_webcam_settings_name_the_field_and_the_range():
    with pytest.raises(ValueError, match=r"WebcamConfig.exposure must be in \[0.0, 0.2\] s"):
        WebcamConfig(exposure=0.5)
    with pytest.raises(ValueError, match=r"WebcamConfig\.shutter_bands must be an int in"):
        WebcamConfig(shutter_bands=0)
    with pytest.raises(TypeError, match="unknown WebcamConfig key"):
        gym.make("VisualPathFollow-v1", webcam={"exposre": 0.01})
