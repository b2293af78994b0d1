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
    time_label: str = "simulated time [s]",
) -> None:
    """Write the PNG of :func:`episode_figure` (same arguments) to ``filename``."""
    fig = episode_figure(trace, path, title, z_bound, theta_bound, horizon, time_label)
    fig.savefig(os.fspath(filename), dpi=110)


def episode_figure(
    trace: Trace,
    path: Path | None,
    title: str = "",
    z_bound: float = PAPER_BOUNDS[0],
    theta_bound: float = PAPER_BOUNDS[1],
    horizon: float | None = None,
    time_label: str = "simulated time [s]",
) -> Any:
    """The figure of one episode, a matplotlib ``Figure`` outside pyplot (no display
    needed, nothing to close): (a) path and trajectory, (b) Z [m] (left axis) and
    theta_r [rad] (right axis) with the paper's bounds, (c) the commanded omega [rad/s]
    (left) and v [m/s] (right) as the agent held them over each period, the measured
    odometry faint behind, (d) the agent's compute time per frame [ms]. ``fig.axes``
    lists the four panels first, then the twin axes of (b) and (c).
    ``time_label`` names the time axis (the robot's is wall-clock time).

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

    # (b) the state errors, each on an axis of its own unit: Z [m] left, theta_r [rad]
    # right (a twin, made after panel (d) so that fig.axes keeps the panels' order)
    ax_state = ax = fig.add_subplot(grid[1, 0])
    z_line = ax.plot(t, trace["Z"], color="C0", label="Z [m] (left axis)")[0]
    z_bounds = [ax.axhline(b, ls=":", color="C0") for b in (z_bound, -z_bound)]
    ax.set_ylabel("Z [m]", color="C0")
    ax.set_xlabel(time_label)

    # (c) what the agent commanded: omega [rad/s] left, v [m/s] right (twin); the
    # measured odometry (1 degree encoder counts over each period) faint behind
    ax_act = ax = fig.add_subplot(grid[1, 1], sharex=ax)
    commanded = "omega_cmd" in trace
    omega = trace["omega_cmd"] if commanded else trace["omega"]
    what = "commanded" if commanded else "measured"
    w_line = ax.step(t, omega, where="post", color="C2", label=rf"{what} $\omega$ [rad/s] (left)")[
        0
    ]
    if commanded:
        ax.plot(t, trace["omega"], color="C2", alpha=0.25, lw=0.8)
    ax.set_ylabel(r"$\omega$ [rad/s]", color="C2")
    ax.set_xlabel(time_label)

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
    ax.set_xlabel(time_label)

    theta_ax = ax_state.twinx()
    th_line = theta_ax.plot(t, trace["theta_r"], color="C1", label=r"$\theta_r$ [rad] (right)")[0]
    th_bounds = [theta_ax.axhline(b, ls=":", color="C1") for b in (theta_bound, -theta_bound)]
    theta_ax.set_ylabel(r"$\theta_r$ [rad]", color="C1")
    _symmetric(ax_state, [trace["Z"], [z_bound]])
    _symmetric(theta_ax, [trace["theta_r"], [theta_bound]])
    state_handles: list[Any] = [z_line, th_line, (z_bounds[0], th_bounds[0])]
    ax_state.legend(
        state_handles,
        [
            str(z_line.get_label()),
            str(th_line.get_label()),
            f"NC/SC bounds |Z| <= {z_bound:g} m,\n"
            + r"$|\theta_r|$"
            + f" <= {theta_bound:g} rad (axes scaled alike)",
        ],
        handler_map={tuple: HandlerTuple(ndivide=None)},
        loc="lower left",
        bbox_to_anchor=(0.0, 1.02),
        ncol=2,
        fontsize="small",
        borderaxespad=0.0,
    )

    handles = [w_line]
    if commanded:
        v_ax = ax_act.twinx()
        v_line = v_ax.step(
            t, trace["v_cmd"], where="post", color="C4", label="commanded v [m/s] (right)"
        )[0]
        v_ax.plot(t, trace["v"], color="C4", alpha=0.25, lw=0.8)
        v_ax.set_ylabel("v [m/s]", color="C4")
        v_hi = float(np.nanmax(np.abs(np.concatenate([trace["v_cmd"], trace["v"]]))))
        v_ax.set_ylim(0.0, 1.15 * v_hi if v_hi > 0 else 1.0)
        (measured,) = ax_act.plot([], [], color="0.5", alpha=0.4, label="faint: measured")
        handles += [v_line, measured]
    ax_act.legend(
        handles,
        [str(h.get_label()) for h in handles],
        loc="lower left",
        bbox_to_anchor=(0.0, 1.02),
        ncol=2,
        fontsize="small",
        borderaxespad=0.0,
    )
    return fig


def _symmetric(ax: Any, values: list[Any]) -> None:
    """A y range symmetric about 0 that holds ``values`` (and some margin)."""
    finite = np.concatenate([np.abs(np.asarray(v, dtype=float)).ravel() for v in values])
    finite = finite[np.isfinite(finite)]
    top = 1.15 * float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    ax.set_ylim(-top, top)


def format_table(rows: list[dict[str, object]], columns: list[str]) -> str:
    """A Markdown table of ``rows`` (dicts) with the given columns, floats to 4 digits."""

    def cell(v: object) -> str:
        if isinstance(v, float):
            return "nan" if np.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
