"""Figures of an episode in the style of the paper's Figs 6-10 (matplotlib, no display)."""

from __future__ import annotations

import os

import numpy as np

from vpf_gym.metrics import Trace
from vpf_gym.paths import Path


def plot_episode(
    trace: Trace,
    path: Path,
    filename: str | os.PathLike[str],
    title: str = "",
    z_bound: float = 0.05,
    theta_bound: float = 0.3,
) -> None:
    """Write a PNG: (a) path and trajectory, (b) Z and theta_r with the paper's bounds,
    (c) the control actions v and omega, (d) the agent's compute time per frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = trace["time"]
    fig = plt.figure(figsize=(13, 8), constrained_layout=True)
    grid = fig.add_gridspec(2, 3, height_ratios=(1.2, 1))
    ax = fig.add_subplot(grid[0, :])
    ax.plot(path.xy[:, 0], path.xy[:, 1], "k-", lw=3, alpha=0.6, label="path")
    ax.plot(trace["x"], trace["y"], "-", color="tab:red", lw=1.2, label="robot (P)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    ax.set_title(title or "trajectory")

    ax = fig.add_subplot(grid[1, 0])
    ax.plot(t, trace["Z"], label="Z [m]")
    ax.plot(t, trace["theta_r"], label=r"$\theta_r$ [rad]")
    for b, style in ((z_bound, "C0:"), (theta_bound, "C1:")):
        ax.axhline(b, ls=":", color=style[:2])
        ax.axhline(-b, ls=":", color=style[:2])
    ax.set_ylabel("state errors")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right")

    ax = fig.add_subplot(grid[1, 1], sharex=ax)
    ax.plot(t, trace["omega"], label=r"$\omega$ [rad/s]")
    ax.plot(t, trace["v"], label="v [m/s]")
    ax.set_ylabel("control actions")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right")

    ax = fig.add_subplot(grid[1, 2], sharex=ax)
    ax.plot(t[1:], 1e3 * trace["compute_time"][1:], ".", ms=2)
    ax.set_yscale("log")
    ax.set_ylabel("compute time [ms]")
    ax.set_xlabel("time [s]")
    fig.savefig(os.fspath(filename), dpi=110)
    plt.close(fig)


def format_table(rows: list[dict[str, object]], columns: list[str]) -> str:
    """A Markdown table of ``rows`` (dicts) with the given columns, floats to 4 digits."""

    def cell(v: object) -> str:
        if isinstance(v, float):
            return "nan" if np.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
