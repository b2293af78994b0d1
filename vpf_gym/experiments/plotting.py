"""Figures of an episode in the style of the paper's Figs 6-10 (matplotlib, no display)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from vpf_gym.config import PAPER_BOUNDS
from vpf_gym.metrics import Trace
from vpf_gym.paths import Path


def plot_episode(
    trace: Trace,
    path: Path | None,
    filename: str | os.PathLike[str],
    title: str = "",
    z_bound: float = PAPER_BOUNDS[0],
    theta_bound: float = PAPER_BOUNDS[1],
    horizon: float | None = None,
) -> None:
    """Write the PNG of :func:`episode_figure` (same arguments) to ``filename``."""
    fig = episode_figure(trace, path, title, z_bound, theta_bound, horizon)
    fig.savefig(os.fspath(filename), dpi=110)


def episode_figure(
    trace: Trace,
    path: Path | None,
    title: str = "",
    z_bound: float = PAPER_BOUNDS[0],
    theta_bound: float = PAPER_BOUNDS[1],
    horizon: float | None = None,
) -> Any:
    """The figure of one episode, a matplotlib ``Figure`` outside pyplot (no display
    needed, nothing to close): (a) path and trajectory, (b) Z and theta_r with the
    paper's bounds, (c) the control actions v and omega, (d) the agent's compute time
    per frame [ms].

    ``path`` None (the real robot has no map) leaves the path out of panel (a).
    ``horizon`` = H [m] (``env.unwrapped.camera.H``) also draws the look-ahead point
    P + H x_R, the centre of the horizon line, where Z, theta_r and the progress are
    measured: it reaches the path's end while the robot P is still H behind.
    ``z_bound`` [m] and ``theta_bound`` [rad] are NC's and SC's hard bounds (drawn
    dotted). Legends sit outside the axes or where they cover no data.
    """
    from matplotlib.figure import Figure
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    t = trace["time"]
    fig = Figure(figsize=(13, 8.5), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=(1.2, 1))
    ax = fig.add_subplot(grid[0, :])
    if path is not None:
        ax.plot(path.xy[:, 0], path.xy[:, 1], "-", color="0.6", lw=5, alpha=0.6, label="path")
        ax.plot(*path.xy[-1], "ks", ms=6, label="path end")
    if "x" not in trace:  # the real robot: no map, no pose
        ax.text(
            0.5,
            0.5,
            "no pose on the robot (no map): see the errors below",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        ax.set_axis_off()
    else:
        ax.plot(trace["x"], trace["y"], "-", color="tab:red", lw=1.2, label="robot P")
        ax.plot(trace["x"][-1], trace["y"][-1], "o", color="tab:red", ms=4)
    if horizon is not None and "theta" in trace:
        ahead_x = trace["x"] + horizon * np.cos(trace["theta"])
        ahead_y = trace["y"] + horizon * np.sin(trace["theta"])
        ax.plot(
            ahead_x,
            ahead_y,
            "--",
            color="tab:blue",
            lw=1.2,
            label=f"look-ahead point P + H x_R, H = {horizon:.3g} m ahead\n"
            r"(Z, $\theta_r$ and progress are measured here)",
        )
        ax.plot(ahead_x[-1], ahead_y[-1], "o", color="tab:blue", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if "x" in trace:
        ax.legend(loc="best", framealpha=0.9)
    ax.set_title(title or "trajectory")

    ax = fig.add_subplot(grid[1, 0])
    ax.plot(t, trace["Z"], color="C0", label="Z [m]")
    ax.plot(t, trace["theta_r"], color="C1", label=r"$\theta_r$ [rad]")
    bounds = []
    for b, color in ((z_bound, "C0"), (theta_bound, "C1")):
        bounds.append(ax.axhline(b, ls=":", color=color))
        ax.axhline(-b, ls=":", color=color)
    artists, labels = ax.get_legend_handles_labels()
    handles: list[Any] = [*artists, tuple(bounds)]  # the tuple: one entry (HandlerTuple)
    labels.append(
        f"NC/SC bounds |Z| <= {z_bound:g} m,\n" + r"$|\theta_r|$" + f" <= {theta_bound:g} rad"
    )
    ax.set_ylabel("state errors")
    ax.set_xlabel("time [s]")
    ax.legend(
        handles,
        labels,
        handler_map={tuple: HandlerTuple(ndivide=None)},
        loc="lower left",
        bbox_to_anchor=(0.0, 1.02),
        ncol=2,
        fontsize="small",
        borderaxespad=0.0,
    )

    ax = fig.add_subplot(grid[1, 1], sharex=ax)
    ax.plot(t, trace["omega"], label=r"$\omega$ [rad/s]")
    ax.plot(t, trace["v"], label="v [m/s]")
    ax.set_ylabel("control actions")
    ax.set_xlabel("time [s]")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=2, borderaxespad=0.0)

    ax = fig.add_subplot(grid[1, 2], sharex=ax)
    ms = 1e3 * trace["compute_time"][1:]
    ax.plot(t[1:], ms, ".", ms=2, label="measured (this computer)")
    if "platform_time" in trace:  # run_episode(platform=...): the delay the env applied
        modelled = 1e3 * trace["platform_time"][1:]
        ax.plot(t[1:], modelled, ".", ms=2, color="C3", label="modelled platform (delay)")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.02), borderaxespad=0.0, markerscale=3)
        ms = np.concatenate([ms, modelled])
    positive = ms[np.isfinite(ms) & (ms > 0)]
    if positive.size and positive.max() >= 10 * positive.min():  # log only over a decade
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
    else:
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    ax.set_ylabel("compute time per frame [ms]")
    ax.set_xlabel("time [s]")
    return fig


def format_table(rows: list[dict[str, object]], columns: list[str]) -> str:
    """A Markdown table of ``rows`` (dicts) with the given columns, floats to 4 digits."""

    def cell(v: object) -> str:
        if isinstance(v, float):
            return "nan" if np.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
