"""Camera images drawn and read in one pass: each robot's image and its path features.

A vector env's ``features`` observation is the vision estimate of the image that each
robot's camera sees. Drawn as one batch (:func:`~vpf_gym.vision.tape_render.render_batch`)
and read as another (:meth:`~vpf_gym.vision.features.FeatureExtractor.batch`), every
frame goes to memory and comes back, and each batch hands its parts to the threads and
waits for them. :func:`render_and_extract` draws and reads each frame in one compiled
loop: a frame is read while it is still in the core's cache, and a batch on threads is
one hand-over. :func:`prepare_render_and_extract` leaves that loop as one call that runs
no Python, for a worker thread that draws while its caller holds the GIL
(:mod:`vpf_gym.envs.overlap`). Each image and its features equal ``render_batch``'s and
``extract_batch``'s to the last bit, for any number of threads
(``tests/test_drawn_features.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vpf_gym.compiled import compiled_ieee
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import FeatureBatch, FeatureExtractor, FrameBatch
from vpf_gym.vision.pipeline import batch_frame
from vpf_gym.vision.tape_render import EDGE, ImageBatch, SceneBatch, TapeScene, draw_rows
from vpf_gym.vision.threads import check_num_threads, run_split

__all__ = ["DrawnFeatures", "prepare_render_and_extract", "render_and_extract"]


@compiled_ieee
def _draw_and_read(
    xy,
    count,
    params,
    poses,
    index,
    to_ground,
    to_image,
    ramp,
    f_max,
    base,
    out,
    at,
    images,
    kind,
    rows,
    cols,
    packed,
    inv_u,
    iopts,
    fopts,
    la_s,
    res,
    la_out,
    pts,
    npts,
):
    """Image k of robot ``index[k]`` drawn into ``out[at[k]]`` (``draw_rows``), then
    read as frame k of ``images`` into row k of the outputs (``batch_frame``), for each
    k in turn (``images[k]`` is ``out[at[k]]``)."""
    for k in range(index.shape[0]):
        draw = (poses, index[k : k + 1], to_ground, to_image, ramp, f_max, base, out, at[k : k + 1])
        draw_rows(xy, count, params, *draw)
        batch_frame(
            images, k, kind, rows, cols, packed, inv_u, iopts, fopts, la_s, res, la_out, pts, npts
        )


class DrawnFeatures:
    """The images of a batch of robots and their features, in parts: :meth:`run` draws
    and reads images ``part`` (a slice of :attr:`count`) on any thread, :meth:`result`
    gives (the images, their :class:`~vpf_gym.vision.features.FeatureBatch`)."""

    def __init__(self, drawing: ImageBatch, frames: FrameBatch) -> None:
        self._drawing, self._frames = drawing, frames
        self.count = drawing.count

    def run(self, part: slice) -> None:
        """Draw and read images ``part``: in one compiled loop where both halves are
        compiled loops (the common image size, Otsu's threshold), else one after the
        other."""
        drawing, frames = self._drawing, self._frames
        draw = drawing.kernel_args(part) if frames.kind != 2 else None
        if draw is not None:
            read = (frames.images[part], *frames.kernel_args(part))
            _draw_and_read(*draw, *read)
        else:
            drawing.part(part)
            frames.run(part)

    def run_all(self) -> DrawnFeatures:
        """:meth:`run` of every image: one compiled call (a worker thread's job); returns
        this batch, for :meth:`result` on the caller's thread."""
        self.run(slice(0, self.count))
        return self

    def result(self) -> tuple[np.ndarray, FeatureBatch]:
        """(the images (N, H, W, C) uint8, their features), once every part has run."""
        return self._drawing.out, self._frames.result()


def prepare_render_and_extract(
    scenes: SceneBatch | Sequence[TapeScene],
    poses: np.ndarray,
    camera: Camera,
    extractor: FeatureExtractor,
    *,
    gray: bool = False,
    rows: np.ndarray | None = None,
    edge: float = EDGE,
) -> DrawnFeatures:
    """:func:`render_and_extract` in parts: its checks and arrays now (errors are
    raised here: the extractor's camera must have the images' size), the work in the
    returned :class:`DrawnFeatures`."""
    drawing = ImageBatch(scenes, poses, camera, gray, None, edge, rows, False)
    return DrawnFeatures(drawing, extractor.frame_batch(drawing.out))


def render_and_extract(
    scenes: SceneBatch | Sequence[TapeScene],
    poses: np.ndarray,
    camera: Camera,
    extractor: FeatureExtractor,
    *,
    gray: bool = False,
    rows: np.ndarray | None = None,
    num_threads: int | None = 1,
    edge: float = EDGE,
) -> tuple[np.ndarray, FeatureBatch]:
    """The camera images of N robots and their path features: (``render_batch(scenes,
    poses, camera, gray=gray, rows=rows, edge=edge)``, ``extractor.batch`` of them),
    each frame drawn and read in one compiled loop, split over ``num_threads`` [-]
    threads (1: the calling thread, None: one per CPU). The result is the same for any
    number of threads."""
    threads = check_num_threads("render_and_extract", num_threads)
    job = prepare_render_and_extract(
        scenes, poses, camera, extractor, gray=gray, rows=rows, edge=edge
    )
    run_split(job.run, job.count, threads)
    return job.result()
