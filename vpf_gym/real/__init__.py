"""The real robot: serial links to an EV3 or a bridge microcontroller, webcam sources,
floor calibration, device simulators and :class:`RealRobotEnv`.

Modules import lazily so that ``import vpf_gym.real`` needs neither pyserial nor a camera.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vpf_gym.real.robot_env import (
        RealRobotEnv,
        RealRobotError,
        ResetError,
        SimReset,
        operator_reset,
    )

_LAZY = {
    name: "vpf_gym.real.robot_env"
    for name in ("RealRobotEnv", "RealRobotError", "ResetError", "SimReset", "operator_reset")
}

__all__ = ["RealRobotEnv", "RealRobotError", "ResetError", "SimReset", "operator_reset"]


def __getattr__(name: str) -> Any:
    # ``from vpf_gym.real import RealRobotEnv`` imports robot_env on first use only
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
