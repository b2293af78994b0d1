"""Tests of vpf_gym.vision.features: known geometry, signs, visibility, errors, env truth."""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.config import PAPER_VIEW_WINDOW
from vpf_gym.paths import circle_path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import FeatureExtractor, PathFeatures, extract
from vpf_gym.vision.synthetic import arc_points, line_points, render_polyline

CAM = Camera.from_config()
H = CAM.H

# Tolerances on clean synthetic images (the benchmark reports the distributions).
TOL_Z = 0.5e-3  # [m]
TOL_TH = 0.005  # [rad]
TOL_C = 0.1  # [1/m]


def render(points: np.ndarray, **kw) -> np.ndarray:
    return render_polyline(CAM, points, **kw)


# ----------------------------------------------------------------- known geometry
@pytest.mark.parametrize(
    ("z", "theta"), [(0.0, 0.0), (0.03, 0.2), (-0.05, -0.3), (0.08, -0.5), (-0.12, 0.4), (0.0, 0.7)]
)
def test_straight_line_at_known_offset_and_angle(z, theta):
    # window=None: the geometry over the whole image, beyond the paper's window too.
    f = extract(render(line_points(z, theta, H=H)), CAM, window=None)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(z, abs=TOL_Z)
    assert f.theta_r == pytest.approx(theta, abs=TOL_TH)
    assert abs(f.curvature) < TOL_C


@pytest.mark.parametrize(
    ("z", "theta", "c"),
    [(0.0, 0.0, 1.0), (0.02, 0.1, -2.0), (0.05, 0.5, 2.5), (-0.1, 0.2, 1.0), (-0.04, -0.4, -1.5)],
)
def test_circle_of_known_radius(z, theta, c):
    img = render(arc_points(z, theta, c, H=H))
    # window=None: Z = -0.1 sits on the window's edge, and this is about the geometry.
    f = extract(img, CAM, window=None)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(z, abs=TOL_Z)
    assert f.theta_r == pytest.approx(theta, abs=TOL_TH)
    assert f.curvature == pytest.approx(c, abs=TOL_C)
    paper = extract(img, CAM, method="three_point", window=None)
    assert paper.visible
    assert paper.Z == pytest.approx(z, abs=1e-3)
    assert paper.theta_r == pytest.approx(theta, abs=0.02)
    assert paper.curvature == pytest.approx(c, abs=0.3)


def test_sign_conventions_on_hand_built_geometry():
    """Independent of the synthetic helpers: points written out in {R}."""
    # Path on the right (y < 0) heading towards the right (y decreasing with x).
    x = np.linspace(0.0, 0.8, 200)
    right = np.column_stack([x, -0.03 - (x - H) * math.tan(0.2)])
    f = extract(render(right), CAM)
    assert f.Z == pytest.approx(0.03, abs=TOL_Z) and f.Z > 0
    assert f.theta_r == pytest.approx(0.2, abs=TOL_TH) and f.theta_r > 0
    # Heading +x at (H, 0), bending left: the centre of the circle is at (H, R).
    r = 0.5
    phi = np.linspace(-0.6, 1.0, 400)
    left = np.column_stack([H + r * np.sin(phi), r - r * np.cos(phi)])
    f = extract(render(left), CAM)
    assert f.curvature == pytest.approx(1 / r, abs=TOL_C) and f.curvature > 0
    assert f.Z == pytest.approx(0.0, abs=TOL_Z)
    assert f.theta_r == pytest.approx(0.0, abs=TOL_TH)


def test_points_are_on_the_path_and_ordered_away_from_the_robot():
    f = extract(render(arc_points(0.02, 0.1, 1.5, H=H)), CAM)
    assert f.points.ndim == 2 and f.points.shape[1] == 2 and len(f.points) >= 20
    # Distance of every point to the true circle (centre left of the tangent).
    psi0 = -0.1
    centre = np.array([H, -0.02]) + np.array([-math.sin(psi0), math.cos(psi0)]) / 1.5
    dist = np.abs(np.hypot(*(f.points - centre).T) - 1 / 1.5)
    assert dist.max() < 2e-3
    assert np.all(np.diff(f.points[:, 0]) > 0)
    assert 0.0 <= f.confidence <= 1.0 and f.confidence > 0.5


def test_lookahead_on_a_circle_and_where_the_path_ends():
    f = extract(render(arc_points(0.0, 0.0, -1.2, H=H)), CAM, lookahead=3, lookahead_step=0.05)
    np.testing.assert_allclose(f.lookahead_s, [0.05, 0.10, 0.15])
    np.testing.assert_allclose(f.lookahead_curvature, -1.2, atol=0.15)
    # The tape ends 0.08 m beyond the horizon: samples past the end are NaN.
    pts = line_points(0.0, 0.0, H=H)
    f = extract(render(pts[pts[:, 0] < H + 0.08]), CAM, lookahead=4, lookahead_step=0.05)
    assert f.visible
    assert np.isnan(f.lookahead_curvature[-1])
    assert f.lookahead_curvature.shape == (4,)


# ----------------------------------------------------------------- the paper's rule, clutter
def test_two_crossings_take_the_one_closest_to_the_robot_axis():
    # y = +0.085 is 3.5 cm from the image centre (the camera is 5 cm left of the axis)
    # but 8.5 cm from the axis; y = -0.04 is 9 cm from the image centre, 4 cm from it.
    img = render(line_points(-0.085, 0.0, H=H), extra=[line_points(0.04, 0.0, H=H)])
    f = extract(img, CAM)
    assert f.Z == pytest.approx(0.04, abs=TOL_Z)


def test_hairpin_crossing_twice_in_one_component():
    r, yc = 0.05, -0.02
    leg1 = np.column_stack([np.linspace(0.05, 0.38, 100), np.full(100, yc + r)])
    phi = np.linspace(0, math.pi, 100)
    turn = np.column_stack([0.38 + r * np.sin(phi), yc + r * np.cos(phi)])
    leg2 = leg1[::-1] - [0.0, 2 * r]
    f = extract(render(np.vstack([leg1, turn, leg2])), CAM)
    assert f.visible
    assert f.Z == pytest.approx(-(yc + r), abs=TOL_Z)  # y = +0.03, nearer than -0.07
    assert f.theta_r == pytest.approx(0.0, abs=TOL_TH)


def test_stray_blobs_and_a_gap_do_not_move_the_estimate():
    base = extract(render(arc_points(0.03, 0.15, 0.8, H=H)), CAM)
    blobs = [
        np.array([[H, 0.0], [H + 0.004, 0.0]]),  # a dot on the horizon, nearer the axis
        np.array([[0.2, 0.08], [0.21, 0.09]]),  # a short mark beside the tape
        np.array([[0.35, -0.05], [0.36, -0.055]]),
    ]  # a mark touching the tape
    f = extract(render(arc_points(0.03, 0.15, 0.8, H=H), extra=blobs, line_width=0.019), CAM)
    assert f.visible
    assert f.Z == pytest.approx(base.Z, abs=0.5e-3)
    assert f.theta_r == pytest.approx(base.theta_r, abs=0.01)
    assert f.curvature == pytest.approx(base.curvature, abs=0.2)
    # A 2 cm gap in the tape right at the horizon is bridged by the fit.
    pts = line_points(0.02, 0.1, H=H)
    gap = np.abs(pts[:, 0] - H) < 0.01
    img = render(pts[pts[:, 0] < H - 0.01], extra=[pts[pts[:, 0] > H + 0.01]])
    assert gap.any()
    f = extract(img, CAM)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(0.02, abs=1e-3)
    assert f.theta_r == pytest.approx(0.1, abs=0.01)


def test_line_running_out_of_the_side_of_the_image():
    # Tape near the right border: partly cut off on the rows below the horizon.
    f = extract(render(line_points(0.095, 0.4, H=H)), CAM)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(0.095, abs=1e-3)
    assert f.theta_r == pytest.approx(0.4, abs=0.02)


# ----------------------------------------------------------------- not visible
def _invisible(f: PathFeatures) -> bool:
    return (
        not f.visible
        and f.confidence == 0.0
        and len(f.points) == 0
        and all(math.isnan(v) for v in (f.Z, f.theta_r, f.curvature))
        and f.reason != ""
    )


@pytest.mark.parametrize("name", ["blank", "dark", "noise", "side", "short", "across"])
def test_not_visible_says_so(name):
    rng = np.random.default_rng(1)
    if name == "blank":
        img = np.full((96, 128), 200, np.uint8)
    elif name == "dark":
        img = np.zeros((96, 128, 3), np.uint8)
    elif name == "noise":
        img = np.clip(rng.normal(150, 20, (96, 128)), 0, 255).astype(np.uint8)
    elif name == "side":  # only in the bottom-left corner, never reaching the horizon
        img = render(np.array([[0.1, 0.1], [0.22, 0.2]]))
    elif name == "short":  # the tape ends 5 cm before the horizon
        pts = line_points(0.0, 0.0, H=H)
        img = render(pts[pts[:, 0] < H - 0.05])
    else:  # tape along a row below the horizon: crosses no horizon point
        img = render(np.array([[0.18, 0.4], [0.18, -0.4]]))
    f = extract(img, CAM, lookahead=2)
    assert _invisible(f), f
    assert f.lookahead_curvature.shape == (2,) and np.all(np.isnan(f.lookahead_curvature))


# ----------------------------------------------------------------- the calibrated window
def test_paper_window_is_the_default():
    assert PAPER_VIEW_WINDOW == (0.1, 0.8)
    assert FeatureExtractor(CAM).view_window == PAPER_VIEW_WINDOW
    assert FeatureExtractor(CAM, view_window=None).view_window is None


@pytest.mark.parametrize("method", ["lsq", "three_point"])
def test_inside_the_paper_window_is_visible(method):
    f = extract(render(line_points(0.09, 0.0, H=H)), CAM, method=method)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(0.09, abs=1e-3)
    f = extract(render(line_points(-0.09, -0.75, H=H)), CAM, method=method)
    assert f.visible, f.reason
    assert f.theta_r == pytest.approx(-0.75, abs=0.02)


@pytest.mark.parametrize("method", ["lsq", "three_point"])
@pytest.mark.parametrize(
    ("z", "theta", "says"),
    [(-0.12, 0.0, "Z = -0.120 m"), (0.0, 0.85, "theta_r = +0.850 rad"), (-0.05, -0.85, "-0.850")],
)
def test_outside_the_paper_window_is_not_visible(method, z, theta, says):
    img = render(line_points(z, theta, H=H))
    f = extract(img, CAM, lookahead=2, method=method)
    assert _invisible(f), f
    assert "outside the calibrated window" in f.reason and says in f.reason, f.reason
    assert f.lookahead_curvature.shape == (2,) and np.all(np.isnan(f.lookahead_curvature))
    # The image itself still sees these: window=None measures them (today's behaviour).
    g = extract(img, CAM, window=None, method=method)
    assert g.visible, g.reason
    assert g.Z == pytest.approx(z, abs=1e-3)
    assert g.theta_r == pytest.approx(theta, abs=0.01)


def test_z_beyond_the_window_on_the_right_is_not_visible():
    # Z = 0.12 m is past both the window and the right edge of the view (Z ~ 0.104 m).
    f = extract(render(line_points(0.12, 0.0, H=H)), CAM)
    assert _invisible(f), f
    assert not extract(render(line_points(0.12, 0.0, H=H)), CAM, window=None).visible


def test_window_does_not_leak_between_calls():
    img = render(line_points(-0.12, 0.3, H=H))
    assert not extract(img, CAM).visible
    assert extract(img, CAM, window=None).visible
    assert not extract(img, CAM).visible  # the default window again, not the cached None
    assert extract(img, CAM, window=(0.15, 1.0)).visible
    assert not extract(img, CAM, window=[0.11, 1.0]).visible
    f = extract(img, CAM, window=(0.13, 0.25))
    assert not f.visible and "theta_r = +0.300 rad" in f.reason and "0.25 rad" in f.reason
    assert FeatureExtractor(CAM, view_window=None)(img).visible
    assert not FeatureExtractor(CAM)(img).visible


@pytest.mark.parametrize("bad", [(0.1,), (0.0, 0.8), (0.1, -1.0), (0.1, math.nan), 0.1, "ab"])
def test_bad_window_raises(bad):
    img = render(line_points(0.0, 0.0, H=H))
    with pytest.raises(ValueError, match=r"extract\.window"):
        extract(img, CAM, window=bad)
    with pytest.raises(ValueError, match=r"FeatureExtractor\.view_window"):
        FeatureExtractor(CAM, view_window=bad)


# ----------------------------------------------------------------- robustness
def test_brightness_contrast_and_noise():
    img = render(arc_points(-0.03, -0.2, 1.0, H=H)).astype(np.float32)
    rng = np.random.default_rng(0)
    for gain, bias, sigma in [
        (0.4, 60.0, 0.0),
        (1.2, -40.0, 0.0),
        (1.0, 0.0, 10.0),
        (0.5, 30.0, 6.0),
    ]:
        out = np.clip((img - 128) * gain + 128 + bias + rng.normal(0, sigma, img.shape), 0, 255)
        f = extract(out.astype(np.uint8), CAM)
        assert f.visible, (gain, bias, sigma, f.reason)
        assert f.Z == pytest.approx(-0.03, abs=1e-3)
        assert f.theta_r == pytest.approx(-0.2, abs=0.01)
        assert f.curvature == pytest.approx(1.0, abs=0.35)


def test_uneven_light_with_adaptive_threshold():
    img = render(line_points(0.01, 0.1, H=H)).astype(np.float32)
    ramp = np.linspace(0.45, 1.15, 128)[None, :]  # a strong left-to-right light gradient
    img = np.clip(img * ramp, 0, 255).astype(np.uint8)
    f = FeatureExtractor(CAM, threshold="adaptive")(img)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(0.01, abs=1e-3)


def test_other_image_size_and_channel_layouts_agree():
    cam = CAM.resized(64, 48)
    img = render_polyline(cam, arc_points(0.02, 0.2, 1.0, H=cam.H))
    f = extract(img, cam)
    assert f.visible and f.Z == pytest.approx(0.02, abs=1.5e-3)
    big = render(arc_points(0.02, 0.2, 1.0, H=H))
    a = extract(big, CAM).as_array()
    np.testing.assert_array_equal(extract(big[:, :, None], CAM).as_array(), a)
    rgb = cv2.cvtColor(big, cv2.COLOR_GRAY2RGB)
    np.testing.assert_allclose(extract(rgb, CAM).as_array(), a, atol=1e-12)


# ----------------------------------------------------------------- bad input
def test_bad_input_raises_clear_errors():
    img = np.full((96, 128), 200, np.uint8)
    with pytest.raises(TypeError, match="uint8"):
        extract(img.astype(np.float32), CAM)
    with pytest.raises(TypeError, match="numpy array"):
        extract(img.tolist(), CAM)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="HxWx3"):
        extract(np.zeros((96, 128, 4), np.uint8), CAM)
    with pytest.raises(ValueError, match="camera is 96x128"):
        extract(np.zeros((48, 64), np.uint8), CAM)
    with pytest.raises(TypeError, match="Camera"):
        extract(img, "camera")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="method"):
        extract(img, CAM, method="ransac")
    with pytest.raises(ValueError, match="lookahead"):
        extract(img, CAM, lookahead=-1)
    with pytest.raises(ValueError, match="threshold"):
        FeatureExtractor(CAM, threshold="manual")
    with pytest.raises(ValueError, match="window"):
        FeatureExtractor(CAM, window=5.0)


# ----------------------------------------------------------------- env ground truth
@pytest.mark.parametrize("obs_type", ["rgb", "gray"])
def test_features_agree_with_env_ground_truth_on_a_circle(obs_type):
    env = gym.make(
        "VisualPathFollow-v1",
        obs_type=obs_type,
        path=circle_path(0.6, turns=1),
        start_offset=0.03,
        start_heading=0.2,
    )
    obs, info = env.reset(seed=0)
    cam = env.unwrapped.camera
    for k in range(8):
        f = extract(obs, cam)
        assert f.visible == info["path_visible"], (k, f.reason)
        assert f.Z == pytest.approx(info["Z"], abs=1e-3)
        assert f.theta_r == pytest.approx(info["theta_r"], abs=0.01)
        assert f.curvature == pytest.approx(info["curvature"], abs=0.25)
        # Steer with the truth (the test is about the features): eq 40 plus feedback.
        v, c = 0.1, info["curvature"]
        omega = (
            c * v / (math.cos(info["theta_r"]) - c * info["Z"])
            - 2.0 * info["Z"]
            - 1.0 * info["theta_r"]
        )
        obs, _, terminated, _, info = env.step(np.array([omega / 2.0], np.float32))
        assert not terminated
    env.close()


def test_features_agree_with_env_ground_truth_on_random_paths():
    env = gym.make(
        "VisualPathFollow-v1",
        obs_type="rgb",
        path="random",
        path_options={"max_curvature": 2.0, "length": 3.0, "lead": 0.1},
    )
    u = env.unwrapped
    rng = np.random.default_rng(3)
    errs = []
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(10):
            s = rng.uniform(0.15, u.path.length - 0.4)
            z, th = rng.uniform(-0.08, 0.08), rng.uniform(-0.5, 0.5)
            obs, info = u.place(s, z, th)
            f = extract(obs, u.camera)
            assert f.visible == info["path_visible"]
            errs.append(np.abs(f.as_array() - [info["Z"], info["theta_r"], info["curvature"]]))
    med = np.median(errs, axis=0)
    assert med[0] < 1e-3 and med[1] < 0.01 and med[2] < 0.1, med
    env.close()
