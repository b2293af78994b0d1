"""Health of a real run: the link's round-trip times, the control loop's rate, a summary.

* :class:`RttStats` -- the distribution of a link's request -> reply round-trip times
  [s] over its last ``window`` exchanges (median, 90 %, 99 %, max), not only the last.
* :class:`LoopStats` -- the control loop's periods [s] and overruns (a step whose
  command went out more than ``tolerance`` x dt after its deadline: a loop that runs at
  less than 1 / (1 + tolerance) of its rate, not a millisecond of scheduling jitter);
  ``persistent`` once ``max_consecutive`` steps in a row overran, which
  :class:`~vpf_gym.real.robot_env.RealRobotEnv` treats as a fault
  (``info["fault"] == "overrun"``): it stops the robot.
* :func:`run_summary` -- the one line ``vpf-gym run`` prints at the end of a real run.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

# info["fault"] as a number, for the CSV and the recording
FAULT_CODES = {"": 0, "link": 1, "camera": 2, "overrun": 3}


class RttStats:
    """Round-trip times [s] of the last ``window`` exchanges, and how many there were."""

    def __init__(self, window: int = 1000) -> None:
        self._samples: deque[float] = deque(maxlen=window)
        self.count = 0  # exchanges measured since the link opened

    def add(self, rtt: float) -> None:
        self._samples.append(float(rtt))
        self.count += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile [s] of the window (nan without samples)."""
        if not self._samples:
            return math.nan
        return float(np.percentile(np.fromiter(self._samples, float), q))

    def as_dict(self) -> dict[str, float]:
        """``rtt_p50``, ``rtt_p90``, ``rtt_p99``, ``rtt_max`` [s] and ``rtt_count``."""
        return {
            "rtt_p50": self.percentile(50),
            "rtt_p90": self.percentile(90),
            "rtt_p99": self.percentile(99),
            "rtt_max": max(self._samples) if self._samples else math.nan,
            "rtt_count": float(self.count),
        }


class LoopStats:
    """The control loop's periods [s] and overruns since :meth:`start`.

    ``record(period, lateness)`` once per step (lateness [s]: how long after its
    deadline the step's command went out); the step overran when that exceeds
    ``tolerance`` x ``dt``. ``persistent`` is True once ``max_consecutive`` steps in a
    row overran (the loop cannot keep its rate).
    """

    def __init__(self, dt: float, max_consecutive: int = 5, tolerance: float = 0.5) -> None:
        if isinstance(max_consecutive, bool) or not isinstance(max_consecutive, int):
            raise ValueError(f"max_consecutive must be an int >= 1, got {max_consecutive!r}")
        if max_consecutive < 1:
            raise ValueError(f"max_consecutive must be an int >= 1, got {max_consecutive!r}")
        if not 0.0 <= tolerance <= 10.0:
            raise ValueError(f"tolerance must be in [0, 10] periods, got {tolerance}")
        self.dt = dt  # [s] the nominal period
        self.max_consecutive = max_consecutive
        self.tolerance = tolerance  # [periods] lateness that counts as an overrun
        self.start()

    def start(self) -> None:
        self.steps = 0
        self.overruns = 0  # steps that overran
        self.consecutive = 0  # overruns in a row, up to the last step
        self.max_period = 0.0  # [s]
        self._sum = 0.0

    def record(self, period: float, lateness: float) -> None:
        """One step: its period [s] and how late [s] its command went out."""
        self.steps += 1
        self._sum += period
        self.max_period = max(self.max_period, period)
        if lateness > self.tolerance * self.dt:
            self.overruns += 1
            self.consecutive += 1
        else:
            self.consecutive = 0

    @property
    def persistent(self) -> bool:
        """``max_consecutive`` steps in a row overran."""
        return self.consecutive >= self.max_consecutive

    @property
    def mean_period(self) -> float:
        """[s] nan before the first step."""
        return self._sum / self.steps if self.steps else math.nan


def run_summary(info: dict[str, Any]) -> str:
    """One line from the last step's ``info`` of a real run: frames, drops, overruns,
    link errors, the round-trip times and how it ended."""
    errors = sum(
        int(info.get(k, 0))
        for k in ("link_timeouts", "crc_errors", "framing_errors", "io_errors", "bad_frames")
    )
    parts = [
        f"robot: {int(info.get('steps', 0))} steps",
        f"{int(info.get('frames', 0))} frames ({int(info.get('dropped_frames', 0))} dropped, "
        f"{int(info.get('frame_timeouts', 0))} late)",
        f"{int(info.get('overruns', 0))} overruns (longest period "
        f"{1e3 * float(info.get('max_period', math.nan)):.0f} ms)",
        f"{errors} link errors ({int(info.get('link_timeouts', 0))} timeouts, "
        f"{int(info.get('reconnects', 0))} reconnects)",
        f"rtt median {1e3 * float(info.get('rtt_p50', math.nan)):.1f} ms, "
        f"p99 {1e3 * float(info.get('rtt_p99', math.nan)):.1f} ms",
    ]
    if info.get("saturated", 0):
        parts.append(f"{int(info['saturated'])} saturated refs")
    if info.get("fault"):
        parts.append(f"stopped by fault '{info['fault']}'")
    return ", ".join(parts)
