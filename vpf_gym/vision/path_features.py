"""The result of feature extraction: :class:`PathFeatures` (conventions in ``features``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

__all__ = ["EMPTY1", "EMPTY2", "NAN", "FeatureBatch", "PathFeatures"]

NAN = float("nan")
EMPTY2 = np.zeros((0, 2))  # shared read-only (0, 2) default: no points
EMPTY2.setflags(write=False)
EMPTY1 = np.zeros(0)  # shared read-only (0,) default: no look-ahead
EMPTY1.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class PathFeatures:
    """The path as seen in one image (conventions: :mod:`vpf_gym.vision.features`).

    ``points`` are the ground points (N, 2) [m] in {R} used for the final fit, ordered
    along the path away from the robot. ``lookahead_s`` [m] are arc lengths ahead of
    P_r and ``lookahead_curvature`` [1/m] the curvature there (NaN where not visible).
    """

    Z: float  # [m] lateral offset of P_r, > 0 on the robot's right; NaN if not visible
    theta_r: float  # [rad] robot heading - path heading at P_r; NaN if not visible
    curvature: float  # [1/m] path curvature at P_r, > 0 bending left; NaN if not visible
    visible: bool  # the path crosses the horizon line inside the image and the window
    confidence: float  # [0..1] heuristic quality of the estimate (0 when not visible)
    points: np.ndarray = dataclasses.field(default_factory=lambda: EMPTY2)  # (N, 2) [m]
    lookahead_s: np.ndarray = dataclasses.field(default_factory=lambda: EMPTY1)  # (K,) [m]
    lookahead_curvature: np.ndarray = dataclasses.field(default_factory=lambda: EMPTY1)
    reason: str = ""  # why the path is not visible ("" when it is)

    def as_array(self) -> np.ndarray:
        """float64 [Z, theta_r, curvature] (NaN when not visible)."""
        return np.array([self.Z, self.theta_r, self.curvature])


@dataclasses.dataclass(frozen=True)
class FeatureBatch:
    """The path as seen in N images (``features.extract_batch``): arrays (N,) of the
    :class:`PathFeatures` fields, row i being image i's.

    ``Z`` [m], ``theta_r`` [rad], ``curvature`` [1/m] (NaN where not visible),
    ``visible`` bool, ``confidence`` [0..1]; ``points`` a sequence of N (K_i, 2) [m]
    ground point arrays (each sliced from the batch when read); ``lookahead_s`` (K,)
    [m] and ``lookahead_curvature`` (N, K) [1/m]; ``reasons`` the N messages ("" where
    visible; a sequence that formats each when read).
    """

    Z: np.ndarray
    theta_r: np.ndarray
    curvature: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray
    points: Sequence[np.ndarray]
    lookahead_s: np.ndarray
    lookahead_curvature: np.ndarray
    reasons: Sequence[str]

    def __len__(self) -> int:
        return len(self.Z)

    def __getitem__(self, i: int) -> PathFeatures:
        """Image i's :class:`PathFeatures` (the same values as ``extract`` gives)."""
        if not self.visible[i]:
            return PathFeatures(
                NAN,
                NAN,
                NAN,
                False,
                0.0,
                EMPTY2,
                self.lookahead_s,
                self.lookahead_curvature[i],
                self.reasons[i],
            )
        return PathFeatures(
            float(self.Z[i]),
            float(self.theta_r[i]),
            float(self.curvature[i]),
            True,
            float(self.confidence[i]),
            self.points[i],
            self.lookahead_s,
            self.lookahead_curvature[i],
        )

    def as_array(self) -> np.ndarray:
        """float64 (N, 3) [Z, theta_r, curvature] (NaN where not visible)."""
        return np.column_stack([self.Z, self.theta_r, self.curvature])
