"""The simulated env and its parts: world, ground raster, action and observation types.

``from vpf_gym.envs import VisualPathFollowEnv`` imports the env module on first use
(it pulls in pymunk, OpenCV and SciPy), so importing a submodule stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vpf_gym.envs.visual_path_follow import VisualPathFollowEnv

_LAZY = {"VisualPathFollowEnv": "vpf_gym.envs.visual_path_follow"}

__all__ = ["VisualPathFollowEnv"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
