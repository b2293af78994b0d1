"""The paper's performance metrics and a few more, computed from recorded time series.

* IAE (integral of the absolute error) = sum_k |e_k| * Ts, for Z [m s] and theta_r
  [rad s]. The paper's tables label these "Z_IAE [m]" and "theta_r_IAE [rad]".
* TV (total variation) = sum_k |u_k - u_(k-1)|, for v [m/s] and omega [rad/s].

Note on the paper's numbers: Table 1 (550 samples at Ts = 0.2 s) reports Z_IAE = 1.11,
i.e. a mean |Z| of 1.11 / 110 s = 1 cm, but only if the sum is multiplied by Ts; as a
plain sum of |Z_k| it would be a mean of 2 mm. Our IAE is the time integral, as the
paper's definition (int_0^T |e(t)| dt) says; :func:`episode_metrics` also reports the
plain sums (``*_sum``) so either reading can be compared.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


def iae(errors: Sequence[float] | np.ndarray, dt: float) -> float:
    """Integral of |e| over time: sum |e_k| * dt [unit of e times s]."""
    e = np.asarray(errors, dtype=float)
    return float(np.sum(np.abs(e)) * dt)


def total_variation(signal: Sequence[float] | np.ndarray) -> float:
    """Total variation sum_k |u_k - u_(k-1)| [unit of u]."""
    u = np.asarray(signal, dtype=float)
    return float(np.sum(np.abs(np.diff(u)))) if u.size > 1 else 0.0


@dataclass
class Trace:
    """Per-step time series of one episode, recorded from the env's ``info``.

    Index k holds the state after step k (index 0: after reset) and the command that
    led to it; ``compute_time`` [s] is the agent's wall time for that command.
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
        "heading",
        "path_visible",
    )

    def record(self, info: Mapping[str, object], extra: Mapping[str, float] | None = None) -> None:
        row = {k: float(info[k]) for k in self.KEYS if k in info}
        if "pose" in info:
            row["x"], row["y"], row["heading"] = (float(a) for a in info["pose"])  # type: ignore[union-attr]
        row.update(extra or {})
        for key, value in row.items():
            self.columns.setdefault(key, []).append(value)

    def __getitem__(self, key: str) -> np.ndarray:
        return np.asarray(self.columns[key], dtype=float)

    def __contains__(self, key: str) -> bool:
        return key in self.columns

    def __len__(self) -> int:
        return len(self.columns.get("time", []))


def episode_metrics(
    trace: Trace, samples: int | None = None, z_bound: float = 0.05, theta_bound: float = 0.3
) -> dict[str, float]:
    """Metrics of one episode, optionally over its first ``samples`` steps only.

    ``samples`` reproduces the paper's cut (Table 3 uses the first 60 samples). The
    first row (the state after reset, before any command) is excluded from the sums.
    ``z_bound`` [m] and ``theta_bound`` [rad] define the constraint-violation counts
    (the paper's |Z| <= 0.05 m, |theta_r| <= 0.3 rad).
    """
    n = len(trace)
    stop = n if samples is None else min(n, samples + 1)
    sl = slice(1, stop)
    z, th = trace["Z"][sl], trace["theta_r"][sl]
    v, om = trace["v"][:stop], trace["omega"][:stop]
    visible = trace["path_visible"][sl] > 0.5 if "path_visible" in trace else np.ones(len(z), bool)
    lost_at = np.nonzero(~visible)[0]
    out = {
        "steps": float(stop - 1),
        "completed": float(trace.success),
        "progress": float(trace["progress"][stop - 1]) if "progress" in trace else float("nan"),
        "Z_IAE": iae(z, trace.dt),
        "theta_IAE": iae(th, trace.dt),
        "Z_sum": float(np.abs(z).sum()),
        "theta_sum": float(np.abs(th).sum()),
        "v_TV": total_variation(v),
        "omega_TV": total_variation(om),
        "max_abs_Z": float(np.abs(z).max()) if z.size else 0.0,
        "max_abs_theta": float(np.abs(th).max()) if th.size else 0.0,
        "Z_violations": float(np.sum(np.abs(z) > z_bound)),
        "theta_violations": float(np.sum(np.abs(th) > theta_bound)),
        "time_to_loss": float((lost_at[0] + 1) * trace.dt) if lost_at.size else float("nan"),
    }
    if "compute_time" in trace:
        ct = trace["compute_time"][sl]
        out["compute_median_ms"] = float(np.median(ct) * 1e3) if ct.size else float("nan")
        out["compute_p99_ms"] = float(np.percentile(ct, 99) * 1e3) if ct.size else float("nan")
    return out
