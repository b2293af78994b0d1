"""Images drawn and read in one pass (``vision.drawn_features``) equal the two batches.

``render_and_extract`` gives ``render_batch``'s images and ``extract_batch``'s features
of them to the bit, RGB and grey, all robots or some, on 1, 2 or 3 threads, also where
it cannot fuse the two loops (an image size whose compiled floor is not OpenCV's, the
adaptive threshold); prepared now and run later (a worker thread's job) it is the same.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vpf_gym.paths import make_path
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.drawn_features import prepare_render_and_extract, render_and_extract
from vpf_gym.vision.features import FeatureExtractor
from vpf_gym.vision.tape_render import SceneBatch, TapeScene, render_batch

CAM = Camera.from_config()


def _robots(n: int) -> tuple[SceneBatch, np.ndarray]:
    """N robots near the tapes of five random paths (some see it, some do not)."""
    rng = np.random.default_rng(1)
    scenes = [
        TapeScene.from_path(make_path("random", np.random.default_rng(k)), 0.019, seed=k)
        for k in range(5)
    ]
    poses = []
    for k in range(n):
        scene = scenes[k % 5]
        i = rng.integers(0, len(scene.xy) - 1)
        (x, y), (x2, y2) = scene.xy[i], scene.xy[i + 1]
        heading = math.atan2(y2 - y, x2 - x) + rng.uniform(-0.6, 0.6)
        poses.append([x + rng.normal(0, 0.05), y + rng.normal(0, 0.05), heading])
    return SceneBatch(n, [scenes[k % 5] for k in range(n)]), np.array(poses)


def _assert_same_features(a, b) -> None:
    for name in ("Z", "theta_r", "curvature", "visible", "confidence", "lookahead_curvature"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert list(a.reasons) == list(b.reasons)
    assert a.points == b.points


@pytest.mark.parametrize("gray", [False, True])
@pytest.mark.parametrize(
    "camera", [CAM, CAM.resized(100, 75)], ids=["fused", "two loops (image size)"]
)
def test_equals_render_batch_then_extract_batch(gray, camera):
    batch, poses = _robots(13)
    rows = np.array([12, 0, 5, 7, 3, 9, 1, 11])
    extractor = FeatureExtractor(camera)
    images = render_batch(batch, poses, camera, gray=gray, rows=rows)
    want = extractor.batch(images)
    assert want.visible.any() and not want.visible.all()
    for threads in (1, 2, 3):
        got_images, got = render_and_extract(
            batch, poses, camera, extractor, gray=gray, rows=rows, num_threads=threads
        )
        np.testing.assert_array_equal(got_images, images)
        _assert_same_features(got, want)


def test_the_adaptive_threshold_reads_after_drawing():
    batch, poses = _robots(6)
    extractor = FeatureExtractor(CAM, threshold="adaptive")
    images = render_batch(batch, poses, CAM, gray=True)
    got_images, got = render_and_extract(batch, poses, CAM, extractor, gray=True, num_threads=2)
    np.testing.assert_array_equal(got_images, images)
    _assert_same_features(got, extractor.batch(images))


def test_prepared_now_run_later_is_the_same():
    batch, poses = _robots(9)
    extractor = FeatureExtractor(CAM)
    job = prepare_render_and_extract(batch, poses, CAM, extractor, gray=True)
    assert job.count == 9
    assert job.run_all() is job
    images, features = job.result()
    np.testing.assert_array_equal(images, render_batch(batch, poses, CAM, gray=True))
    _assert_same_features(features, extractor.batch(images))


def test_bad_input_is_refused_before_any_drawing():
    batch, poses = _robots(3)
    with pytest.raises(ValueError, match="camera is 75x100"):
        prepare_render_and_extract(batch, poses, CAM, FeatureExtractor(CAM.resized(100, 75)))
    with pytest.raises(ValueError, match="poses must be finite"):
        bad = poses.copy()
        bad[1, 2] = np.nan
        render_and_extract(batch, bad, CAM, FeatureExtractor(CAM))
    with pytest.raises(ValueError, match="num_threads"):
        render_and_extract(batch, poses, CAM, FeatureExtractor(CAM), num_threads=0)
