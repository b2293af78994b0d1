"""The visual path-following error model of the paper (eqs 9-15, 30, 40).

State ``x = [Z, theta_r]``, input ``u = d(theta_r)/dt`` (eq 15), parameters: the horizon
distance ``H`` [m] (from the camera), the forward speed ``v`` [m/s] (from the task) and
the path curvature ``c`` [1/m] at the horizon point P_r (from vision).

Sign conventions (shared with ``vpf_gym.paths`` and the env):

* Robot frame {R}: x forward, y left. ``Z`` [m] > 0 when the path crosses the horizon
  line on the robot's right (eq 4: ``P_r = P + H x_R - Z y_R``).
* ``theta_r`` [rad] = robot heading - path tangent heading at P_r (eq 6: the tangent T
  expressed in {R} is ``(cos theta_r, -sin theta_r)``), so ``theta_r > 0`` when the
  path tangent points to the robot's right.
* ``c`` [1/m] > 0 for left (counter-clockwise) turns, ``c = d psi_path / ds``.
* ``omega`` [rad/s] > 0 turns the robot left (counter-clockwise).

With these, eqs 9-10 hold exactly::

    dZ/dt       = omega H + (omega Z + v) tan(theta_r)                 (9)
    dtheta_r/dt = omega - c (v + omega Z) / cos(theta_r)               (10)

and solving eq 10 for omega with ``u = dtheta_r/dt`` gives eq 40::

    omega = (u cos(theta_r) + c v) / (cos(theta_r) - c Z)              (40)

Sign notes on the printed paper: derived from eqs 9-10, the equilibrium
(dZ/dt = dtheta_r/dt = 0) is ``omega = c v / (cos theta_r - c Z)`` (eq 12 prints
``+ c Z``) and ``sin(theta_r) = -H c`` for any Z (eq 14 prints ``+ H c``). This module
uses the derived forms; :func:`equilibrium_theta_r` returns ``-asin(H c)``.

Discretisation: the solver predicts over one sampling period ``Ts`` with classic RK4
and ``n_sub`` equal sub-steps (default 2). Two zero-order holds are offered:

* ``hold="u"`` (the paper's model, eq 15): ``u`` is constant over the period, so
  ``theta_r`` moves exactly by ``u Ts`` and omega varies inside the period via eq 40.
* ``hold="omega"``: omega is computed from ``u`` by eq 40 at the start of the period and
  then held, which is what the robot actually executes (the agent sends one omega per
  camera frame). Eqs 9-10 are then integrated with that constant omega.

Saturation (eq 41) and inverse kinematics (eq 42) act on the robot's commands, not on
the model, and live in :mod:`vpf_gym.kinematics`, shared with the simulator.

Every expression is written once against a tiny math backend so the CasADi (SX,
for the solver) and NumPy (for tests and simulation) versions cannot drift apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

Hold = Literal["u", "omega"]
HOLDS: tuple[str, ...] = ("u", "omega")


@dataclass(frozen=True)
class _Backend:
    """The handful of math functions the model needs, for NumPy or CasADi."""

    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    tan: Callable[[Any], Any]
    stack: Callable[[Sequence[Any]], Any]


_NP = _Backend(np.sin, np.cos, np.tan, lambda parts: np.array(parts, dtype=np.float64))
_CA = _Backend(ca.sin, ca.cos, ca.tan, lambda parts: ca.vertcat(*parts))


# ---------------------------------------------------------------------- expressions
def omega_from_u(u: Any, Z: Any, theta_r: Any, c: Any, v: Any, xp: _Backend = _NP) -> Any:
    """Eq 40: the rotational speed [rad/s] that realises ``dtheta_r/dt = u`` [rad/s].

    Singular where ``cos(theta_r) = c Z`` (the horizon point at the curve's centre);
    inside the camera's field of view (|Z| <= 0.1 m, |theta_r| <= 0.8 rad) this needs
    ``|c| >= 7 1/m``, which callers exclude by clipping the curvature.
    """
    cth = xp.cos(theta_r)
    return (u * cth + c * v) / (cth - c * Z)


def u_from_omega(omega: Any, Z: Any, theta_r: Any, c: Any, v: Any, xp: _Backend = _NP) -> Any:
    """Eq 10: ``dtheta_r/dt`` [rad/s] produced by a rotational speed ``omega`` [rad/s]."""
    return omega - c * (v + omega * Z) / xp.cos(theta_r)


def z_dot(omega: Any, Z: Any, theta_r: Any, v: Any, H: Any, xp: _Backend = _NP) -> Any:
    """Eq 9: dZ/dt [m/s] for rotational speed ``omega`` [rad/s] and speed ``v`` [m/s]."""
    return omega * H + (omega * Z + v) * xp.tan(theta_r)


def terminal_u(theta_r: Any, alpha: float) -> Any:
    """The terminal state-feedback law of section 3.1: ``u = -alpha theta_r`` [rad/s]."""
    return -alpha * theta_r


def terminal_omega(Z: Any, theta_r: Any, c: Any, v: Any, alpha: float, xp: _Backend = _NP) -> Any:
    """Eq 30: omega [rad/s] of the terminal law, ``(c v - a th cos th) / (cos th - c Z)``."""
    return omega_from_u(terminal_u(theta_r, alpha), Z, theta_r, c, v, xp)


def equilibrium_theta_r(c: float | np.ndarray, H: float) -> float | np.ndarray:
    """The error model's equilibrium heading [rad] on a curve: ``-asin(H c)``.

    Derived from eqs 9-10 (the printed eq 14 has the opposite sign, see the module
    docstring). ``H c`` is clipped to [-1, 1]: beyond that no equilibrium exists and
    the closest heading (+-pi/2) is returned.
    """
    return -np.arcsin(np.clip(np.asarray(H) * np.asarray(c), -1.0, 1.0))


def error_rhs(x: Any, u: Any, c: Any, v: Any, H: Any, xp: _Backend = _NP) -> Any:
    """Eq 15: ``dx/dt = [omega H + (omega Z + v) tan theta_r, u]`` with omega from eq 40."""
    Z, th = x[0], x[1]
    om = omega_from_u(u, Z, th, c, v, xp)
    return xp.stack([z_dot(om, Z, th, v, H, xp), u])


def kinematic_rhs(x: Any, omega: Any, c: Any, v: Any, H: Any, xp: _Backend = _NP) -> Any:
    """Eqs 9-10 with omega [rad/s] as the input (the plant's view of the error model)."""
    Z, th = x[0], x[1]
    return xp.stack([z_dot(omega, Z, th, v, H, xp), u_from_omega(omega, Z, th, c, v, xp)])


def _rk4(rhs: Callable[[Any], Any], x: Any, dt: float, n_sub: int) -> Any:
    h = dt / n_sub
    for _ in range(n_sub):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def discrete_step(
    x: Any,
    u: Any,
    c: Any,
    v: Any,
    H: Any,
    dt: float,
    n_sub: int = 2,
    hold: Hold = "u",
    xp: _Backend = _NP,
) -> Any:
    """One sampling period ``dt`` [s] of the error model, RK4 with ``n_sub`` sub-steps.

    ``hold="u"`` integrates eq 15 with ``u`` held; ``hold="omega"`` computes omega by
    eq 40 at the start of the period and integrates eqs 9-10 with it held.
    """
    if hold == "u":
        return _rk4(lambda s: error_rhs(s, u, c, v, H, xp), x, dt, n_sub)
    if hold == "omega":
        om = omega_from_u(u, x[0], x[1], c, v, xp)
        return _rk4(lambda s: kinematic_rhs(s, om, c, v, H, xp), x, dt, n_sub)
    raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")


# ---------------------------------------------------------------------- model object
@dataclass(frozen=True)
class ErrorModel:
    """The discretised error model with its sampling settings.

    ``dt`` [s] is the sampling period Ts, ``n_sub`` the RK4 sub-steps per period and
    ``hold`` the zero-order-hold choice (see the module docstring). The model's
    parameters ``c`` [1/m], ``v`` [m/s] and ``H`` [m] are call arguments so that one
    compiled solver serves every camera and speed.
    """

    dt: float = 0.2  # [s] Ts
    n_sub: int = 2  # [-] RK4 sub-steps per period
    hold: Hold = "u"

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"ErrorModel.dt must be a finite number > 0 s, got {self.dt!r}")
        if isinstance(self.n_sub, bool) or not isinstance(self.n_sub, int) or self.n_sub < 1:
            raise ValueError(f"ErrorModel.n_sub must be an int >= 1, got {self.n_sub!r}")
        if self.hold not in HOLDS:
            raise ValueError(f"ErrorModel.hold must be one of {HOLDS}, got {self.hold!r}")

    # NumPy --------------------------------------------------------------------------
    def step(self, x: np.ndarray, u: float, c: float, v: float, H: float) -> np.ndarray:
        """Next state ``[Z, theta_r]`` after one period (NumPy)."""
        return discrete_step(
            np.asarray(x, dtype=np.float64),
            float(u),
            float(c),
            float(v),
            float(H),
            self.dt,
            self.n_sub,
            self.hold,
            _NP,
        )

    def rollout(
        self, x0: np.ndarray, u_seq: np.ndarray, c: float | np.ndarray, v: float, H: float
    ) -> np.ndarray:
        """States ``(len(u_seq) + 1, 2)`` from ``x0`` under ``u_seq`` (NumPy).

        ``c`` is a scalar (held over the horizon) or one curvature per step.
        """
        u_seq = np.asarray(u_seq, dtype=np.float64).ravel()
        cs = np.broadcast_to(np.asarray(c, dtype=np.float64), u_seq.shape)
        out = np.empty((u_seq.size + 1, 2))
        out[0] = x0
        for k in range(u_seq.size):
            out[k + 1] = self.step(out[k], u_seq[k], cs[k], v, H)
        return out

    # CasADi -------------------------------------------------------------------------
    def casadi_step(self, x: ca.SX, u: ca.SX, c: ca.SX, v: ca.SX, H: ca.SX) -> ca.SX:
        """Next state as a CasADi SX expression."""
        return discrete_step(x, u, c, v, H, self.dt, self.n_sub, self.hold, _CA)

    def casadi_function(self) -> ca.Function:
        """``F(x[2], u, c, v, H) -> x_next[2]`` as a CasADi SX Function."""
        x = ca.SX.sym("x", 2)
        u, c, v, H = (ca.SX.sym(n) for n in ("u", "c", "v", "H"))
        return ca.Function(
            "error_step",
            [x, u, c, v, H],
            [self.casadi_step(x, u, c, v, H)],
            ["x", "u", "c", "v", "H"],
            ["x_next"],
        )


CA_BACKEND = _CA
NP_BACKEND = _NP
