"""The compiled vision kernels compute what the OpenCV / NumPy calls they replace compute.

Bit for bit where the old pipeline's arithmetic is integer or ordered (grey conversion,
blur, Otsu, coverage sums in NumPy's pairwise order, 8-connected components); the whole
front end against the NumPy version's stored outputs is ``test_vision_reference.py``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from vision_frames import frames

from vpf_gym.vision import kernels
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import _half_sample
from vpf_gym.vision.row_tables import row_tables
from vpf_gym.vision.tape import coverage_table, gray_levels


@pytest.fixture(scope="module")
def env_frames():
    images, camera = frames()
    return images[::6], camera  # 200 frames: clean, noisy and wild, paper and random


def _random_images(rng, shape, n):
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


@pytest.mark.parametrize("shape", [(96, 128), (48, 64), (7, 5), (2, 3), (1, 6)])
def test_grey_and_blur_equal_opencv(shape):
    rng = np.random.default_rng(0)
    for rgb in _random_images(rng, (*shape, 3), 20):
        want = cv2.GaussianBlur(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), (3, 3), 0)
        np.testing.assert_array_equal(kernels.blurred_gray(rgb), want)
        gray = rgb[:, :, 1].copy()
        np.testing.assert_array_equal(kernels.blurred(gray), cv2.GaussianBlur(gray, (3, 3), 0))


def test_grey_and_blur_equal_opencv_for_every_colour():
    # All 2^24 colours, in rows of 3 equal lines (a colour's grey level enters the
    # blurred pixels around it with the weights 1, 2, 1 in each direction).
    levels = np.arange(256, dtype=np.uint8)
    r, g, b = np.meshgrid(levels, levels, levels, indexing="ij")
    colours = np.stack([r, g, b], -1).reshape(-1, 3)
    for chunk in np.array_split(colours, 64):
        row = chunk[None, :, :]
        image = np.repeat(row, 3, axis=0)
        want = cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), (3, 3), 0)
        np.testing.assert_array_equal(kernels.blurred_gray(image), want)


@pytest.mark.parametrize("n", [1, 2, 7, 96, 128, 127, 481])
def test_half_sample_is_opencvs_nearest_resize(n):
    index = np.arange(n, dtype=np.float32)[None, :]
    want = cv2.resize(index, (max(n // 2, 1), 1), interpolation=cv2.INTER_NEAREST)
    np.testing.assert_array_equal(_half_sample(n), want[0].astype(np.int64))


def test_otsu_threshold_and_class_statistics_equal_opencv(env_frames):
    images, camera = env_frames
    rng = np.random.default_rng(1)
    greys = [kernels.blurred_gray(im) for im in images]
    greys += [cv2.GaussianBlur(im, (5, 5), 0) for im in _random_images(rng, (96, 128), 50)]
    rows, cols = _half_sample(96), _half_sample(128)
    for g in greys:
        small = cv2.resize(g, (64, 48), interpolation=cv2.INTER_NEAREST)
        want, _ = cv2.threshold(small, 0, 1, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        thr = kernels.threshold_and_sums(g, rows, cols)[0]
        assert thr == int(want)
        levels = gray_levels(g, rows, cols)
        mask = (g <= thr).astype(np.uint8)
        if levels is None:
            assert mask.all() or not mask.any()
            continue
        tape, floor, _, share, _ = levels
        (mean0,), _ = cv2.meanStdDev(g, mask=mask)
        assert tape == pytest.approx(mean0[0], abs=1e-12)
        assert share == cv2.countNonZero(mask) / g.size
        assert floor == pytest.approx(g[mask == 0].mean(), abs=1e-9)


@pytest.mark.parametrize("shape", [(96, 128), (480, 640), (5, 3)])
def test_grey_sums_are_exact_integers_at_any_image_size(shape):
    # The sums run in int32 blocks; a 640 x 480 image of white pixels overflows int32
    # if a block were the whole image.
    rng = np.random.default_rng(4)
    rows, cols = np.arange(0, shape[0], 2), np.arange(0, shape[1], 2)
    for g in (rng.integers(0, 256, shape, dtype=np.uint8), np.full(shape, 255, np.uint8)):
        thr, n0, s0, q0, s, q = kernels.threshold_and_sums(g, rows, cols)
        v = g.astype(np.int64).ravel()
        dark = v[v <= thr]
        assert (n0, s0, q0) == (dark.size, dark.sum(), (dark * dark).sum())
        assert (s, q) == (v.sum(), (v * v).sum())


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sums_are_numpys_segment_sums(dtype):
    rng = np.random.default_rng(2)
    for n in range(1, 300):
        a = (rng.random(n + 3) * 10.0 ** rng.integers(-3, 4)).astype(dtype)
        assert kernels._reduce(a, 1, 1 + n) == np.add.reduceat(a, [1, 1 + n])[0]


def _levels(image, camera):
    g = kernels.blurred_gray(image)
    return g, gray_levels(g, _half_sample(camera.height), _half_sample(camera.width))


def test_segments_are_the_rows_dark_runs_in_opencvs_components(env_frames):
    images, camera = env_frames
    for image in images:
        g, levels = _levels(image, camera)
        if levels is None:
            continue
        mask = (g <= levels[4]).astype(np.uint8)
        row, start, end, component = kernels._segments(g, levels[4])
        # the segments are the dark runs of each row, in image order
        padded = np.pad(mask, ((0, 0), (1, 1)))
        edges = np.diff(padded.astype(np.int8), axis=1)
        want_row, want_start = (edges == 1).nonzero()
        np.testing.assert_array_equal(row, want_row)
        np.testing.assert_array_equal(start, want_start)
        np.testing.assert_array_equal(end, (edges == -1).nonzero()[1])
        # the same partition as OpenCV's 8-connected labels
        _, labels = cv2.connectedComponents(mask, connectivity=8)
        pairs = set(zip(component.tolist(), labels[row, start].tolist(), strict=True))
        assert len(pairs) == len(set(component.tolist())) == len(set(labels[row, start].tolist()))


@pytest.mark.parametrize("width", [1, 7, 8, 9, 16, 17, 129])
def test_segments_are_the_dark_runs_at_any_width_and_threshold(width):
    # Runs that touch either border, whole dark rows and rows without a dark pixel, at
    # widths on and off the scan's 8-pixel words.
    rng = np.random.default_rng(width)
    images = [rng.integers(0, 256, (9, width), dtype=np.uint8) for _ in range(4)]
    images.append(np.where(rng.random((9, width)) < 0.5, 0, 255).astype(np.uint8))
    for g in images:
        for thr in (0, 40, 127, 254, 255):
            row, start, end, _ = kernels._segments(g, thr)
            edges = np.diff(np.pad((g <= thr).astype(np.int8), ((0, 0), (1, 1))), axis=1)
            want_row, want_start = (edges == 1).nonzero()
            np.testing.assert_array_equal(row, want_row)
            np.testing.assert_array_equal(start, want_start)
            np.testing.assert_array_equal(end, (edges == -1).nonzero()[1])
        assert kernels._segments(g, -1)[0].size == 0  # no pixel is dark


def _rolled(camera, degrees):
    """The camera turned about its optical axis (a calibration with roll): image rows
    are no longer ground lines x = const, the general back-projection runs."""
    a = math.radians(degrees)
    cu, cv = (camera.width - 1) / 2.0, (camera.height - 1) / 2.0
    shift = np.array([[1.0, 0.0, cu], [0.0, 1.0, cv], [0.0, 0.0, 1.0]])
    turn = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1]])
    homography = shift @ turn @ np.linalg.inv(shift) @ np.asarray(camera.homography)
    return Camera(camera.width, camera.height, homography)


@pytest.mark.parametrize("roll", [0.0, 2.0])
def test_dark_runs_centres_are_the_coverage_centroids(env_frames, roll):
    """A kept run not cut by the image edge (those have a quarter of the weight) has the
    centre sum(cov * u) / sum(cov) of one dark run of its row (+-2 px), summed as
    np.add.reduceat sums, and the ground point midway between its back-projected edges;
    the first and last run of its component are those with its id."""
    images, camera = env_frames
    camera = _rolled(camera, roll) if roll else camera
    tb = row_tables(camera, 0.019)
    assert tb.affine_rows == (roll == 0.0)
    checked = 0
    for image in images:
        g, levels = _levels(image, camera)
        if levels is None:
            continue
        tape, floor, _, _, thr = levels
        lut = coverage_table(tape, floor)
        floats, ints = kernels.dark_runs(g, thr, lut, tb.packed, tb.inv_u, tb.affine_rows, 0.019)
        row, start, end, _ = kernels._segments(g, thr)
        w = g.shape[1]
        for (uc, px, py, weight), (r, comp, first, last) in zip(floats, ints, strict=True):
            same = (ints[:, 1] == comp).nonzero()[0]
            assert (first, last) == (same[0], same[-1])
            sums = []
            for s, e in zip(start[row == r], end[row == r], strict=True):
                lo, hi = max(s - 2, 0), min(e + 2, w)
                cov = lut[g[r, lo:hi]]
                m0 = np.add.reduceat(cov, [0])[0]
                sums.append((np.add.reduceat(cov * np.arange(lo, hi), [0])[0] / m0, m0))
            if weight == tb.weight[r]:  # (a run cut by the image edge: its centre moved)
                m0 = dict(sums)[uc]  # KeyError: not the centroid of any run of its row
                edges = [[uc - m0 / 2.0, r], [uc + m0 / 2.0, r]]
                want = camera.image_to_ground(np.array(edges)).mean(axis=0)
                np.testing.assert_allclose([px, py], want, rtol=0, atol=1e-12)
                checked += 1
    assert checked > 1000


def _otsu_in_a_fresh_process(cache_dir):
    """stderr of a process that runs one compiled kernel with numba's cache in cache_dir."""
    code = (
        "import numpy as np\n"
        "from vpf_gym.vision.kernels import otsu_threshold\n"
        "otsu_threshold(np.arange(256, dtype=np.float64))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return done.stderr


def test_the_first_compilation_is_announced_once_and_a_cached_load_is_silent(tmp_path):
    first = _otsu_in_a_fresh_process(tmp_path)
    assert first.count("compiling the numba loops once") == 1, first
    assert "compiling" not in _otsu_in_a_fresh_process(tmp_path)  # loaded from the cache
