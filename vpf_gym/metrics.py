"""The paper's performance metrics and a few more, computed from recorded time series.

* IAE (integral of the absolute error) = sum_k |e_k| (t_k - t_(k-1)), for Z [m s] and
  theta_r [rad s], over env time: = sum_k |e_k| * Ts when every period has its row, and
  a row that covers several periods (frames dropped and not recorded) counts them all.
  The paper's tables label these "Z_IAE [m]" and "theta_r_IAE [rad]".
* TV (total variation) = sum_k |u_k - u_(k-1)|, for v [m/s] and omega [rad/s].

Note on the paper's numbers: Table 1 (550 samples at Ts = 0.2 s) reports Z_IAE = 1.11,
i.e. a mean |Z| of 1.11 / 110 s = 1 cm, but only if the sum is multiplied by Ts; as a
plain sum of |Z_k| it would be a mean of 2 mm. Our IAE is the time integral, as the
paper's definition (int_0^T |e(t)| dt) says; :func:`episode_metrics` also reports the
plain sums (``*_sum``) so either reading can be compared.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from vpf_gym.config import PAPER_BOUNDS


def iae(errors: Sequence[float] | np.ndarray, dt: float | Sequence[float] | np.ndarray) -> float:
    """Integral of |e| over time: sum |e_k| * dt_k [unit of e times s].

    ``dt`` [s] is one period for all samples or each sample's own duration.
    """
    e = np.abs(np.asarray(errors, dtype=float))
    if np.ndim(dt) == 0:
        return float(np.sum(e) * float(dt))  # type: ignore[arg-type]
    return float(np.sum(e * np.asarray(dt, dtype=float)))


def total_variation(signal: Sequence[float] | np.ndarray) -> float:
    """Total variation sum_k |u_k - u_(k-1)| [unit of u]."""
    u = np.asarray(signal, dtype=float)
    return float(np.sum(np.abs(np.diff(u)))) if u.size > 1 else 0.0


@dataclass
class Trace:
    """Per-frame time series of one episode, recorded from the env's ``info``.

    :meth:`record` adds one row per camera frame: first one for each entry of
    ``info["skipped_frames"]`` (frames captured while the agent was computing, never
    handed to it; ``decision = 0``), then the step's own row (``decision = 1``). Row 0
    is the state after reset; a decision row holds the state after its step and the
    command that led to it, with ``compute_time`` [s] (the agent's wall time for that
    command) and the other ``extra`` columns. A value a row lacks is NaN.
    """

    dt: float  # [s] control period Ts
    columns: dict[str, list[float]] = field(default_factory=dict)
    success: bool = False
    terminated: bool = False
    truncated: bool = False

    KEYS = (
        "time",
        "Z",
        "theta_r",
        "curvature",
        "s",
        "progress",
        "v",
        "omega",
        "v_cmd",
        "omega_cmd",
        "x",
        "y",
        "theta",
        "path_visible",
        "compute_delay",
        "frames_dropped",
        # the robot's health (RealRobotEnv's info; absent on the simulator)
        "fault_code",
        "rtt",
        "overrun",
        "frame_age",
        "odometry_age",
        "link_timeouts",
        "crc_errors",
        "reconnects",
    )

    def record(self, info: Mapping[str, object], extra: Mapping[str, float] | None = None) -> None:
        """Append the rows of one ``reset``/``step`` info: skipped frames, then the step."""
        for frame in info.get("skipped_frames", ()) or ():  # type: ignore[attr-defined]
            self._append({**self._row(frame), "decision": 0.0})
        self._append({**self._row(info), "decision": 1.0, **(extra or {})})

    def _row(self, info: Mapping[str, object]) -> dict[str, float]:
        row = {k: float(info[k]) for k in self.KEYS if k in info}  # type: ignore[arg-type]
        if "pose" in info:
            pose = cast("Iterable[float]", info["pose"])
            row["x"], row["y"], row["theta"] = (float(a) for a in pose)
        return row

    def _append(self, row: Mapping[str, float]) -> None:
        n = len(next(iter(self.columns.values()))) if self.columns else 0
        for key, values in self.columns.items():
            values.append(float(row[key]) if key in row else math.nan)
        for key in [k for k in row if k not in self.columns]:  # new: NaN in earlier rows
            self.columns[key] = [math.nan] * n + [float(row[key])]

    def __getitem__(self, key: str) -> np.ndarray:
        return np.asarray(self.columns[key], dtype=float)

    def __contains__(self, key: str) -> bool:
        return key in self.columns

    def __len__(self) -> int:
        return len(self.columns.get("time", []))


def episode_metrics(
    trace: Trace,
    samples: int | None = None,
    z_bound: float = PAPER_BOUNDS[0],
    theta_bound: float = PAPER_BOUNDS[1],
) -> dict[str, float]:
    """Metrics of one episode over env time, optionally its first ``samples`` periods only.

    ``samples`` = N reproduces the paper's cut (Table 3 uses the first 60 samples): rows
    with ``time`` <= N Ts. The first row (the state after reset, before any command) is
    excluded from the sums. IAE weighs each row by the env time since the previous row
    (``time`` column; Ts per row without one); TV, maxima and violation counts run over
    all rows (one per camera frame when the trace recorded skipped frames). ``steps`` is
    the number of periods Ts, ``violation_samples`` the rows beyond either bound,
    ``frames_dropped`` the frames the agent never saw (periods
    minus decisions), ``time_to_loss`` [s] the time of the first row where the path is
    not visible. ``z_bound`` [m] and ``theta_bound`` [rad] define the
    constraint-violation counts (the paper's |Z| <= 0.05 m, |theta_r| <= 0.3 rad).
    Compute-time statistics are over decision rows.
    """
    n, dt = len(trace), trace.dt
    t = trace["time"] if "time" in trace else np.arange(n) * dt
    stop = n if samples is None else int(np.count_nonzero(t <= (samples + 1e-6) * dt))
    stop = max(stop, 1)
    sl = slice(1, stop)
    z, th = trace["Z"][sl], trace["theta_r"][sl]
    durations = np.diff(t[:stop])
    v, om = trace["v"][:stop], trace["omega"][:stop]
    visible = trace["path_visible"][sl] > 0.5 if "path_visible" in trace else np.ones(len(z), bool)
    lost_at = np.nonzero(~visible)[0]
    decision = trace["decision"][sl] > 0.5 if "decision" in trace else np.ones(len(z), bool)
    periods = round(float(t[stop - 1]) / dt)
    out = {
        "steps": float(periods),
        "completed": float(trace.success),
        "progress": float(trace["progress"][stop - 1]) if "progress" in trace else float("nan"),
        "Z_IAE": iae(z, durations),
        "theta_IAE": iae(th, durations),
        "Z_sum": float(np.abs(z).sum()),
        "theta_sum": float(np.abs(th).sum()),
        "v_TV": total_variation(v),
        "omega_TV": total_variation(om),
        "max_abs_Z": float(np.abs(z).max()) if z.size else 0.0,
        "max_abs_theta": float(np.abs(th).max()) if th.size else 0.0,
        "Z_violations": float(np.sum(np.abs(z) > z_bound)),
        "theta_violations": float(np.sum(np.abs(th) > theta_bound)),
        "violation_samples": float(np.sum((np.abs(z) > z_bound) | (np.abs(th) > theta_bound))),
        "time_to_loss": float(t[1:stop][lost_at[0]]) if lost_at.size else float("nan"),
        "frames_dropped": float(max(periods - int(np.count_nonzero(decision)), 0)),
    }
    if "compute_time" in trace:
        ct = trace["compute_time"][sl][decision]
        ct = ct[np.isfinite(ct)]
        out["compute_median_ms"] = float(np.median(ct) * 1e3) if ct.size else float("nan")
        out["compute_p99_ms"] = float(np.percentile(ct, 99) * 1e3) if ct.size else float("nan")
    return out


def curvature_error(trace: Trace) -> tuple[float, float]:
    """(rms, mean) [1/m] of the agent's curvature reading minus the truth of the frame
    it read, over its decisions where both are finite; (NaN, NaN) without readings.

    The agent decides on the frame of the previous decision row (row 0: the reset's),
    so decision k's ``seen_curvature`` is compared with decision k-1's ``curvature``:
    the error includes what the image's age costs (the webcam's lag), not the
    compute delay after it.
    """
    if "seen_curvature" not in trace or "curvature" not in trace:
        return math.nan, math.nan
    rows = np.nonzero(trace["decision"] > 0.5)[0] if "decision" in trace else np.arange(len(trace))
    seen = trace["seen_curvature"][rows[1:]]
    truth = trace["curvature"][rows[:-1]]
    err = (seen - truth)[np.isfinite(seen) & np.isfinite(truth)]
    if not err.size:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(err * err))), float(np.mean(err))
