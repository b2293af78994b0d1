"""The compiled pipeline, its batches and their threads give the same results to the bit.

* one compiled call per frame (``vision.pipeline``) equals the step-by-step Python
  formulation (``vision.reference``) on the env's frames, every option set;
* a batch row equals the single-frame ``extract`` of that frame, for 1, 2 or 3 threads,
  RGB, grey and the adaptive threshold, points, look-ahead and messages included.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from vision_frames import OPTIONS, frames

from vpf_gym.vision import fit_kernels, pipeline
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import FeatureExtractor, extract, extract_batch
from vpf_gym.vision.reference import reference_features
from vpf_gym.vision.threads import run_split


@pytest.fixture(scope="module")
def env_frames():
    images, camera = frames()
    return images[::3], camera  # 400 frames: clean, noisy and wild, paper and random


def _kwargs(window):
    return {} if window == "paper" else {"view_window": None}


def _same(a, b) -> bool:
    """Two PathFeatures equal to the bit (NaN equal to NaN)."""
    va = np.r_[a.Z, a.theta_r, a.curvature, a.confidence, a.lookahead_curvature]
    vb = np.r_[b.Z, b.theta_r, b.curvature, b.confidence, b.lookahead_curvature]
    return (
        a.visible == b.visible
        and a.reason == b.reason
        and np.array_equal(va, vb, equal_nan=True)
        and a.points.shape == b.points.shape
        and np.array_equal(a.points, b.points)
        and np.array_equal(a.lookahead_s, b.lookahead_s)
    )


@pytest.mark.parametrize(("lookahead", "method", "window"), OPTIONS)
def test_compiled_pipeline_equals_the_python_reference(env_frames, lookahead, method, window):
    images, camera = env_frames
    ex = FeatureExtractor(camera, **_kwargs(window))
    kw = {"lookahead": lookahead, "method": method}
    differ = [
        i
        for i, im in enumerate(images)
        if not _same(ex(im, **kw), reference_features(ex, im, **kw))
    ]
    assert differ == []
    seen = sum(ex(im, **kw).visible for im in images)
    assert 0 < seen < len(images)  # both outcomes are compared


@pytest.mark.parametrize(("lookahead", "method", "window"), OPTIONS)
def test_batch_rows_equal_single_frames_for_any_number_of_threads(
    env_frames, lookahead, method, window
):
    images, camera = env_frames
    ex = FeatureExtractor(camera, **_kwargs(window))
    kw = {"lookahead": lookahead, "method": method}
    single = [ex(im, **kw) for im in images]
    stack = np.stack(images)
    for threads in (1, 2, 3):
        batch = ex.batch(stack, num_threads=threads, **kw)
        assert len(batch) == len(images)
        assert [i for i, f in enumerate(single) if not _same(f, batch[i])] == []
        np.testing.assert_array_equal(batch.visible, [f.visible for f in single])
        np.testing.assert_array_equal(
            batch.as_array(), np.array([f.as_array() for f in single]), strict=True
        )


def test_grey_and_adaptive_batches_equal_single_frames(env_frames):
    images, camera = env_frames
    grey = np.stack([im[:, :, 1] for im in images[:120]])
    for ex in (FeatureExtractor(camera), FeatureExtractor(camera, threshold="adaptive")):
        for stack in (grey, grey[..., None]):
            batch = ex.batch(stack, lookahead=1, num_threads=2)
            assert all(_same(ex(g, lookahead=1), batch[i]) for i, g in enumerate(grey))
        rgb = np.stack(images[:120])
        batch = ex.batch(rgb, num_threads=2)
        assert all(_same(ex(im), batch[i]) for i, im in enumerate(rgb))
    # the adaptive threshold does change some frames (it is not the Otsu path again)
    otsu = extract_batch(grey, camera)
    adaptive = FeatureExtractor(camera, threshold="adaptive").batch(grey)
    assert not np.array_equal(otsu.as_array(), adaptive.as_array(), equal_nan=True)


def test_a_frame_with_more_points_than_kept_gets_all_its_points(env_frames):
    images, camera = env_frames
    stack = np.stack(images[:60])
    full = extract_batch(stack, camera)
    capped = FeatureExtractor(camera).batch(stack, max_points=5)
    assert max(len(p) for p in full.points) > 5
    for a, b in zip(full.points, capped.points, strict=True):
        np.testing.assert_array_equal(a, b)


def test_extract_batch_is_extract_with_the_window():
    from vpf_gym.vision.synthetic import line_points, render_polyline

    camera = Camera.from_config()
    images = np.stack(
        [render_polyline(camera, line_points(z, 0.2, H=camera.H)) for z in (-0.12, 0.0, 0.05)]
    )
    batch = extract_batch(images, camera, window=(0.1, 0.8))
    assert batch.visible.tolist() == [False, True, True]
    assert "outside the calibrated window: Z = -0.120 m" in batch.reasons[0]
    assert batch.reasons[1:] == ["", ""]
    assert extract_batch(images, camera, window=None).visible.all()
    for i, im in enumerate(images):
        assert _same(extract(im, camera), batch[i])
        assert batch.reasons[i] == extract(im, camera, window=(0.1, 0.8)).reason
    assert list(batch.reasons) == [batch[i].reason for i in range(3)] and len(batch.reasons) == 3


@pytest.mark.parametrize(
    ("images", "error", "match"),
    [
        ([np.zeros((96, 128, 3), np.uint8)], TypeError, "numpy array"),
        (np.zeros((2, 96, 128, 3), np.float32), TypeError, "uint8"),
        (np.zeros((2, 96, 128, 2), np.uint8), ValueError, "NxHxW"),
        (np.zeros((96, 128), np.uint8), ValueError, "HxW"),
        (np.zeros((2, 48, 64, 3), np.uint8), ValueError, "camera.resized"),
    ],
)
def test_bad_batches_raise_clear_errors(images, error, match):
    with pytest.raises(error, match=match):
        extract_batch(images, Camera.from_config())


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_thread_counts_raise(bad):
    with pytest.raises(ValueError, match=r"FeatureExtractor\.batch\.num_threads"):
        extract_batch(np.zeros((1, 96, 128), np.uint8), Camera.from_config(), num_threads=bad)


def test_an_empty_batch_is_empty():
    batch = extract_batch(np.zeros((0, 96, 128, 3), np.uint8), Camera.from_config(), lookahead=2)
    assert len(batch) == 0 and batch.lookahead_curvature.shape == (0, 2)


def test_hypot_is_cpythons_to_the_bit():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(20000, 2)) * 10.0 ** rng.integers(-12, 12, (20000, 2))
    values = np.vstack([values, [[0.0, 0.0], [-3.0, 4.0], [1e-310, 0.0], [1.0, 1e-300]]])
    differ = [(x, y) for x, y in values if fit_kernels.hypot(x, y) != math.hypot(x, y)]
    assert differ == []
    assert fit_kernels.hypot(math.inf, math.nan) == math.inf
    assert math.isnan(fit_kernels.hypot(1.0, math.nan))


def test_run_split_covers_every_index_once_and_raises_a_parts_error():
    for n, threads in ((0, 3), (1, 3), (7, 1), (7, 2), (10, 3), (5, 8)):
        seen = np.zeros(n, np.int64)
        names = set()

        def chunk(part, seen=seen, names=names):
            seen[part] += 1
            names.add(threading.current_thread().name)

        run_split(chunk, n, threads)
        assert seen.tolist() == [1] * n
        assert len(names) <= max(min(threads, n), 1) and "MainThread" in names

    def fail(part):
        if part.start > 0:
            raise RuntimeError("part failed")

    with pytest.raises(RuntimeError, match="part failed"):
        run_split(fail, 10, 2)


def test_the_pipelines_cache_is_stamped_with_every_vision_module():
    # numba keys a cache to the function's own file; the pipeline inlines loops of
    # other modules, so its cache must go stale when any of them changes.
    from vpf_gym import compiled

    extract(np.full((96, 128, 3), 200, np.uint8), Camera.from_config())  # loads the loop
    locator = pipeline.frame_rgb._cache._impl.locator
    assert isinstance(locator, compiled._PackageStampLocator | compiled._PackageStampUserLocator)
    names = {name for name, _, _ in locator.get_source_stamp()[2]}
    assert {"circle.py", "fit_kernels.py", "kernels.py", "pipeline.py", "compiled.py"} <= names
