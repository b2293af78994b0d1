"""What one NMPC solve reports, the event counters, and what is applied on failure.

Failure handling: :meth:`~vpf_gym.mpc_agents.nmpc.NMPCController.solve` never raises.
When the solve fails (the KKT check is not met: infeasible, iteration limit, numerical
trouble, or an exception) ``on_failure`` decides what is applied:

* ``"fallback"`` (default): the next input of the last successful plan (shifted plan)
  while one is left, then the terminal law ``u = -alpha theta_r`` (clipped to the input
  bound). This is safer than what the paper's controllers did.
* ``"saturate"``: the paper's behaviour. Section 3.2: "If for some reason the reference
  path leaves the camera's field of view, the feasibility will be lost holding the
  control actions to the limits specified in U causing instability." The input is held
  at the bound of U in the direction of the solver's last iterate (of ``-theta_r`` when
  that iterate is zero or not finite): ``u = +-u_max``.

Each event is counted in :attr:`~vpf_gym.mpc_agents.nmpc.NMPCController.counters`
(a :class:`Counters`); :attr:`SolveReport.stages` and :attr:`SolveReport.iterations` say
how much solver work a call took (the platform compute model of :mod:`vpf_gym.experiments.platform`
charges for it).

:func:`failed_report` is the report of a call whose solve raised, and
:func:`apply_fallback` replaces a failed report's input by the ``on_failure`` choice.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from vpf_gym.mpc_agents.model import omega_from_u
from vpf_gym.mpc_agents.nmpc_config import NMPCConfig
from vpf_gym.mpc_agents.transcription import sign


@dataclass
class SolveReport:
    """What one call of :meth:`~vpf_gym.mpc_agents.nmpc.NMPCController.solve` did.

    Nothing is printed; this is all a call says.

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


def failed_report(cfg: NMPCConfig, status: str, t0: float, backend: str) -> SolveReport:
    """The report of a call that raised before the solver returned (``t0``: its start)."""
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
        backend=backend,
    )


def apply_fallback(
    cfg: NMPCConfig,
    report: SolveReport,
    x0: Any,
    c: Any,
    v: float,
    last_plan: np.ndarray | None,
    plan_age: int,
    counters: Counters,
) -> np.ndarray:
    """``on_failure``: the paper's saturated input, or the shifted plan / terminal law.

    ``last_plan`` is the last successful plan and ``plan_age`` the samples since it was
    computed, this one included. Sets the report's input, eq-40 speed and ``fallback``,
    counts the event in ``counters`` and returns the plan applied.
    """
    if cfg.on_failure == "saturate":
        # The solver's last iterate says which way it was pushing; without one, the
        # direction that reduces theta_r.
        u0 = float(report.u_plan[0]) if report.u_plan.size else 0.0
        if u0 == 0.0 or not math.isfinite(u0):
            th = float(x0[1]) if len(x0) > 1 and math.isfinite(float(x0[1])) else 0.0
            u0 = -th
        # FC's U has no bound; its failures hold the nominal one instead.
        bound = cfg.input_bound if math.isfinite(cfg.input_bound) else cfg.u_max
        plan = np.full(cfg.control_horizon, sign(u0) * bound)
        report.fallback = "saturated"
        counters.saturated += 1
    elif last_plan is not None and plan_age < last_plan.size:
        plan = np.concatenate([last_plan[plan_age:], np.repeat(last_plan[-1], plan_age)])
        report.fallback = "shifted"
        counters.shifted += 1
    else:
        th = float(x0[1]) if len(x0) > 1 and math.isfinite(float(x0[1])) else 0.0
        u = float(np.clip(-cfg.alpha * th, -cfg.input_bound, cfg.input_bound))
        plan = np.full(cfg.control_horizon, u)
        report.fallback = "terminal_law"
        counters.fallback += 1
    report.u_plan = plan
    report.u = float(plan[0])
    report.omega_raw = _omega_or_nan(report.u, x0, c, v, cfg.c_max)
    return plan


def _omega_or_nan(u: float, x0: Any, c: Any, v: float, c_max: float) -> float:
    try:
        z, th = float(x0[0]), float(x0[1])
        c0 = float(np.clip(np.ravel(np.asarray(c, dtype=np.float64))[0], -c_max, c_max))
        om = omega_from_u(u, z, th, c0, float(v))
        return float(om) if math.isfinite(om) else math.nan
    except (TypeError, ValueError, IndexError, ZeroDivisionError):
        return math.nan
