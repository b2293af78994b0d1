"""The NMPC problem as a CasADi NLP: single-shooting transcription of NC, SC and FC.

Transcription (all variants). Single shooting over ``Tp`` samples of ``Ts``: decision
variables ``u_0 .. u_{Tc-1}`` (``u_k = dtheta_r/dt`` [rad/s], held at ``u_{Tc-1}`` after
the control horizon), states ``x_k = [Z_k, theta_r_k]`` predicted by
:class:`~vpf_gym.mpc_agents.model.ErrorModel` (RK4). The stage cost eq 21 is integrated
over the horizon (eq 16) with one sample per period::

    J = Ts sum_{k=1..Tp} (x_k - r_k)' Q (x_k - r_k) + Ts sum_{k=0..Tp-1} R u_k^2  [+ V(x_Tp)]

``r_k = 0`` with ``reference="zero"`` (the paper, eq 21) or ``r_k = [0, -asin(H c_k)]``
with ``reference="equilibrium"`` (the model's equilibrium on a curve; eq 14 as printed
says ``+asin(H c)``, a sign slip, see :mod:`~vpf_gym.mpc_agents.model`). The factor Ts
makes the sum an approximation of the integral, which is what eq 27 (derived in
continuous time) assumes when it compares F with the terminal cost V.

Constraints: ``|u_k| <= u_max`` (eq 34), ``|Z_k| <= Z_max`` and ``|theta_r_k| <=
theta_max`` for k = 1..Tp (eq 35; the measured x_0 is not constrained, it is data).
The curvature ``c`` is a parameter per prediction step (constant over the horizon as in
the paper, or a preview) and is clipped to ``|c| <= c_max`` so that eq 40 stays far from
its singularity ``cos(theta_r) = c Z`` inside the field of view.

Variants:

* **NC** (eqs 32-35): the above.
* **SC** (eqs 16-31): adds the terminal cost ``V = 1/2 (x_T - r_T)' P (x_T - r_T)``
  (eq 22), the terminal region ``theta_T^2 - Z_T^2 >= 0`` (eq 28, |theta_T| >= |Z_T|
  squared to be smooth) and ``p11 Z_T (omega_T H + (omega_T Z_T + v) tan theta_T) <= 0``
  (eq 29) with ``omega_T`` of the terminal law (eq 30), and ``|omega_T| <= omega_max``
  (eq 31). Both terminal-region conditions are the printed ones, about the origin,
  whatever the stage-cost reference. Construction checks eq 27,
  ``alpha p22 - q22 - r11 alpha^2 >= q11``, and raises ``ValueError`` otherwise.
* **FC** (eqs 32-39, Algorithm 1): input bounds lifted (``fc_u_max``; the large u
  becomes omega by eq 40 and is saturated by eq 41 afterwards), and the state bounds
  relaxed every sample. ``fc_u_max`` defaults to no bound at all, as the paper
  describes ("high values are allowed"); a finite value is accepted.

Besides the NLP, :func:`build_problem` builds the bound computation of Algorithm 1
(steps 1-4, see :mod:`~vpf_gym.mpc_agents.nmpc`) and the KKT check at a returned plan,
as CasADi Functions shared by every solver backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from vpf_gym.mpc_agents.model import CA_BACKEND, ErrorModel, omega_from_u, z_dot
from vpf_gym.mpc_agents.nmpc_config import NMPCConfig

N_PARAM_FIXED = 4  # p = [Z0, theta0, v, H, c_0 .. c_{Tp-1} (, s_theta, s_Z for SC)]
# SC's terminal-region branches (s_theta, s_Z), the last two parameters of p.
SC_BRANCHES: tuple[tuple[float, float], ...] = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


def sign(value: float) -> float:
    """-1.0 for a negative value, else 1.0 (a branch sign; 0 counts as positive)."""
    return -1.0 if value < 0 else 1.0


@dataclass
class Problem:
    """The symbolic pieces shared by all backends."""

    solver_nlp: dict[str, ca.SX]
    bounds_fn: ca.Function
    post_fn: ca.Function
    n_u: int
    n_g: int
    n_p: int
    tp: int
    extra_lbg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extra_ubg: np.ndarray = field(default_factory=lambda: np.zeros(0))


def build_problem(cfg: NMPCConfig) -> Problem:
    model = ErrorModel(cfg.dt, cfg.n_sub, cfg.hold)
    tp, tc = cfg.horizon, cfg.control_horizon
    n_p = N_PARAM_FIXED + tp + (2 if cfg.variant == "SC" else 0)
    w = ca.SX.sym("u", tc)
    p = ca.SX.sym("p", n_p)
    x0, v, h, c = p[0:2], p[2], p[3], p[4 : 4 + tp]
    q11, q22 = cfg.q

    def reference(ck: ca.SX) -> ca.SX:
        if cfg.reference == "zero":
            return ca.SX.zeros(2)
        return ca.vertcat(0, -ca.asin(ca.fmin(ca.fmax(h * ck, -1), 1)))

    def rollout(u: ca.SX) -> list[ca.SX]:
        xs, x = [], x0
        for k in range(tp):
            x = model.casadi_step(x, u[min(k, tc - 1)], c[k], v, h)
            xs.append(x)
        return xs

    xs = rollout(w)
    cost: Any = 0  # a CasADi SX expression from the first stage on
    for k in range(tp):
        e = xs[k] - reference(c[k])
        cost += q11 * e[0] ** 2 + q22 * e[1] ** 2 + cfg.r * w[min(k, tc - 1)] ** 2
    cost = cfg.dt * cost
    g_states = ca.vertcat(*xs)
    g = g_states
    extra_lbg, extra_ubg = np.zeros(0), np.zeros(0)
    if cfg.variant == "SC":
        p11, p22 = cfg.p
        e_t = xs[-1] - reference(c[tp - 1])
        cost += 0.5 * (p11 * e_t[0] ** 2 + p22 * e_t[1] ** 2)  # eq 22
        z_t, th_t = xs[-1][0], xs[-1][1]
        s_th, s_z = p[4 + tp], p[5 + tp]  # branch signs, +-1 (see SC_BRANCHES)
        om_t = omega_from_u(-cfg.alpha * th_t, z_t, th_t, c[tp - 1], v, CA_BACKEND)  # eq 30
        g = ca.vertcat(
            g,
            s_th * th_t - z_t,  # eq 28 on branch s_th: s_th theta_T >= |Z_T|
            s_th * th_t + z_t,
            s_z * z_t,  # eq 29 on branch s_z: sign(Z_T) = s_z and s_z dZ_T/dt <= 0
            s_z * z_dot(om_t, z_t, th_t, v, h, CA_BACKEND),
            om_t,  # eq 31
        )
        extra_lbg = np.array([0.0, 0.0, 0.0, -np.inf, -cfg.omega_max])
        extra_ubg = np.array([np.inf, np.inf, np.inf, 0.0, cfg.omega_max])
    n_g = int(g.numel())

    # Bounds of Algorithm 1 (steps 1-4); NC/SC call it with relax = 0.
    w0 = ca.SX.sym("w0", tc)
    xb_nom, xb_fov, xb_tol = (ca.SX.sym(n, 2) for n in ("xb_nom", "xb_fov", "xb_tol"))
    relax = ca.SX.sym("relax")
    cand = rollout(w0)
    xe_max = ca.fabs(x0)
    for xk in cand:
        xe_max = ca.fmax(xe_max, ca.fabs(xk))
    relaxed = ca.fmin(ca.fmax(xb_nom, xe_max + xb_tol), xb_fov)
    x_bound = relax * relaxed + (1 - relax) * xb_nom
    lbg = ca.vertcat(ca.repmat(-x_bound, tp, 1), ca.DM(extra_lbg))
    ubg = ca.vertcat(ca.repmat(x_bound, tp, 1), ca.DM(extra_ubg))
    bounds_fn = ca.Function(
        "vpf_bounds", [w0, p, xb_nom, xb_fov, xb_tol, relax], [lbg, ubg, x_bound]
    )

    # KKT check and outputs at the returned plan.
    lam_x, lam_g = ca.SX.sym("lam_x", tc), ca.SX.sym("lam_g", n_g)
    lbx, ubx = ca.SX.sym("lbx", tc), ca.SX.sym("ubx", tc)
    lbg_s, ubg_s = ca.SX.sym("lbg", n_g), ca.SX.sym("ubg", n_g)
    viol = ca.vertcat(
        ca.fmax(lbx - w, 0), ca.fmax(w - ubx, 0), ca.fmax(lbg_s - g, 0), ca.fmax(g - ubg_s, 0)
    )
    grad_lag = ca.gradient(cost, w) + ca.jtimes(g, w, lam_g, True) + lam_x
    omega0 = omega_from_u(w[0], x0[0], x0[1], c[0], v, CA_BACKEND)
    post_fn = ca.Function(
        "vpf_post",
        [w, p, lam_x, lam_g, lbx, ubx, lbg_s, ubg_s],
        [ca.mmax(viol), ca.norm_inf(grad_lag), g_states, omega0, cost],
    )
    return Problem(
        {"x": w, "p": p, "f": cost, "g": g},
        bounds_fn,
        post_fn,
        tc,
        n_g,
        n_p,
        tp,
        extra_lbg,
        extra_ubg,
    )
