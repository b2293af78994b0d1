"""The vision front end gives the reference results on a fixed set of 1,200 env frames.

The reference (``tests/data/vision_reference.npz``, written by ``tests/vision_frames.py``)
holds ``extract``'s outputs before the pipeline was optimised for speed; a faster
formulation may change floating-point rounding, not the results: Z, theta_r, curvature
(and the look-ahead curvature) within 1e-9 m / 1e-9 rad / 1e-9 1/m, confidence within
1e-9, the same ``visible`` decisions and the same number of fit points, for every option
set of ``vision_frames.OPTIONS`` (default, look-ahead, three-point, whole image).
"""

from __future__ import annotations

import numpy as np
import pytest
from vision_frames import OPTIONS, REFERENCE, digest, frames, outputs


@pytest.fixture(scope="module")
def frames_and_reference():
    images, camera = frames()
    ref = np.load(REFERENCE)
    if digest(images) != str(ref["digest"]):
        pytest.fail(
            "the env's frames changed since the reference was written: rewrite it with "
            "`python tests/vision_frames.py` on a commit whose vision module is unchanged"
        )
    return images, camera, ref


def test_extract_matches_the_reference_on_1200_frames(frames_and_reference):
    images, camera, ref = frames_and_reference
    assert len(images) == 1200
    out = outputs(images, camera)
    for k in range(len(OPTIONS)):
        np.testing.assert_array_equal(out[f"visible{k}"], ref[f"visible{k}"], err_msg=str(k))
        np.testing.assert_array_equal(out[f"points{k}"], ref[f"points{k}"], err_msg=str(k))
        np.testing.assert_allclose(
            out[f"values{k}"], ref[f"values{k}"], rtol=0, atol=1e-9, err_msg=str(OPTIONS[k])
        )
    # The set covers both decisions.
    assert 0 < ref["visible0"].sum() < len(images)
