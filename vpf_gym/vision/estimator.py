"""The vision estimate of camera streams: (Z, theta_r, c), holding the last seen.

:class:`Estimates` holds the estimates of N streams in arrays (the task core's, one row
per robot) and updates the rows of a batch of frames at once; :class:`FeatureEstimator`
is one stream's, a row of them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from vpf_gym.compiled import compiled
from vpf_gym.vision.camera import Camera

if TYPE_CHECKING:
    from vpf_gym.vision.features import FeatureExtractor


class Estimates:
    """The vision estimates of ``num`` camera streams, rows of arrays.

    ``camera`` took the images; ``window`` [m, rad] is the calibrated (|Z|, |theta_r|)
    view (:attr:`TaskConfig.view_window`). :attr:`held` (num, 3) [m, rad, 1/m] holds
    each stream's last visible (Z, theta_r, c) while the path is not visible (zeros
    before the first), as a controller on the robot would; :attr:`visible` (num,) says
    whether the stream's last image showed the path. A NaN curvature with a visible
    path keeps the last curvature seen. ``estimates[i]`` is stream i's
    :class:`FeatureEstimator`.
    """

    def __init__(self, camera: Camera, window: tuple[float, float] | None, num: int) -> None:
        self.camera, self.window, self.num = camera, window, num
        self.held = np.zeros((num, 3))
        self.visible = np.zeros(num, dtype=bool)
        self._streams = [FeatureEstimator(self, i) for i in range(num)]

    def __getitem__(self, i: int) -> FeatureEstimator:
        return self._streams[i]

    def reset(self, rows: np.ndarray) -> None:
        """Forget what the streams of ``rows`` (num,) bool have seen."""
        self.held[rows] = 0.0
        self.visible[rows] = False

    @property
    def extractor(self) -> FeatureExtractor:
        """The vision module's extractor of these streams (``extract_batch``'s for their
        camera and window), for a backend that reads each image as it draws it."""
        from vpf_gym.vision.features import cached_extractor  # compiled front end, on use

        return cached_extractor(self.camera, self.window)

    def update(self, images: dict[int, np.ndarray], num_threads: int) -> None:
        """Update stream ``i`` with each ``i: image`` of ``images``: one image alone by
        ``extract``, more in one ``extract_batch`` over ``num_threads`` threads (the
        same estimates to the last bit: :func:`vpf_gym.vision.features.extract_batch`),
        or their ``features`` where the backend read them as it drew them (the
        simulator's :class:`~vpf_gym.envs.backend.Frames`), absorbed in one compiled call."""
        batch = getattr(images, "features", None)
        if batch is None and len(images) <= 1:
            for i, image in images.items():
                self._streams[i].update(image)
            return
        if batch is None:
            from vpf_gym.vision.features import extract_batch  # compiled front end, on use

            stacked = getattr(images, "batch", None)  # (a backend's Frames: one array already)
            batch = extract_batch(
                np.stack(list(images.values())) if stacked is None else stacked,
                self.camera,
                window=self.window,
                num_threads=num_threads,
            )
        rows = np.fromiter(images, dtype=np.int64, count=len(images))
        _absorb(
            self.held, self.visible, rows, batch.Z, batch.theta_r, batch.curvature, batch.visible
        )


@compiled
def _absorb(held, visible, rows, z, theta, c, shown) -> None:
    """Stream ``rows[k]`` takes the estimate (``z[k]``, ``theta[k]``, ``c[k]``): held
    where ``shown[k]`` (visible) with a finite Z and theta_r, a NaN curvature keeping
    the last one; :class:`FeatureEstimator.absorb`'s rule for a batch, in one call."""
    for k in range(rows.shape[0]):
        i = rows[k]
        seen = shown[k] and math.isfinite(z[k]) and math.isfinite(theta[k])
        visible[i] = seen
        if seen:
            held[i, 0] = z[k]
            held[i, 1] = theta[k]
            if math.isfinite(c[k]):
                held[i, 2] = c[k]


class FeatureEstimator:
    """Stream ``row`` of ``estimates``: its :attr:`held` and :attr:`visible` values, and
    its update from one image (the robot's reset reads frames one at a time)."""

    def __init__(self, estimates: Estimates, row: int) -> None:
        self.estimates, self.row = estimates, row
        self.camera, self.window = estimates.camera, estimates.window

    @property
    def held(self) -> np.ndarray:
        """[m, rad, 1/m] (3,) the last visible (Z, theta_r, c), zeros before the first."""
        return self.estimates.held[self.row]

    @property
    def visible(self) -> bool:
        """Whether the last image showed the path."""
        return bool(self.estimates.visible[self.row])

    def reset(self) -> None:
        self.estimates.held[self.row] = 0.0
        self.estimates.visible[self.row] = False

    def update(self, image: np.ndarray) -> Any:
        """Run the vision module on ``image``; returns its ``PathFeatures``."""
        from vpf_gym.vision.features import extract  # compiled front end, loaded on use

        return self.absorb(extract(image, self.camera, window=self.window))

    def absorb(self, f: Any) -> Any:
        """Take the ``PathFeatures`` ``f`` of this camera's newest image; returns it."""
        visible = bool(f.visible and math.isfinite(f.Z) and math.isfinite(f.theta_r))
        self.estimates.visible[self.row] = visible
        if visible:
            held = self.estimates.held[self.row]
            c = f.curvature if math.isfinite(f.curvature) else held[2]
            held[:] = (f.Z, f.theta_r, c)
        return f
