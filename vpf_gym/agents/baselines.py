"""Classical visual path-following controllers: the paper's "traditional approaches".

Both are generic frame agents (:class:`vpf_gym.agents.FrameAgent`), like the NMPC
agents: the same observation handling (feature vectors, images through
:func:`vpf_gym.vision.features.extract`, dict observations), action mapping (the env's
``omega``, ``unicycle`` or ``wheels`` action) and ``predict``. When the path is not
visible they hold the last command. Importing this module does not import CasADi.

Signs (see :mod:`vpf_gym.mpc_agents.model`): Z > 0 and theta_r > 0 both mean the path
is (or heads) to the robot's right, so both call for omega < 0 (turn right).

* :class:`PIDController`: ``omega = -(kp_z Z + ki_z int Z dt + kd_z dZ/dt)
  - (kp_theta theta_r + kd_theta dtheta_r/dt)``, with a clamped integrator
  (anti-windup) and optional curvature feed-forward ``c v`` (off by default: a plain
  PID on the two image errors).
* :class:`PurePursuit`: steers along the circular arc through the robot to a target
  point on the path at distance ``lookahead`` [m] from the robot:
  ``omega = 2 v y_t / L^2``. The target comes from the path's ground points seen by the
  vision module (image observations); for feature observations (or when too few points
  are visible) from the circle through P_r = (H, -Z) with tangent angle -theta_r and
  curvature c, i.e. the path as the error model sees it.
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.agents import FrameAgent, Observation
from vpf_gym.envs.task import TaskSpec


class PIDController(FrameAgent):
    """PID on Z plus PD on theta_r; gains in SI units (see the module docstring).

    Defaults were chosen on the linearised error model (``dZ/dt ~ omega H + v theta_r``,
    ``dtheta_r/dt ~ omega - c v``) to be well damped at 0.05-0.2 m/s with Ts = 0.2 s.
    """

    def __init__(
        self,
        spec: TaskSpec,
        source: str = "auto",
        kp_z: float = 6.0,
        ki_z: float = 1.0,
        kd_z: float = 0.0,
        kp_theta: float = 1.5,
        kd_theta: float = 0.0,
        integral_limit: float = 0.2,
        feedforward: bool = False,
    ) -> None:
        super().__init__(spec, source)
        for name, val in (
            ("kp_z", kp_z),
            ("ki_z", ki_z),
            ("kd_z", kd_z),
            ("kp_theta", kp_theta),
            ("kd_theta", kd_theta),
            ("integral_limit", integral_limit),
        ):
            if not (isinstance(val, (int, float)) and val >= 0 and math.isfinite(val)):
                raise ValueError(f"PIDController.{name} must be a finite number >= 0, got {val!r}")
        self.kp_z, self.ki_z, self.kd_z = float(kp_z), float(ki_z), float(kd_z)  # [1/(m s)],...
        self.kp_theta, self.kd_theta = float(kp_theta), float(kd_theta)  # [1/s], [-]
        self.integral_limit = float(integral_limit)  # [m s] |int Z dt| clamp
        self.feedforward = bool(feedforward)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._integral = 0.0
        self._prev: tuple[float, float] | None = None

    def decide(self, o: Observation) -> float:
        self._integral = float(
            np.clip(self._integral + o.Z * self.dt, -self.integral_limit, self.integral_limit)
        )
        dz = dth = 0.0
        if self._prev is not None:
            dz = (o.Z - self._prev[0]) / self.dt
            dth = (o.theta_r - self._prev[1]) / self.dt
        self._prev = (o.Z, o.theta_r)
        om = -(self.kp_z * o.Z + self.ki_z * self._integral + self.kd_z * dz)
        om -= self.kp_theta * o.theta_r + self.kd_theta * dth
        if self.feedforward:
            om += o.curvature * self.speed
        return om


class PurePursuit(FrameAgent):
    """Pure pursuit on the visible path (see the module docstring).

    ``lookahead`` [m] is the distance from the robot's centre P to the target point; it
    is raised to at least the distance to P_r, the nearest path point the camera sees
    reliably.
    """

    def __init__(
        self,
        spec: TaskSpec,
        source: str = "auto",
        lookahead: float = 0.3,
        min_points: int = 5,
    ) -> None:
        super().__init__(spec, source)
        if not (isinstance(lookahead, (int, float)) and 0 < lookahead < 5):
            raise ValueError(f"PurePursuit.lookahead must be in (0, 5) m, got {lookahead!r}")
        self.lookahead = float(lookahead)
        self.min_points = int(min_points)
        self.last_target: np.ndarray | None = None

    def decide(self, o: Observation) -> float:
        pts = np.asarray(o.points, dtype=np.float64).reshape(-1, 2)
        lookahead = max(self.lookahead, math.hypot(self.H, o.Z))
        target = None
        if pts.shape[0] >= self.min_points:
            d = np.hypot(pts[:, 0], pts[:, 1])
            ahead = np.nonzero(d >= lookahead)[0]
            target = pts[ahead[0]] if ahead.size else pts[int(np.argmax(d))]
        if target is None:
            target = arc_target(self.H, o.Z, o.theta_r, o.curvature, lookahead)
        self.last_target = target
        dist2 = float(target @ target)
        return 2.0 * self.speed * float(target[1]) / max(dist2, 1e-9)


def arc_point(H: float, Z: float, theta_r: float, c: float, s: float) -> np.ndarray:
    """Point [m] in {R} at arc length ``s`` [m] past P_r on the model's local path.

    The local path is the circle (or line when c = 0) through P_r = (H, -Z) with
    heading -theta_r in {R} and curvature ``c`` [1/m] (> 0 bending left).
    """
    a = -theta_r
    if abs(c) < 1e-9:
        return np.array([H + s * math.cos(a), -Z + s * math.sin(a)])
    return np.array(
        [H + (math.sin(a + c * s) - math.sin(a)) / c, -Z - (math.cos(a + c * s) - math.cos(a)) / c]
    )


def arc_target(H: float, Z: float, theta_r: float, c: float, lookahead: float) -> np.ndarray:
    """First point of the local arc at distance ``lookahead`` [m] from P (bisection).

    Falls back to the farthest point of the first metre of arc if none is that far.
    """
    lo, hi = 0.0, 1.0
    if float(np.hypot(*arc_point(H, Z, theta_r, c, hi))) < lookahead:
        s = np.linspace(0.0, 1.0, 41)
        pts = np.array([arc_point(H, Z, theta_r, c, si) for si in s])
        return pts[int(np.argmax(np.hypot(pts[:, 0], pts[:, 1])))]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if float(np.hypot(*arc_point(H, Z, theta_r, c, mid))) < lookahead:
            lo = mid
        else:
            hi = mid
    return arc_point(H, Z, theta_r, c, hi)
