"""NMPC on the visual error model: the controller of the paper's NC, SC and FC cases.

:class:`NMPCController` runs one controller sample by sample: it sets the parameters,
warm starts and bounds, solves, checks the result and applies the failure handling.
Its parts live in their own modules:

* :mod:`~vpf_gym.mpc_agents.nmpc_config`: :class:`NMPCConfig`, the settings and their
  checks (SC's eq 27 included).
* :mod:`~vpf_gym.mpc_agents.transcription`: the NLP (cost eqs 16/21/22, constraints
  eqs 28-35) and the CasADi bound and KKT functions.
* :mod:`~vpf_gym.mpc_agents.backend`: solver options and the flat step function that
  :mod:`~vpf_gym.mpc_agents.codegen` compiles.
* :mod:`~vpf_gym.mpc_agents.reporting`: :class:`SolveReport`, :class:`Counters` and the
  ``on_failure`` fallback (:meth:`NMPCController.solve` never raises).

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

SC solves its terminal region (eqs 28-29) one branch at a time, see
:meth:`NMPCController._solve_sc_branches`. The solver runs as compiled C when a
compiler is present, else uncompiled by CasADi's virtual machine, about 2x slower (a
``RuntimeWarning`` says so, once per process); ``solver="ipopt"`` runs IPOPT as a
reference. Nothing is printed.
"""

from __future__ import annotations

import logging
import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

from vpf_gym.mpc_agents import codegen
from vpf_gym.mpc_agents.backend import (
    ITER_SYMBOL,
    Layout,
    count_iterations_patch,
    ipopt_options,
    sqp_options,
    step_function,
)
from vpf_gym.mpc_agents.nmpc_config import (
    ON_FAILURE,
    REFERENCES,
    SOLVERS,
    VARIANTS,
    NMPCConfig,
    Variant,
)
from vpf_gym.mpc_agents.reporting import Counters, SolveReport, apply_fallback, failed_report
from vpf_gym.mpc_agents.transcription import N_PARAM_FIXED, SC_BRANCHES, build_problem, sign

__all__ = [
    "NO_COMPILER_WARNING",
    "ON_FAILURE",
    "REFERENCES",
    "SOLVERS",
    "VARIANTS",
    "Counters",
    "NMPCConfig",
    "NMPCController",
    "SolveReport",
    "Variant",
    "make_controller",
]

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


class NMPCController:
    """One NC, SC or FC controller.

    The formulation is in :mod:`~vpf_gym.mpc_agents.transcription`, Algorithm 1 in this
    module's docstring. Call :meth:`solve` once per sample with the measured state,
    curvature, speed and horizon distance; it returns a :class:`SolveReport` and never
    raises.
    """

    def __init__(self, config: NMPCConfig | None = None, **overrides: Any) -> None:
        cfg = config or NMPCConfig()
        self.config: NMPCConfig = replace(cfg, **overrides) if overrides else cfg
        cfg = self.config
        self._prob = build_problem(cfg)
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
        self._hot_path(lay)
        self._plan: np.ndarray | None = None  # last successful plan
        self._plan_age = 0  # samples since that plan was computed
        self._branch: tuple[float, float] | None = None  # SC terminal-region branch
        self._rescue: ca.Function | None = None  # FC's IPOPT last resort, built lazily
        self.last_report: SolveReport | None = None

    def _hot_path(self, lay: Layout) -> None:
        """Offsets, memoryviews and index arrays of the per-sample work.

        A sample reads and writes a few dozen doubles; through NumPy each tiny
        operation costs a microsecond or more, so scalars go through memoryviews of
        the solver's flat buffers (the same doubles, bit for bit) and the warm-start
        shift is one gather-scatter.
        """
        cfg = self.config
        # The step's flat input and output as memoryviews (items are Python floats).
        self._zv: Any = self._z.data
        self._ov: Any = self._out.data
        p0 = lay.inputs[1].start
        self._c_idx = range(p0 + N_PARAM_FIXED, p0 + N_PARAM_FIXED + cfg.horizon)
        self._p_idx = p0
        self._relax_idx = lay.inputs[7].start
        w_o, f_o, lx_o, lg_o, pr_o, du_o, xb_o, xp_o, om_o = lay.outputs
        self._w_sl, self._xb_sl, self._xp_sl = w_o, xb_o, xp_o
        self._f_idx, self._pr_idx, self._du_idx, self._om_idx = (
            f_o.start,
            pr_o.start,
            du_o.start,
            om_o.start,
        )
        self._nom0, self._nom1 = cfg.x_max
        self._kkt0, self._kkt1 = cfg.kkt_tol
        self._omax = cfg.omega_max
        # Warm start of the next sample (see _solve): the plan and its bound multipliers
        # shifted by one sample, the state-constraint multipliers by one state (2 rows).
        n_u, n_g, ns = lay.n_u, lay.n_g, 2 * cfg.horizon
        shift_u = [min(i + 1, n_u - 1) for i in range(n_u)]
        shift_g = [i + 2 if i < ns - 2 else i for i in range(n_g)]
        dst = [lay.inputs[0].start + i for i in range(n_u)]
        dst += [lay.inputs[8].start + i for i in range(n_u)]
        dst += [lay.inputs[9].start + i for i in range(n_g)]
        src = [w_o.start + i for i in shift_u]
        src += [lx_o.start + i for i in shift_u]
        src += [lg_o.start + i for i in shift_g]
        self._warm_dst = np.array(dst, dtype=np.intp)
        self._warm_src = np.array(src, dtype=np.intp)

    # ------------------------------------------------------------------ backends
    def _make_backend(self) -> None:
        cfg, prob = self.config, self._prob
        if cfg.solver == "ipopt":
            solver = ca.nlpsol("vpf_solver", "ipopt", prob.solver_nlp, ipopt_options(cfg))
        else:
            solver = ca.nlpsol("vpf_solver", "sqpmethod", prob.solver_nlp, sqp_options(cfg))
        step = step_function(solver, prob)
        self._layout = Layout(prob.n_u, prob.n_p, prob.n_g, cfg.horizon)
        lib_path = None
        if cfg.solver == "sqp" and cfg.compile is not False:
            cc = codegen.find_compiler()
            if cc is None:
                _warn_no_compiler()
            else:
                lib_path = codegen.build_library(
                    [step], "vpf_nmpc", patch=count_iterations_patch, compiler=cc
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
            self._iter_ref = codegen.int_symbol(lib, ITER_SYMBOL)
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
            report = failed_report(cfg, f"exception: {exc!r}", t0, self.backend)
        if not report.success:
            self.counters.failures += 1
            self._apply_fallback(report, x0, c, v)
        om, om_max = report.omega_raw, self._omax
        # eq 41, np.clip's result on a finite float (min(max(om, lo), hi))
        if not math.isfinite(om):
            om = 0.0
        elif om > om_max:
            om = om_max
        elif om < -om_max:
            om = -om_max
        report.omega = float(om)
        self.last_report = report
        return report

    # ------------------------------------------------------------------ internals
    def _set_params(self, x0: Any, c: Any, v: float, H: float) -> None:
        if not isinstance(c, (float, int)):  # a preview (or a NumPy scalar of another type)
            p = self._p
            p[0], p[1] = x0[0], x0[1]
            p[2], p[3] = v, H
            cs = p[N_PARAM_FIXED : N_PARAM_FIXED + self.config.horizon]
            cs[:] = c
            np.clip(cs, -self.config.c_max, self.config.c_max, out=cs)
            if not np.all(np.isfinite(p)):
                raise ValueError(f"non-finite NMPC input: x0={x0!r}, c={c!r}, v={v!r}, H={H!r}")
            return
        # A scalar curvature (the paper's case): the same values through scalar math.
        # float() is the conversion NumPy applies when storing into a float64 array.
        z, th, vf, hf, cf = float(x0[0]), float(x0[1]), float(v), float(H), float(c)
        c_max = self.config.c_max
        if cf > c_max:  # np.clip: min(max(c, -c_max), c_max); NaN stays NaN
            cf = c_max
        elif cf < -c_max:
            cf = -c_max
        zv, i = self._zv, self._p_idx
        zv[i], zv[i + 1], zv[i + 2], zv[i + 3] = z, th, vf, hf
        for k in self._c_idx:
            zv[k] = cf
        isfinite = math.isfinite
        if not (isfinite(z) and isfinite(th) and isfinite(vf) and isfinite(hf) and isfinite(cf)):
            raise ValueError(f"non-finite NMPC input: x0={x0!r}, c={c!r}, v={v!r}, H={H!r}")

    def _solve_stage(self, relax: float) -> tuple[int, bool, str]:
        """One bounds + solve + KKT pass; returns (iterations, success, status)."""
        cfg = self.config
        self._stages += 1
        self._zv[self._relax_idx] = relax
        ret = self._step()
        ov = self._ov
        pr_inf, du_inf = ov[self._pr_idx], ov[self._du_idx]
        if self._stats_fn is not None:
            stats = self._stats_fn.stats()
            iters = int(stats.get("iter_count", -1))
            status = str(stats.get("return_status", "unknown"))
        else:
            iters = int(self._iter_ref.value) if self._iter_ref is not None else -1
            status = "Maximum_Iterations_Exceeded" if iters >= cfg.max_iter else "KKT_Not_Met"
            if ret != 0:
                status = f"Error_{ret}"
        isfinite = math.isfinite
        ok = (
            ret == 0
            and isfinite(pr_inf)
            and isfinite(du_inf)
            and pr_inf <= self._kkt0
            and du_inf <= self._kkt1
        )
        if ok:  # and the plan is finite
            for u in ov[self._w_sl]:
                if not isfinite(u):
                    ok = False
                    break
        if ok and self._stats_fn is None:
            status = "Solve_Succeeded"
        return iters, ok, status

    def _rescue_with_ipopt(self) -> tuple[bool, str, int]:
        """FC: solve the field-of-view-bounded problem with IPOPT into the output buffers."""
        cfg, prob = self.config, self._prob
        self.counters.ipopt_rescue += 1
        self._stages += 1
        if self._rescue is None:
            self._rescue = ca.nlpsol("vpf_rescue", "ipopt", prob.solver_nlp, ipopt_options(cfg))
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
        sig = self._p[N_PARAM_FIXED + tp : N_PARAM_FIXED + tp + 2]
        if self._branch is None:
            self._branch = (sign(float(x0[1])), sign(float(x0[0])))
        order = [self._branch] + [b for b in SC_BRANCHES if b != self._branch]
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
        self._branch = (sign(th_t), sign(z_t))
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
        out = self._out.copy()  # the report's arrays are views of this private copy
        ov = self._ov
        w = out[self._w_sl]
        x_bound = out[self._xb_sl]
        xb0, xb1 = ov[self._xb_sl.start], ov[self._xb_sl.start + 1]
        # np.maximum(x_bound - nominal, 0.0), element by element (NaN stays NaN)
        r0, r1 = xb0 - self._nom0, xb1 - self._nom1
        r0 = r0 if r0 >= 0.0 or r0 != r0 else 0.0
        r1 = r1 if r1 >= 0.0 or r1 != r1 else 0.0
        if fc and (r0 > 0 or r1 > 0):
            self.counters.relaxed += 1
        # Positional: a dataclass takes keywords several times slower, once per sample.
        report = SolveReport(
            status,
            ok,  # success
            iters,  # iterations
            solve_time,
            ov[self._pr_idx],  # constraint_violation
            ov[self._du_idx],  # dual_residual
            ov[self._f_idx] if ok else math.nan,  # cost
            w,  # u_plan
            out[self._xp_sl].reshape(-1, 2),  # x_pred
            x_bound,
            np.array((r0, r1)),  # relaxation
            second,  # second_stage
            ov[self._w_sl.start],  # u
            ov[self._om_idx],  # omega_raw
            0.0,  # omega, set by solve()
            None,  # fallback
            self.backend,
            self._stages,
        )
        if ok:
            self._plan = w.copy()
            self._plan_age = 0
            # Warm start of the next sample: the plan and its bound multipliers shifted by
            # one sample; the state-constraint multipliers shift by one state (2 rows).
            self._z[self._warm_dst] = out[self._warm_src]
        return report

    def _apply_fallback(self, report: SolveReport, x0: Any, c: Any, v: float) -> None:
        """``on_failure`` (see :func:`~vpf_gym.mpc_agents.reporting.apply_fallback`)."""
        self._plan_age += 1
        plan = apply_fallback(
            self.config, report, x0, c, v, self._plan, self._plan_age, self.counters
        )
        # Next warm start: the fallback plan shifted; multipliers are stale, drop them.
        self._w0[:-1], self._w0[-1] = plan[1:], plan[-1]
        self._lam_x[:] = 0.0
        self._lam_g[:] = 0.0


def make_controller(variant: Variant, **overrides: Any) -> NMPCController:
    """An NC, SC or FC controller with the paper's defaults and ``overrides``."""
    return NMPCController(NMPCConfig(variant=variant, **overrides))
