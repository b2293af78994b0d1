"""What the simulated and the real robot env share: the task's description, reward, placement.

* :class:`TaskSpec`: everything an agent may know about the task (camera model, robot,
  speed, control period, action and observation types, the paper's bounds and view
  window). Both envs expose it as ``task_spec``; agents read it in ``from_env``
  (``env.get_wrapper_attr("task_spec")``), never the envs' internals.
* :func:`reward_terms`: the per-step reward terms, written once, on floats or arrays.
* :func:`pose_on_path`: where to put the robot so that the horizon line crosses the path
  with given errors (eq 4 solved for the robot's position); :func:`poses_on_paths` the
  same for many robots at once, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vpf_gym.config import (
    PAPER_BOUNDS,
    PAPER_VIEW_WINDOW,
    CameraConfig,
    RewardConfig,
    RobotConfig,
    TaskConfig,
)
from vpf_gym.vision.camera import Camera


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """The public description of a visual path-following task (both backends).

    It carries the parameters of the error model the NMPC agents predict with (eqs
    9-15: H from the camera, v = ``speed``, Ts = ``dt``, the state ``bounds`` and the
    field of view ``view_window`` of eq 39, the robot's omega_max of eq 41), so every
    agent is built from a spec alone. ``camera`` the camera model (H, homography, field
    of view), ``robot`` the robot's configuration, ``speed`` [m/s] forward speed v,
    ``dt`` [s] the control period Ts,
    ``action_type`` and ``obs_type`` the env's, ``view_window`` [m, rad] the (|Z|,
    |theta_r|) limits of the calibrated view (None: the whole image), ``bounds`` [m, rad]
    the paper's nominal state bounds.
    """

    camera: Camera
    robot: RobotConfig
    speed: float
    dt: float
    action_type: str
    obs_type: str
    view_window: tuple[float, float] | None = PAPER_VIEW_WINDOW
    bounds: tuple[float, float] = PAPER_BOUNDS

    @classmethod
    def create(
        cls,
        speed: float = 0.1,
        action_type: str = "omega",
        obs_type: str = "rgb",
        task: TaskConfig | Mapping[str, Any] | None = None,
        robot: RobotConfig | Mapping[str, Any] | None = None,
        camera: CameraConfig | Mapping[str, Any] | None = None,
    ) -> TaskSpec:
        """The spec of the simulator's task with these settings, without an env: what
        ``VisualPathFollow-v1`` with the same arguments exposes as ``task_spec``.

        ``speed`` [m/s] overrides ``task``'s; the configurations are validated as the
        env validates them.
        """
        cfg = TaskConfig.coerce(task).replace(speed=speed)
        return cls(
            camera=Camera.from_config(CameraConfig.coerce(camera)),
            robot=RobotConfig.coerce(robot),
            speed=cfg.speed,
            dt=cfg.dt,
            action_type=action_type,
            obs_type=obs_type,
            view_window=cfg.view_window,
        )

    @property
    def H(self) -> float:
        """[m] Horizon distance of the error model (eqs 9-15): the camera's."""
        return self.camera.H

    @property
    def reward_scale(self) -> tuple[float, float]:
        """(|Z| [m], |theta_r| [rad]) at which the lateral and heading terms reach 1.

        The view window; without one, the camera's horizon reach and the paper's 0.8 rad.
        """
        if self.view_window is not None:
            return self.view_window
        y_min, y_max = self.camera.horizon_y_range
        return max(abs(y_min), abs(y_max)), PAPER_VIEW_WINDOW[1]


def reward_terms(
    weights: RewardConfig,
    scale: tuple[float, float],
    progress: Any,
    Z: Any,
    theta_r: Any,
    action_change: Any,
    lost: Any,
) -> dict[str, Any]:
    """The reward terms of one step (floats, or arrays of steps / sub-envs).

    ``progress`` [m] that P_r advanced along the path, ``Z`` [m] and ``theta_r`` [rad]
    after the step, ``action_change`` [-] = sum |a_k - a_(k-1)| of the normalised
    action, ``lost`` True where the path left the view. ``scale`` [m, rad]: the |Z| and
    |theta_r| at which the lateral and heading penalties equal their weights
    (:attr:`TaskSpec.reward_scale`).
    """
    terms = {
        "progress": weights.progress * np.asarray(progress, dtype=float),
        "lateral": -weights.lateral * np.abs(Z) / scale[0],
        "heading": -weights.heading * np.abs(theta_r) / scale[1],
        "action_change": -weights.action_change * np.asarray(action_change, dtype=float),
        "path_lost": np.where(lost, -weights.path_lost, 0.0),
    }
    if all(np.ndim(v) == 0 for v in terms.values()):
        return {k: float(v) for k, v in terms.items()}
    return terms


def pose_on_path(
    path: Any, s: float, H: float, Z: float = 0.0, theta_r: float = 0.0
) -> tuple[float, float, float]:
    """Robot pose (x [m], y [m], heading [rad]) whose horizon crosses ``path`` at ``s``.

    The crossing has lateral error ``Z`` [m] and heading error ``theta_r`` [rad]: eq 4,
    P_r = P + H x_R - Z y_R, solved for P with heading = path heading + theta_r.
    """
    heading = float(path.heading(s)) + theta_r
    cos, sin = math.cos(heading), math.sin(heading)
    x, y = path.position(s).tolist()
    # p = position - H x_R + Z y_R with x_R = (cos, sin), y_R = (-sin, cos)
    return (x - H * cos) + Z * -sin, (y - H * sin) + Z * cos, heading


def poses_on_paths(
    paths: Sequence[Any], s: np.ndarray, H: float, Z: np.ndarray, theta_r: np.ndarray
) -> np.ndarray:
    """(M, 3) poses (x [m], y [m], heading [rad]): row k :func:`pose_on_path` of
    ``paths[k]`` at ``s[k]`` [m] with ``Z[k]`` [m] and ``theta_r[k]`` [rad], bit for bit.

    Robots on the same path object are placed with one interpolation call each; the
    arithmetic is :func:`pose_on_path`'s, element by element (its heading formula, the
    same ``np.interp`` of the position, ``math`` cosines).
    """
    s, Z, theta_r = (np.asarray(a, dtype=np.float64) for a in (s, Z, theta_r))
    out = np.empty((len(paths), 3))
    groups: dict[int, list[int]] = {}
    for k, path in enumerate(paths):
        groups.setdefault(id(path), []).append(k)
    for members in groups.values():
        path = paths[members[0]]
        if len(members) == 1:  # a path of its own (random paths): the scalar function
            k = members[0]
            x, y, h = pose_on_path(path, float(s[k]), H, float(Z[k]), float(theta_r[k]))
            out[k] = x, y, h
            continue
        rows = np.array(members)
        s_k = s[rows]
        if path._uniform:  # Path._interp's formula for a float s, on an array
            x = np.minimum(np.maximum(s_k, 0.0), path.length) / path.spacing
            i = np.minimum(x.astype(np.int64), len(path.psi) - 2)
            psi = path.psi[i] + (x - i) * (path.psi[i + 1] - path.psi[i])
        else:
            psi = np.interp(np.clip(s_k, 0.0, path.length), path.s, path.psi)
        heading = psi + theta_r[rows]
        cos = np.array([math.cos(h) for h in heading.tolist()])
        sin = np.array([math.sin(h) for h in heading.tolist()])
        position = path.position(s_k)
        # p = position - H x_R + Z y_R with y_R = (-sin, cos), in pose_on_path's order
        out[rows, 0] = (position[:, 0] - H * cos) + Z[rows] * -sin
        out[rows, 1] = (position[:, 1] - H * sin) + Z[rows] * cos
        out[rows, 2] = heading
    return out
