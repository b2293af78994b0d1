"""The simulator's ground truth at the horizon line: Z, theta_r, c, s and visibility.

The paper measures its errors at P_r, where the path crosses the horizon line (the
ground line the image's centre row sees, H ahead of the robot's axle point P). When the
path crosses it more than once, P_r is the crossing closest to the robot's
longitudinal axis (section 2). Sign conventions are those of :mod:`vpf_gym.paths`:
Z > 0 when P_r lies on the robot's right, theta_r = robot heading - path heading at P_r.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpf_gym.paths import Path
from vpf_gym.vision.camera import Camera


def horizon_truth(
    path: Path,
    pose: tuple[float, float, float],
    camera: Camera,
    window: tuple[float, float] | None,
) -> dict[str, Any]:
    """Z [m], theta_r [rad], curvature [1/m], s [m] at P_r, ``visible`` and the centre.

    ``pose`` is the robot's (x [m], y [m], heading [rad]); ``window`` the calibrated
    (|Z|, |theta_r|) view: outside it the path counts as not visible (the paper's
    "path lost"; None: anywhere in the image). When no part of the path crosses the
    horizon inside the image, the values are those of the path point nearest to the
    horizon line's centre and ``visible`` is False.
    """
    x, y, theta = pose
    x_r = np.array([math.cos(theta), math.sin(theta)])
    y_r = np.array([-x_r[1], x_r[0]])
    centre = np.array([x, y]) + camera.H * x_r
    y_min, y_max = camera.horizon_y_range
    reach = max(abs(y_min), abs(y_max))
    crossings = [c for c in path.line_crossings(centre, y_r, reach) if y_min <= c.t <= y_max]
    if crossings:
        best = min(crossings, key=lambda c: abs(c.t))
        s, z = best.s, -best.t
    else:
        s = float(path.project(centre)[0])
        z = -float((path.position(s) - centre) @ y_r)
    theta_r = wrap_angle(theta - float(path.heading(s)))
    visible = bool(crossings)
    if visible and window is not None:
        visible = abs(z) <= window[0] and abs(theta_r) <= window[1]
    return {
        "Z": float(z),
        "theta_r": theta_r,
        "curvature": float(path.curvature(s)),
        "s": float(s),
        "visible": visible,
        "horizon_centre": centre,
    }


def reached_end(path: Path, s: float, prev_s: float, tolerance: float) -> bool:
    """P_r arrived within ``tolerance`` [m] of the end continuously (from the second
    half of the path), not by a jump between branches of a self-crossing path."""
    return bool(s >= path.length - tolerance and prev_s >= 0.5 * path.length)


def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))
