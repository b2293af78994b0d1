"""NMPC on the visual error model: the paper's Nominal, Stable and Feasible cases.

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

Algorithm 1 is an image missing from the text; this is the interpretation implemented
here, from section 3.2 and eqs 38-39. At every sample:

1. Take the candidate plan: the previous optimal plan shifted by one sample (its last
   input repeated), or zeros at the first sample / after a reset.
2. Predict the states of the candidate plan from the measured x_0 with the model.
3. ``x_e^max`` = the componentwise largest |state error| over x_0 and that prediction.
4. ``x^bound = min(max(x^nominal, x_e^max + x_tol), x^FOV)`` (eq 38, with eq 39
   ``x^bound in X`` read as "never beyond the camera's field-of-view limits"
   ``Z = +-0.1 m``, ``theta_r = +-0.8 rad``). The max with the nominal (paper) bounds
   makes it a relaxation: bounds are never tighter than the nominal ones. By
   construction the candidate plan satisfies these bounds unless it leaves the field
   of view, so the problem is feasible whenever the candidate is.
5. Solve with these bounds (no penalty in the cost, as the paper insists).
6. If that fails, solve again with the bounds at the field-of-view limits, from up to
   three cold starts (zero plan; the terminal law; theta_r straight back to 0), zero
   multipliers, keeping the first success; if the SQP still fails, hand that problem
   to IPOPT (counted in ``counters.ipopt_rescue``: a local SQP can stall on feasible
   problems at the corners of the field of view, about 3 in 10,000 random states).

Solver: CasADi ``nlpsol`` with ``sqpmethod`` + ``qrqp`` (active-set SQP, like the
paper's DONLP2), exact Hessian with its negative eigenvalues clipped (convex QPs),
warm started from the shifted previous solution and multipliers. The solver, the
bound computation of steps 2-4 and a KKT check are generated as C and compiled once
(:mod:`~vpf_gym.mpc_agents.codegen`) when a compiler is present, else evaluated by
CasADi's virtual machine, about 2x slower (a ``RuntimeWarning`` says so, once per
process); ``solver="ipopt"`` builds the same problem for IPOPT as a
reference. Nothing is printed.

Failure handling: :meth:`NMPCController.solve` never raises. When the solve fails (the
KKT check is not met: infeasible, iteration limit, numerical trouble, or an exception)
``on_failure`` decides what is applied:

* ``"fallback"`` (default): the next input of the last successful plan (shifted plan)
  while one is left, then the terminal law ``u = -alpha theta_r`` (clipped to the input
  bound). This is safer than what the paper's controllers did.
* ``"saturate"``: the paper's behaviour. Section 3.2: "If for some reason the reference
  path leaves the camera's field of view, the feasibility will be lost holding the
  control actions to the limits specified in U causing instability." The input is held
  at the bound of U in the direction of the solver's last iterate (of ``-theta_r`` when
  that iterate is zero or not finite): ``u = +-u_max``.

Each event is counted in :attr:`NMPCController.counters`; :attr:`SolveReport.stages`
and :attr:`SolveReport.iterations` say how much solver work a call took (the platform
compute model of :mod:`vpf_gym.platform` charges for it).
"""

from __future__ import annotations

import logging
import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import casadi as ca
import numpy as np

from vpf_gym.config import PAPER_BOUNDS, PAPER_VIEW_WINDOW
from vpf_gym.mpc_agents import codegen
from vpf_gym.mpc_agents.model import CA_BACKEND, HOLDS, ErrorModel, Hold, omega_from_u, z_dot

LOG = logging.getLogger(__name__)

NO_COMPILER_WARNING = (
    "no C compiler found ({searched}); NMPC runs CasADi's uncompiled solver, about 2x "
    "slower; install a C compiler (e.g. apt-get install gcc) to compile it"
)
_warned_no_compiler = False  # the warning is given once per process, not per controller


def _warn_no_compiler() -> None:
    """Say, once per process, that the solver runs uncompiled and how to fix it."""
    global _warned_no_compiler
    if _warned_no_compiler:
        return
    _warned_no_compiler = True
    cc = os.environ.get("CC")
    searched = f"$CC={cc!r}" if cc else "cc/gcc/clang"
    warnings.warn(NO_COMPILER_WARNING.format(searched=searched), RuntimeWarning, stacklevel=4)


Variant = Literal["NC", "SC", "FC"]
VARIANTS: tuple[str, ...] = ("NC", "SC", "FC")
REFERENCES: tuple[str, ...] = ("zero", "equilibrium")
SOLVERS: tuple[str, ...] = ("sqp", "ipopt")
ON_FAILURE: tuple[str, ...] = ("fallback", "saturate")

_ITER_SYMBOL = "vpf_sqp_iterations"
_N_PARAM_FIXED = 4  # p = [Z0, theta0, v, H, c_0 .. c_{Tp-1} (, s_theta, s_Z for SC)]


@dataclass(frozen=True)
class NMPCConfig:
    """Settings of one NMPC controller; the defaults are the paper's (section 4).

    Weights are diagonals: ``Q = diag(q)``, ``R = r``, ``P = diag(p)`` (eqs 24-26).
    """

    variant: Variant = "NC"
    dt: float = 0.2  # [s] Ts
    horizon: int = 3  # [samples] Tp
    control_horizon: int = 3  # [samples] Tc <= Tp
    q: tuple[float, float] = (10.0, 1.0)  # [1/m^2, 1/rad^2] diag Q (eq 43)
    r: float = 0.2  # [s^2/rad^2] R (eq 44)
    u_max: float = 0.2  # [rad/s] |u| bound of NC and SC
    x_max: tuple[float, float] = PAPER_BOUNDS  # [m, rad] nominal |Z|, |theta_r| bounds
    p: tuple[float, float] = (100.0, 100.0)  # [-] diag P of the terminal cost (SC)
    alpha: float = 2.0  # [1/s] terminal law u = -alpha theta_r (SC, and the fallback)
    omega_max: float = 2.0  # [rad/s] eq 31 / eq 41 limit, from RobotConfig.omega_max
    fov: tuple[float, float] = PAPER_VIEW_WINDOW  # [m, rad] field-of-view limits (eq 39, FC)
    x_tol: tuple[float, float] = (0.01, 0.05)  # [m, rad] FC tolerance x_tol (eq 38)
    fc_u_max: float = math.inf  # [rad/s] FC's lifted |u| bound (none by default)
    c_max: float = 5.0  # [1/m] curvature clip (keeps eq 40 regular in the FOV)
    reference: Literal["zero", "equilibrium"] = "zero"
    n_sub: int = 2  # [-] RK4 sub-steps per period
    hold: Hold = "u"  # zero-order hold of the prediction model (see model.py)
    solver: Literal["sqp", "ipopt"] = "sqp"
    compile: bool | None = None  # None: compile when a C compiler exists
    max_iter: int = 30  # [-] SQP iteration limit
    tol: float = 1e-9  # [-] SQP primal and dual tolerance
    kkt_tol: tuple[float, float] = (1e-6, 1e-5)  # [-] (primal, dual) residual for success
    on_failure: Literal["fallback", "saturate"] = "fallback"  # see the module docstring

    def __post_init__(self) -> None:
        _check(self.variant in VARIANTS, "variant", f"one of {VARIANTS}", self.variant)
        _check(self.reference in REFERENCES, "reference", f"one of {REFERENCES}", self.reference)
        _check(self.solver in SOLVERS, "solver", f"one of {SOLVERS}", self.solver)
        _check(self.hold in HOLDS, "hold", f"one of {HOLDS}", self.hold)
        _check(self.compile in (None, True, False), "compile", "None, True or False", self.compile)
        _check(self.on_failure in ON_FAILURE, "on_failure", f"one of {ON_FAILURE}", self.on_failure)
        for name in ("horizon", "control_horizon", "n_sub", "max_iter"):
            val = getattr(self, name)
            _check(
                isinstance(val, int) and not isinstance(val, bool) and val >= 1,
                name,
                "an int >= 1",
                val,
            )
        _check(
            self.control_horizon <= self.horizon,
            "control_horizon",
            f"<= horizon ({self.horizon})",
            self.control_horizon,
        )
        for name in ("dt", "r", "u_max", "alpha", "omega_max", "fc_u_max", "c_max", "tol"):
            val = getattr(self, name)
            _check(_num(val) and val > 0 and not math.isnan(val), name, "a number > 0", val)
        for name in ("q", "x_max", "p", "fov", "x_tol", "kkt_tol"):
            val = getattr(self, name)
            ok = isinstance(val, Sequence) and len(val) == 2 and all(_num(e) for e in val)
            _check(ok, name, "a pair of numbers", val)
            lo = 0.0 if name == "x_tol" else None
            if lo is not None:
                _check(
                    all(e >= 0 and math.isfinite(e) for e in val),
                    name,
                    "a pair of finite numbers >= 0",
                    val,
                )
            else:
                _check(all(e > 0 for e in val), name, "a pair of numbers > 0", val)
            object.__setattr__(self, name, (float(val[0]), float(val[1])))
        if self.variant == "FC":
            _check(
                all(m <= f for m, f in zip(self.x_max, self.fov, strict=True)),
                "x_max",
                f"within the field-of-view limits fov={self.fov}",
                self.x_max,
            )
        if self.variant == "SC":
            q11, q22 = self.q
            p22 = self.p[1]
            lhs = self.alpha * p22 - q22 - self.r * self.alpha**2
            if lhs < q11:
                raise ValueError(
                    "NMPCConfig: the stable case needs eq 27, alpha*p22 - q22 - r*alpha^2 >= "
                    f"q11; got {self.alpha}*{p22} - {q22} - {self.r}*{self.alpha}^2 = "
                    f"{lhs:.6g} < q11 = {q11}. Raise p22 or change alpha, q or r."
                )

    @property
    def fixed_bounds(self) -> bool:
        """False only for FC, whose state bounds change every sample."""
        return self.variant != "FC"

    @property
    def input_bound(self) -> float:
        """|u| bound [rad/s] used by the solver."""
        return self.fc_u_max if self.variant == "FC" else self.u_max


def _num(val: Any) -> bool:
    return isinstance(val, (int, float)) and not isinstance(val, bool)


def _check(ok: bool, name: str, allowed: str, got: Any) -> None:
    if not ok:
        raise ValueError(f"NMPCConfig.{name} must be {allowed}, got {got!r}")


@dataclass
class SolveReport:
    """What one call of :meth:`NMPCController.solve` did (nothing is printed).

    ``u`` [rad/s] is the input applied (first of ``u_plan``), ``omega_raw`` its eq-40
    rotational speed and ``omega`` that speed saturated by eq 41. ``x_bound`` [m, rad]
    are the state bounds used and ``relaxation`` how far they exceed the nominal ones
    (FC). ``constraint_violation`` is the largest violation of those bounds at the
    returned plan; ``dual_residual`` the KKT stationarity residual. ``fallback`` is
    ``None``, ``"shifted"`` (the previous plan, shifted), ``"terminal_law"`` or
    ``"saturated"`` (``on_failure="saturate"``). ``stages`` counts the NLP solves the
    call started (SC's terminal-region branches, FC's second-stage restarts, an IPOPT
    rescue), ``iterations`` their SQP iterations in total.
    """

    status: str
    success: bool
    iterations: int  # [-] SQP iterations; -1 when the compiled code cannot tell
    solve_time: float  # [s] wall time of the numerical work of this call
    constraint_violation: float
    dual_residual: float
    cost: float  # J at the returned plan (nan when the solve failed)
    u_plan: np.ndarray  # [rad/s] (Tc,)
    x_pred: np.ndarray  # [m, rad] (Tp, 2) predicted states of the solver's plan
    x_bound: np.ndarray  # [m, rad] (2,)
    relaxation: np.ndarray  # [m, rad] (2,) x_bound - nominal bound, >= 0
    second_stage: bool  # FC: re-solved with the field-of-view bounds
    u: float  # [rad/s]
    omega_raw: float  # [rad/s] eq 40
    omega: float  # [rad/s] eq 41
    fallback: str | None = None
    backend: str = ""
    stages: int = 1  # [-] NLP solves started by this call


@dataclass
class Counters:
    """Event counts of a controller since its construction (never reset by reset())."""

    solves: int = 0
    failures: int = 0
    exceptions: int = 0
    shifted: int = 0
    fallback: int = 0
    saturated: int = 0
    second_stage: int = 0
    ipopt_rescue: int = 0
    relaxed: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class _Problem:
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


def _build_problem(cfg: NMPCConfig) -> _Problem:
    model = ErrorModel(cfg.dt, cfg.n_sub, cfg.hold)
    tp, tc = cfg.horizon, cfg.control_horizon
    n_p = _N_PARAM_FIXED + tp + (2 if cfg.variant == "SC" else 0)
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
        s_th, s_z = p[4 + tp], p[5 + tp]  # branch signs, +-1 (see _SC_BRANCHES)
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
    return _Problem(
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


def _sqp_options(cfg: NMPCConfig) -> dict[str, Any]:
    return {
        "qpsol": "qrqp",
        # qrqp's default of 1000 iterations lets a degenerate QP cycle for milliseconds;
        # 3 variables and <= 11 constraints never need more than a few dozen.
        "qpsol_options": {
            "print_iter": False,
            "print_header": False,
            "print_info": False,
            "max_iter": 50,
            "error_on_fail": False,
        },
        "hessian_approximation": "exact",
        "convexify_strategy": "eigen-clip",
        "max_iter": cfg.max_iter,
        "tol_pr": cfg.tol,
        "tol_du": cfg.tol,
        "print_time": False,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "error_on_fail": False,
    }


def _ipopt_options(cfg: NMPCConfig) -> dict[str, Any]:
    return {
        "print_time": False,
        "error_on_fail": False,
        "ipopt": {
            "print_level": 0,
            "sb": "yes",
            "tol": 1e-12,
            "acceptable_tol": 1e-10,
            "max_iter": 500,
            "mu_strategy": "adaptive",
        },
    }


def _count_iterations_patch(source: str) -> str:
    """Make the generated SQP loop publish its iteration count in a global.

    The generated code has no stats output; this adds ``long long vpf_sqp_iterations``
    incremented once per loop pass (the loop runs iterations + 1 times). If the
    expected loop marker is missing (another CasADi version) the source is unchanged
    and iterations are reported as -1.
    """
    marker = "/* MAIN OPTIMIZATION LOOP */\n  while (1) {"
    if source.count(marker) != 1:
        return source
    source = source.replace(marker, f"{_ITER_SYMBOL} = -1;\n  {marker}\n    {_ITER_SYMBOL}++;")
    return f"long long {_ITER_SYMBOL} = 0;\n" + source


@dataclass(frozen=True)
class _Layout:
    """Slices of the flat input and output vectors of the generated step function.

    Input:  [w0 | p | lbx | ubx | xb_nom | xb_fov | xb_tol | relax | lam_x0 | lam_g0]
    Output: [w | f | lam_x | lam_g | pr_inf | du_inf | x_bound | x_pred | omega0]
    One flat vector each way keeps the Python-side conversion to one array per call.
    """

    n_u: int
    n_p: int
    n_g: int
    tp: int

    def _slices(self, sizes: Sequence[int]) -> list[slice]:
        out, i = [], 0
        for n in sizes:
            out.append(slice(i, i + n))
            i += n
        return out

    @property
    def inputs(self) -> list[slice]:
        u, p, g = self.n_u, self.n_p, self.n_g
        return self._slices([u, p, u, u, 2, 2, 2, 1, u, g])

    @property
    def outputs(self) -> list[slice]:
        u, g = self.n_u, self.n_g
        return self._slices([u, 1, u, g, 1, 1, 2, 2 * self.tp, 1])


def _step_function(solver: ca.Function, prob: _Problem) -> ca.Function:
    """bounds (Algorithm 1) -> solver -> KKT check, as one flat-in flat-out Function."""
    lay = _Layout(prob.n_u, prob.n_p, prob.n_g, prob.tp)
    n_in = lay.inputs[-1].stop
    z = ca.MX.sym("z", n_in)
    w0, p, lbx, ubx, xb_nom, xb_fov, xb_tol, relax, lam_x0, lam_g0 = (z[s] for s in lay.inputs)
    lbg, ubg, x_bound = prob.bounds_fn(w0, p, xb_nom, xb_fov, xb_tol, relax)
    sol = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=lam_x0, lam_g0=lam_g0)
    pr_inf, du_inf, x_pred, omega0, _ = prob.post_fn(
        sol["x"], p, sol["lam_x"], sol["lam_g"], lbx, ubx, lbg, ubg
    )
    out = ca.vertcat(
        sol["x"], sol["f"], sol["lam_x"], sol["lam_g"], pr_inf, du_inf, x_bound, x_pred, omega0
    )
    return ca.Function("vpf_step", [z], [out], ["z"], ["out"])


class NMPCController:
    """One NC, SC or FC controller; see the module docstring for the formulation.

    Call :meth:`solve` once per sample with the measured state, curvature, speed and
    horizon distance; it returns a :class:`SolveReport` and never raises.
    """

    def __init__(self, config: NMPCConfig | None = None, **overrides: Any) -> None:
        cfg = config or NMPCConfig()
        self.config: NMPCConfig = replace(cfg, **overrides) if overrides else cfg
        cfg = self.config
        self._prob = _build_problem(cfg)
        self.counters = Counters()
        self._stages = 0  # NLP solves started by the current call
        self.backend = ""
        self._iter_ref: Any = None
        self._make_backend()
        lay = self._layout
        self._z = self._step.inputs[0]
        self._out = self._step.outputs[0]
        (
            self._w0,
            self._p,
            lbx,
            ubx,
            xb_nom,
            xb_fov,
            xb_tol,
            self._relax,
            self._lam_x,
            self._lam_g,
        ) = (self._z[s] for s in lay.inputs)
        lbx[:], ubx[:] = -cfg.input_bound, cfg.input_bound
        self._xb_nom_in = xb_nom
        xb_nom[:], xb_fov[:], xb_tol[:] = cfg.x_max, cfg.fov, cfg.x_tol
        (
            self._o_w,
            self._o_f,
            self._o_lam_x,
            self._o_lam_g,
            self._o_pr,
            self._o_du,
            self._o_xb,
            self._o_xpred,
            self._o_om,
        ) = (self._out[s] for s in lay.outputs)
        self._xb_nom = np.array(cfg.x_max)
        self._plan: np.ndarray | None = None  # last successful plan
        self._plan_age = 0  # samples since that plan was computed
        self._branch: tuple[float, float] | None = None  # SC terminal-region branch
        self._rescue: ca.Function | None = None  # FC's IPOPT last resort, built lazily
        self.last_report: SolveReport | None = None

    # ------------------------------------------------------------------ backends
    def _make_backend(self) -> None:
        cfg, prob = self.config, self._prob
        if cfg.solver == "ipopt":
            solver = ca.nlpsol("vpf_solver", "ipopt", prob.solver_nlp, _ipopt_options(cfg))
        else:
            solver = ca.nlpsol("vpf_solver", "sqpmethod", prob.solver_nlp, _sqp_options(cfg))
        step = _step_function(solver, prob)
        self._layout = _Layout(prob.n_u, prob.n_p, prob.n_g, cfg.horizon)
        lib_path = None
        if cfg.solver == "sqp" and cfg.compile is not False:
            cc = codegen.find_compiler()
            if cc is None:
                _warn_no_compiler()
            else:
                lib_path = codegen.build_library(
                    [step], "vpf_nmpc", patch=_count_iterations_patch, compiler=cc
                )
            if lib_path is None and cfg.compile is True:
                LOG.warning(
                    "compile=True but no compiled solver could be built; "
                    "using the uncompiled solver"
                )
        self._stats_fn: ca.Function | None = None
        if lib_path is not None:
            lib = codegen.load_library(lib_path)
            self._step: codegen.CompiledFunction | codegen.InterpretedFunction = (
                codegen.CompiledFunction(lib, step)
            )
            self._iter_ref = codegen.int_symbol(lib, _ITER_SYMBOL)
            self.backend = "sqp-compiled"
        else:
            self._step = codegen.InterpretedFunction(step)
            self._stats_fn = step
            self.backend = "ipopt" if cfg.solver == "ipopt" else "sqp"

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the warm start and the previous plan (new episode)."""
        self._w0[:] = 0.0
        self._lam_x[:] = 0.0
        self._lam_g[:] = 0.0
        self._plan = None
        self._plan_age = 0
        self._branch = None
        self.last_report = None

    def solve(
        self,
        x0: Sequence[float] | np.ndarray,
        c: float | Sequence[float] | np.ndarray,
        v: float,
        H: float,
    ) -> SolveReport:
        """Compute the input for the measured state; never raises.

        ``x0 = [Z, theta_r]`` [m, rad]; ``c`` [1/m] a scalar (held over the horizon) or
        ``Tp`` previewed values; ``v`` [m/s] forward speed; ``H`` [m] horizon distance.
        """
        cfg = self.config
        self.counters.solves += 1
        t0 = time.perf_counter()
        try:
            report = self._solve(x0, c, v, H, t0)
        except Exception as exc:
            LOG.debug("NMPC solve raised %r; using the fallback", exc)
            self.counters.exceptions += 1
            report = self._failed_report(f"exception: {exc!r}", t0, x0, c, v)
        if not report.success:
            self.counters.failures += 1
            self._apply_fallback(report, x0, c, v)
        report.omega = (
            float(np.clip(report.omega_raw, -cfg.omega_max, cfg.omega_max))
            if math.isfinite(report.omega_raw)
            else 0.0
        )
        self.last_report = report
        return report

    # ------------------------------------------------------------------ internals
    def _set_params(self, x0: Any, c: Any, v: float, H: float) -> None:
        p = self._p
        p[0], p[1] = x0[0], x0[1]
        p[2], p[3] = v, H
        cs = p[_N_PARAM_FIXED : _N_PARAM_FIXED + self.config.horizon]
        cs[:] = c
        np.clip(cs, -self.config.c_max, self.config.c_max, out=cs)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"non-finite NMPC input: x0={x0!r}, c={c!r}, v={v!r}, H={H!r}")

    def _solve_stage(self, relax: float) -> tuple[int, bool, str]:
        """One bounds + solve + KKT pass; returns (iterations, success, status)."""
        cfg = self.config
        self._stages += 1
        self._relax[0] = relax
        ret = self._step()
        pr_inf, du_inf = float(self._o_pr[0]), float(self._o_du[0])
        if self._stats_fn is not None:
            stats = self._stats_fn.stats()
            iters = int(stats.get("iter_count", -1))
            status = str(stats.get("return_status", "unknown"))
        else:
            iters = int(self._iter_ref.value) if self._iter_ref is not None else -1
            status = "Maximum_Iterations_Exceeded" if iters >= cfg.max_iter else "KKT_Not_Met"
            if ret != 0:
                status = f"Error_{ret}"
        ok = (
            ret == 0
            and math.isfinite(pr_inf)
            and math.isfinite(du_inf)
            and pr_inf <= cfg.kkt_tol[0]
            and du_inf <= cfg.kkt_tol[1]
            and bool(np.all(np.isfinite(self._o_w)))
        )
        if ok and self._stats_fn is None:
            status = "Solve_Succeeded"
        return iters, ok, status

    def _rescue_with_ipopt(self) -> tuple[bool, str, int]:
        """FC: solve the field-of-view-bounded problem with IPOPT into the output buffers."""
        cfg, prob = self.config, self._prob
        self.counters.ipopt_rescue += 1
        self._stages += 1
        if self._rescue is None:
            self._rescue = ca.nlpsol("vpf_rescue", "ipopt", prob.solver_nlp, _ipopt_options(cfg))
        w0 = np.zeros(prob.n_u)
        lbg, ubg, x_bound = prob.bounds_fn(w0, self._p, cfg.fov, cfg.fov, cfg.x_tol, 0.0)
        lbx = np.full(prob.n_u, -cfg.input_bound)
        ubx = -lbx
        sol = self._rescue(x0=w0, p=self._p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = self._rescue.stats()
        pr, du, x_pred, om, cost = prob.post_fn(
            sol["x"], self._p, sol["lam_x"], sol["lam_g"], lbx, ubx, lbg, ubg
        )
        self._o_w[:] = np.asarray(sol["x"]).ravel()
        self._o_f[0] = float(cost)
        self._o_lam_x[:] = np.asarray(sol["lam_x"]).ravel()
        self._o_lam_g[:] = np.asarray(sol["lam_g"]).ravel()
        self._o_pr[0], self._o_du[0] = float(pr), float(du)
        self._o_xb[:] = np.asarray(x_bound).ravel()
        self._o_xpred[:] = np.asarray(x_pred).ravel()
        self._o_om[0] = float(om)
        # IPOPT's dual residual is scaled differently; trust its own verdict + feasibility.
        ok = bool(stats.get("success", False)) and float(pr) <= cfg.kkt_tol[0]
        status = "Rescued_By_IPOPT" if ok else str(stats.get("return_status", "unknown"))
        return ok, status, int(stats.get("iter_count", -1))

    def _solve_sc_branches(self, x0: Any) -> tuple[int, bool, str]:
        """SC: solve on the terminal-region branch predicted last time, else on all.

        The terminal region (eqs 28-29) is the union of four convex-looking pieces,
        ``s_theta theta_T >= |Z_T|`` and ``s_Z Z_T >= 0, s_Z dZ_T/dt <= 0`` for signs
        ``s_theta, s_Z = +-1``. A local SQP on the smooth union form (squares and
        products) stalls where the gradients vanish, so the controller solves one
        branch at a time: first the branch of the previous predicted terminal state (or
        of x_0), and if that fails the other three, keeping the cheapest success.
        """
        tp = self.config.horizon
        sig = self._p[_N_PARAM_FIXED + tp : _N_PARAM_FIXED + tp + 2]
        if self._branch is None:
            self._branch = (_sign(float(x0[1])), _sign(float(x0[0])))
        order = [self._branch] + [b for b in _SC_BRANCHES if b != self._branch]
        w0, lam_x, lam_g = self._w0.copy(), self._lam_x.copy(), self._lam_g.copy()
        best: tuple[float, tuple[float, float], np.ndarray, str] | None = None
        total, status = 0, ""
        for i, branch in enumerate(order):
            sig[:] = branch
            self._w0[:] = w0
            self._lam_x[:] = lam_x if i == 0 else 0.0
            self._lam_g[:] = lam_g if i == 0 else 0.0
            iters, ok, status = self._solve_stage(0.0)
            total = -1 if iters < 0 or total < 0 else total + iters
            if ok and i == 0:
                best = (0.0, branch, self._out, status)
                break
            if ok and (best is None or self._o_f[0] < best[0]):
                best = (float(self._o_f[0]), branch, self._out.copy(), status)
        if best is None:
            return total, False, status
        if best[2] is not self._out:
            self._out[:] = best[2]
        sig[:] = best[1]
        z_t, th_t = self._o_xpred[-2], self._o_xpred[-1]
        self._branch = (_sign(th_t), _sign(z_t))
        return total, True, best[3]

    def _solve(self, x0: Any, c: Any, v: float, H: float, t0: float) -> SolveReport:
        cfg = self.config
        self._stages = 0
        self._set_params(x0, c, v, H)
        fc = cfg.variant == "FC"
        if cfg.variant == "SC":
            iters, ok, status = self._solve_sc_branches(x0)
        else:
            iters, ok, status = self._solve_stage(1.0 if fc else 0.0)
        second = False
        if fc and not ok:
            # Algorithm 1, step 6: open the bounds to the field of view and retry.
            second = True
            self.counters.second_stage += 1
            # The warm start may be what led the SQP astray: restart it from simple
            # plans (zero input; the terminal law; theta_r straight back to 0).
            th0 = float(self._p[1])
            starts = (0.0, -cfg.alpha * th0, -th0 / cfg.dt)
            self._xb_nom_in[:] = cfg.fov
            try:
                for start in starts:
                    self._w0[:] = float(np.clip(start, -cfg.input_bound, cfg.input_bound))
                    self._lam_x[:] = 0.0
                    self._lam_g[:] = 0.0
                    it2, ok, status = self._solve_stage(0.0)
                    iters = it2 if iters < 0 or it2 < 0 else iters + it2
                    if ok:
                        break
            finally:
                self._xb_nom_in[:] = cfg.x_max
            if not ok and cfg.solver == "sqp":
                # Last resort for a feasible problem the local SQP could not solve from
                # any start: the interior-point reference solver (rare, slow).
                ok, status, it3 = self._rescue_with_ipopt()
                iters = it3 if iters < 0 or it3 < 0 else iters + it3
        solve_time = time.perf_counter() - t0
        w = self._o_w.copy()
        x_bound = self._o_xb.copy()
        relaxation = np.maximum(x_bound - self._xb_nom, 0.0)
        if fc and np.any(relaxation > 0):
            self.counters.relaxed += 1
        report = SolveReport(
            status=status,
            success=ok,
            iterations=iters,
            solve_time=solve_time,
            constraint_violation=float(self._o_pr[0]),
            dual_residual=float(self._o_du[0]),
            cost=float(self._o_f[0]) if ok else math.nan,
            u_plan=w,
            x_pred=self._o_xpred.reshape(-1, 2).copy(),
            x_bound=x_bound,
            relaxation=relaxation,
            second_stage=second,
            u=float(w[0]),
            omega_raw=float(self._o_om[0]),
            omega=0.0,
            backend=self.backend,
            stages=self._stages,
        )
        if ok:
            self._plan = w.copy()
            self._plan_age = 0
            # Warm start of the next sample: the plan and its bound multipliers shifted by
            # one sample; the state-constraint multipliers shift by one state (2 rows).
            self._w0[:-1], self._w0[-1] = w[1:], w[-1]
            lam_x, lam_g = self._o_lam_x, self._o_lam_g
            self._lam_x[:-1], self._lam_x[-1] = lam_x[1:], lam_x[-1]
            ns = 2 * cfg.horizon
            self._lam_g[:] = lam_g
            self._lam_g[: ns - 2] = lam_g[2:ns]
        return report

    def _failed_report(self, status: str, t0: float, x0: Any, c: Any, v: float) -> SolveReport:
        cfg = self.config
        nan2 = np.full(2, math.nan)
        return SolveReport(
            status=status,
            success=False,
            iterations=-1,
            solve_time=time.perf_counter() - t0,
            constraint_violation=math.nan,
            dual_residual=math.nan,
            cost=math.nan,
            u_plan=np.zeros(cfg.control_horizon),
            x_pred=np.full((cfg.horizon, 2), math.nan),
            x_bound=nan2,
            relaxation=np.zeros(2),
            second_stage=False,
            u=0.0,
            omega_raw=math.nan,
            omega=0.0,
            backend=self.backend,
        )

    def _apply_fallback(self, report: SolveReport, x0: Any, c: Any, v: float) -> None:
        """``on_failure``: the paper's saturated input, or the shifted plan / terminal law."""
        cfg = self.config
        self._plan_age += 1
        if cfg.on_failure == "saturate":
            # The solver's last iterate says which way it was pushing; without one, the
            # direction that reduces theta_r.
            u0 = float(report.u_plan[0]) if report.u_plan.size else 0.0
            if u0 == 0.0 or not math.isfinite(u0):
                th = float(x0[1]) if len(x0) > 1 and math.isfinite(float(x0[1])) else 0.0
                u0 = -th
            # FC's U has no bound; its failures hold the nominal one instead.
            bound = cfg.input_bound if math.isfinite(cfg.input_bound) else cfg.u_max
            plan = np.full(cfg.control_horizon, _sign(u0) * bound)
            report.fallback = "saturated"
            self.counters.saturated += 1
        elif self._plan is not None and self._plan_age < self._plan.size:
            plan = np.concatenate(
                [self._plan[self._plan_age :], np.repeat(self._plan[-1], self._plan_age)]
            )
            report.fallback = "shifted"
            self.counters.shifted += 1
        else:
            th = float(x0[1]) if len(x0) > 1 and math.isfinite(float(x0[1])) else 0.0
            u = float(np.clip(-cfg.alpha * th, -cfg.input_bound, cfg.input_bound))
            plan = np.full(cfg.control_horizon, u)
            report.fallback = "terminal_law"
            self.counters.fallback += 1
        report.u_plan = plan
        report.u = float(plan[0])
        report.omega_raw = _omega_or_nan(report.u, x0, c, v, cfg.c_max)
        # Next warm start: the fallback plan shifted; multipliers are stale, drop them.
        self._w0[:-1], self._w0[-1] = plan[1:], plan[-1]
        self._lam_x[:] = 0.0
        self._lam_g[:] = 0.0


_SC_BRANCHES: tuple[tuple[float, float], ...] = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


def _sign(value: float) -> float:
    return -1.0 if value < 0 else 1.0


def _omega_or_nan(u: float, x0: Any, c: Any, v: float, c_max: float) -> float:
    try:
        z, th = float(x0[0]), float(x0[1])
        c0 = float(np.clip(np.ravel(np.asarray(c, dtype=np.float64))[0], -c_max, c_max))
        om = omega_from_u(u, z, th, c0, float(v))
        return float(om) if math.isfinite(om) else math.nan
    except (TypeError, ValueError, IndexError, ZeroDivisionError):
        return math.nan


def make_controller(variant: Variant, **overrides: Any) -> NMPCController:
    """An NC, SC or FC controller with the paper's defaults and ``overrides``."""
    return NMPCController(NMPCConfig(variant=variant, **overrides))
