"""The camera image drawn from the path's geometry (``vision.tape_render``).

Known geometry read back by the vision module, agreement with today's raster warp
(``envs.ground.Floor``) on the same poses, batches equal to single images for any
number of threads, the grey image, the mottling, memory and bad input.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vpf_gym.envs.ground import Floor
from vpf_gym.paths import circle_path, make_path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import extract
from vpf_gym.vision.tape_render import (
    FLOOR_RGB,
    SceneBatch,
    TapeScene,
    prepare_batch,
    render,
    render_batch,
)

CAM = Camera.from_config()
H = CAM.H


def _robot_pose_for(z: float, theta: float) -> np.ndarray:
    """A robot pose whose horizon point sees the world x axis (the tape of
    :func:`_line_scene`) at offset Z [m] and relative heading theta_r [rad]."""
    # The path is the x axis heading 0; theta_r = heading - 0; the horizon point
    # P + H x_R - Z y_R must lie on y = 0.
    c, s = math.cos(theta), math.sin(theta)
    y = -(H * s - z * c)
    return np.array([0.5, y, theta])


def _line_scene(**kw) -> TapeScene:
    xs = np.linspace(-1.0, 3.0, 201)
    return TapeScene(np.column_stack([xs, np.zeros_like(xs)]), 0.019, **kw)


@pytest.mark.parametrize(("z", "theta"), [(0.0, 0.0), (0.03, 0.2), (-0.05, -0.3), (0.08, -0.5)])
def test_a_straight_tape_is_seen_where_it_is(z, theta):
    image = render(_line_scene(), _robot_pose_for(z, theta), CAM)
    f = extract(image, CAM)
    assert f.visible, f.reason
    assert f.Z == pytest.approx(z, abs=0.5e-3)
    assert f.theta_r == pytest.approx(theta, abs=0.005)
    assert abs(f.curvature) < 0.1


def test_a_circle_is_seen_with_its_curvature():
    path = circle_path(0.5)  # curvature 2 1/m
    s = 0.4
    (x, y), psi = path.position(s), float(path.heading(s))
    # the robot on the path, looking along it: the horizon point is H ahead
    pose = np.array([x, y, psi])
    f = extract(render(TapeScene.from_path(path, 0.019), pose, CAM), CAM)
    assert f.visible, f.reason
    assert f.curvature == pytest.approx(2.0, abs=0.15)


def _agreement(path, poses, width):
    floor = Floor(path, width, np.random.default_rng(0), texture_std=0.0)
    # the raster rounds the tape to whole 2 mm texels: draw the width it drew
    drawn = max(1, round(width / 0.002)) * 0.002
    scene = TapeScene.from_path(path, drawn, texture_std=0.0)
    diffs, dz, dth = [], [], []
    for pose in poses:
        a = render(scene, pose, CAM)
        b = floor.camera_image(CAM, tuple(pose))
        diffs.append(np.abs(a.astype(int) - b.astype(int)).mean())
        fa, fb = extract(a, CAM), extract(b, CAM)
        assert fa.visible == fb.visible, (pose, fa.reason, fb.reason)
        if fa.visible and fb.visible:
            dz.append(abs(fa.Z - fb.Z))
            dth.append(abs(fa.theta_r - fb.theta_r))
    return np.array(diffs), np.array(dz), np.array(dth)


def test_agrees_with_the_raster_warp_on_the_paper_path():
    path = make_path("paper")
    rng = np.random.default_rng(3)
    poses = []
    for s in rng.uniform(0.2, path.length - 0.6, 30):
        (x, y), psi = path.position(s), float(path.heading(s))
        dz, dth = rng.uniform(-0.03, 0.03), rng.uniform(-0.25, 0.25)  # well inside the view
        n = np.array([-math.sin(psi), math.cos(psi)])
        poses.append(np.array([x + dz * n[0], y + dz * n[1], psi + dth]))
    diffs, dz, dth = _agreement(path, poses, 0.019)
    assert diffs.mean() < 3.0  # grey levels, over all pixels (tape edges only differ)
    assert len(dz) > 20
    assert np.median(dz) < 0.5e-3 and dz.max() < 2e-3
    assert np.median(dth) < 0.01


@pytest.mark.parametrize("gray", [False, True])
def test_batches_equal_single_images_for_any_number_of_threads(gray):
    rng = np.random.default_rng(0)
    scenes = [
        TapeScene.from_path(
            make_path("random", np.random.default_rng(k)), 0.019, texture_std=5.0 * (k % 3), seed=k
        )
        for k in range(5)
    ]
    poses = []
    for k in range(11):
        scene = scenes[k % 5]
        i = rng.integers(0, len(scene.xy) - 1)
        (x, y), (x2, y2) = scene.xy[i], scene.xy[i + 1]
        poses.append([x, y, math.atan2(y2 - y, x2 - x) + rng.uniform(-0.3, 0.3)])
    poses = np.array(poses)
    batch = SceneBatch(11, [scenes[k % 5] for k in range(11)])
    single = np.stack([render(scenes[k % 5], poses[k], CAM, gray=gray) for k in range(11)])
    for threads in (1, 2, 3):
        images = render_batch(batch, poses, CAM, gray=gray, num_threads=threads)
        np.testing.assert_array_equal(images[..., 0] if gray else images, single)
    out = np.zeros((11, CAM.height, CAM.width, 1 if gray else 3), np.uint8)
    assert render_batch(batch, poses, CAM, gray=gray, out=out) is out
    np.testing.assert_array_equal(out[..., 0] if gray else out, single)
    # by_robot: robot k's image into row k of an (N, ...) batch, the other rows untouched
    rows = np.array([7, 2, 9])
    into = np.full_like(out, 5)
    for threads in (1, 2):
        got = render_batch(batch, poses, CAM, gray=gray, out=into, rows=rows, by_robot=True)
        assert got is into
        np.testing.assert_array_equal((into[..., 0] if gray else into)[rows], single[rows])
        assert (np.delete(into, rows, axis=0) == 5).all()
    # prepared now, drawn later (a worker's call): the same images
    into[:] = 5
    drawing = prepare_batch(batch, poses, CAM, gray=gray, out=into, rows=rows, by_robot=True)
    assert (into == 5).all() and drawing() is into
    np.testing.assert_array_equal((into[..., 0] if gray else into)[rows], single[rows])
    assert (single < FLOOR_RGB[0] - 60).any()  # some tape in view


def test_grey_is_opencvs_grey_of_the_colour_image():
    scene = _line_scene(texture_std=8.0, seed=5)
    pose = _robot_pose_for(0.02, 0.1)
    rgb, grey = render(scene, pose, CAM), render(scene, pose, CAM, gray=True)
    np.testing.assert_array_equal(grey, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))


def test_mottling_has_its_strength_is_seeded_and_off_at_zero():
    far = TapeScene(np.array([[50.0, 50.0], [51.0, 50.0]]), 0.019, texture_std=5.0, seed=1)
    pose = np.array([0.3, -0.2, 0.7])
    a = render(far, pose, CAM).astype(float)
    assert 2.0 < a[:, :, 0].std() < 7.0  # grey levels, near the 5 asked for
    np.testing.assert_array_equal(a, render(far, pose, CAM))  # the seed fixes it
    other = TapeScene(far.xy, 0.019, texture_std=5.0, seed=2)
    assert not np.array_equal(a, render(other, pose, CAM))
    # no texture: the bare floor colour everywhere off the tape
    flat = TapeScene(far.xy, 0.019, texture_std=0.0)
    assert (render(flat, pose, CAM) == np.array(FLOOR_RGB, np.uint8)).all()


def test_memory_per_scene_does_not_grow_with_the_floor():
    path = make_path("random", np.random.default_rng(0))
    scene = TapeScene.from_path(path, 0.019)
    assert scene.xy.nbytes < 20_000  # bytes, for a path of several metres
    batch = SceneBatch(64, [scene] * 64)
    assert batch.xy.nbytes / 64 < 2e6
    long = TapeScene.from_path(circle_path(5.0), 0.019)  # 31 m of tape
    assert long.xy.nbytes < 50_000


def test_resampled_centreline_stays_within_a_tenth_of_a_millimetre():
    path = make_path("random", np.random.default_rng(4))
    scene = TapeScene.from_path(path, 0.019)
    a, b = scene.xy[:-1], scene.xy[1:]
    pts = path.xy
    # distance of every path sample to the resampled polyline
    d = np.full(len(pts), np.inf)
    for p0, p1 in zip(a, b, strict=True):
        e = p1 - p0
        t = np.clip(((pts - p0) @ e) / (e @ e), 0, 1)
        d = np.minimum(d, np.hypot(*(pts - p0 - t[:, None] * e).T))
    assert d.max() < 1.5e-4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"xy": np.zeros((1, 2))}, "xy"),
        ({"line_width": 0.0}, "line_width"),
        ({"texture_std": -1.0}, "texture_std"),
        ({"seed": 1.5}, "seed"),
        ({"floor_rgb": (300, 0, 0)}, "floor_rgb"),
    ],
)
def test_bad_scenes_raise(kwargs, match):
    args = {"xy": [*np.zeros((3, 2)), [0, 0], [1, 0], [2, 0]], "line_width": 0.019, **kwargs}
    with pytest.raises(ValueError, match=match):
        TapeScene(**args)


def test_bad_batches_raise():
    scene = _line_scene()
    with pytest.raises(ValueError, match="poses"):
        render_batch([scene], np.zeros((2, 3)), CAM)
    with pytest.raises(ValueError, match="no scene"):
        render_batch(SceneBatch(1), np.zeros((1, 3)), CAM)
    for rows in ([1], [-1], [[0]]):
        with pytest.raises(ValueError, match=r"rows must be indices in \[0, 1\)"):
            render_batch([scene], np.zeros((1, 3)), CAM, rows=rows)
    two = np.array([[0.0, 0.0, 0.0], [0.0, np.inf, 0.0]])
    with pytest.raises(ValueError, match="poses must be finite"):
        render_batch([scene, scene], two, CAM)
    assert render_batch([scene, scene], two, CAM, rows=[0]).shape == (1, 96, 128, 3)
    with pytest.raises(ValueError, match="out"):
        render_batch([scene], np.zeros((1, 3)), CAM, out=np.zeros((1, 96, 128, 3)))
    with pytest.raises(ValueError, match="num_threads"):
        render_batch([scene], np.zeros((1, 3)), CAM, num_threads=0)
    with pytest.raises(ValueError, match="poses must be finite"):  # raised when prepared
        prepare_batch([scene, scene], two, CAM)
    for pose in ((0.0, math.nan, 0.0), (0.0, 0.0, math.inf), (0.0, 0.0), np.zeros((1, 3))):
        for gray in (False, True):
            with pytest.raises(ValueError, match=r"pose must be finite \(x, y, heading\)"):
                render(scene, pose, CAM, gray=gray)


@pytest.mark.parametrize("gray", [False, True])
def test_the_compiled_floor_is_opencvs_resize_of_the_mottle_grid(gray):
    # The mottled floor is upsampled inside the compiled pass where that reproduces
    # cv2.resize (checked per image size); drawing through cv2.resize itself (the
    # fallback) must give the same image to the bit, tape in view or not.
    from vpf_gym.vision import tape_render

    path = make_path("paper")
    scene = TapeScene.from_path(path, 0.019, texture_std=8.0, seed=3)
    tables = tape_render._camera_tables(CAM, tape_render.EDGE)
    through_opencv = (*tables[:4], False)
    rng = np.random.default_rng(1)
    # far from the tape: lattice cells past int32's range, and within it
    poses = [np.array([5e7, -3e7, 0.3]), np.array([-2e4, 1e3, 2.0])]
    for s in rng.uniform(0.2, path.length - 0.6, 8):
        (x, y), psi = path.position(s), float(path.heading(s))
        poses.append(np.array([x + rng.uniform(-0.2, 0.2), y, psi + rng.uniform(-1, 1)]))
    for pose in poses:
        a = np.empty((CAM.height, CAM.width, 1 if gray else 3), np.uint8)
        b = np.empty_like(a)
        tape_render._render_one(scene.xy, len(scene.xy), scene.params(), pose, tables, a)
        tape_render._render_one(scene.xy, len(scene.xy), scene.params(), pose, through_opencv, b)
        np.testing.assert_array_equal(a, b)


def test_the_scene_keeps_every_kth_sample_and_the_last():
    from vpf_gym.vision.tape_render import _every

    xy = np.random.default_rng(0).normal(size=(50, 2))
    for n in (2, 3, 7, 33, 50):
        for k in (1, 2, 3, 8, 49, 60):
            rows = np.unique(np.append(np.arange(0, n, k), n - 1))
            np.testing.assert_array_equal(_every(xy[:n], k), xy[rows])


def test_the_vectorised_lattice_hash_is_the_reference_hash():
    # The floor grid hashes in 32-bit lanes; the lattice coordinates are any int64
    # (negative, past 2^32) and the seed any uint32.
    from vpf_gym.vision.tape_render import _hash_noise, _hash_noise_u32

    rng = np.random.default_rng(2)
    coords = [*rng.integers(-(2**40), 2**40, 300).tolist(), -1, 0, 2**32 - 1, 2**32, -(2**32) - 1]
    for seed in (0, 1, 2**31, 2**32 - 1):
        for ix in coords:
            iy = -ix // 3 + 7
            assert _hash_noise_u32(ix, iy, np.uint32(seed)) == _hash_noise(ix, iy, seed)
        for ix in (-(2**31), -1, 0, 5, 2**31 - 1):  # int32 coordinates, as the floor grid's
            iy = -(ix // 2)
            got = _hash_noise_u32(np.int32(ix), np.int32(iy), np.uint32(seed))
            assert got == _hash_noise(ix, iy, seed)
