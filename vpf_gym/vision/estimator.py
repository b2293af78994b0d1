"""The vision estimate of one camera's stream: (Z, theta_r, c), holding the last seen."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpf_gym.vision.camera import Camera


class FeatureEstimator:
    """The vision estimate of (Z, theta_r, c) from camera images, holding the last seen.

    ``camera`` took the images; ``window`` [m, rad] is the calibrated (|Z|, |theta_r|)
    view (:attr:`TaskConfig.view_window`). While the path is not visible the last
    visible values are held (zeros before the first), as a controller on the robot
    would; :attr:`visible` says whether the last image showed the path. A NaN curvature
    with a visible path keeps the last curvature seen.
    """

    def __init__(self, camera: Camera, window: tuple[float, float] | None) -> None:
        self.camera = camera
        self.window = window
        self.held = np.zeros(3)  # [m, rad, 1/m]
        self.visible = False
        self.last: Any = None  # the last PathFeatures

    def reset(self) -> None:
        self.held = np.zeros(3)
        self.visible = False
        self.last = None

    def update(self, image: np.ndarray) -> Any:
        """Run the vision module on ``image``; returns its ``PathFeatures``."""
        from vpf_gym.vision.features import extract  # compiled front end, loaded on use

        return self.absorb(extract(image, self.camera, window=self.window))

    def absorb(self, f: Any) -> Any:
        """Take the ``PathFeatures`` ``f`` of this camera's newest image; returns it."""
        self.last = f
        self.visible = bool(f.visible and math.isfinite(f.Z) and math.isfinite(f.theta_r))
        if self.visible:
            c = f.curvature if math.isfinite(f.curvature) else self.held[2]
            self.held = np.array([f.Z, f.theta_r, c])
        return f


def update_all(
    estimators: list[FeatureEstimator], images: dict[int, np.ndarray], num_threads: int
) -> None:
    """``estimators[i].update(image)`` for each ``i: image`` of ``images``, the images
    of more than one camera in one ``extract_batch`` over ``num_threads`` threads (the
    same estimates to the last bit: :func:`vpf_gym.vision.features.extract_batch`)."""
    if len(images) <= 1:
        for i, image in images.items():
            estimators[i].update(image)
        return
    from vpf_gym.vision.features import extract_batch

    first = estimators[next(iter(images))]
    batch = extract_batch(
        np.stack(list(images.values())),
        first.camera,
        window=first.window,
        num_threads=num_threads,
    )
    for k, i in enumerate(images):
        estimators[i].absorb(batch[k])
