"""Write a new path: from waypoints or from a curvature profile, then drive it.

Usage::

    python examples/new_path.py --out new_path.png

A path is a :class:`vpf_gym.paths.Path`: samples by arc length s [m] with position,
heading and curvature, built here two ways. ``Path.from_curvature`` integrates a
curvature profile c(s) [1/m] (this one: a straight run, a left arc of radius 0.71 m, a
right arc of radius 1 m, straight again, knots linearly interpolated so that c is
continuous and the horizon line crosses the path once); ``Path.from_waypoints`` fits
a C2 spline through points [m]. Either goes to the env as ``path=`` (so does an (N, 2)
array of waypoints). The check that matters for the paper's agents: with hard bounds
|theta_r| <= 0.3 rad and H = 0.25 m, NC and SC are feasible only where
|c| <= sin(0.3) / H (about 1.18 1/m). The script prints that check and runs FC on both.
"""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.plotting import plot_episode
from vpf_gym.metrics import episode_metrics
from vpf_gym.paths import Path

THETA_BOUND = 0.3  # [rad] the paper's hard bound on theta_r


def arcs() -> Path:
    """0.5 m straight, a left arc of radius 0.71 m, a right arc of radius 1 m, 0.5 m."""
    s_knots = [0.0, 0.5, 0.6, 1.3, 1.4, 2.3, 2.4, 2.9]  # [m]
    c_knots = [0.0, 0.0, 1.4, 1.4, -1.0, -1.0, 0.0, 0.0]  # [1/m]
    return Path.from_curvature((s_knots, c_knots), length=2.9, name="arcs")


def wave() -> Path:
    """A spline through six waypoints [m]: a gentle wave."""
    x = np.linspace(0.0, 2.5, 6)
    return Path.from_waypoints(np.column_stack([x, 0.15 * np.sin(2.0 * x)]), name="wave")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    p.add_argument("--out", default="new_path.png", help="figure of the FC run on 'arcs'")
    args = p.parse_args(argv)

    for path in (arcs(), wave()):
        env = gym.make("VisualPathFollow-v1", speed=args.speed, path=path)
        H = env.get_wrapper_attr("task_spec").camera.H  # [m] from the camera pose
        c_max = float(np.max(np.abs(path.kappa)))  # [1/m] at the samples
        feasible = c_max <= math.sin(THETA_BOUND) / H
        trace = run_episode(env, make_agent("fc", env), seed=0)
        m = episode_metrics(trace)
        print(
            f"{path.name}: {path.length:.2f} m, max |c| {c_max:.2f} 1/m (hard bounds "
            f"{'feasible' if feasible else 'infeasible'} for NC/SC: limit "
            f"{math.sin(THETA_BOUND) / H:.2f} 1/m); FC completed: {bool(m['completed'])}, "
            f"Z_IAE {m['Z_IAE']:.4f} m s"
        )
        if path.name == "arcs":
            plot_episode(
                trace, env.get_wrapper_attr("path"), args.out, title="FC on 'arcs'", horizon=H
            )
        env.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
