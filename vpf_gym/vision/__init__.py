"""Vision shared by the simulated and the real robot: camera model and path features."""

from vpf_gym.vision.camera import Camera
from vpf_gym.vision.features import (
    FeatureBatch,
    FeatureExtractor,
    PathFeatures,
    extract,
    extract_batch,
)

__all__ = ["Camera", "FeatureBatch", "FeatureExtractor", "PathFeatures", "extract", "extract_batch"]
