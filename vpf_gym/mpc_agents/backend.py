"""The solver of the NMPC NLP: its options, and one flat step function to compile.

CasADi ``nlpsol`` with ``sqpmethod`` + ``qrqp`` (active-set SQP, like the paper's
DONLP2), exact Hessian with its negative eigenvalues clipped (convex QPs), warm
started from the shifted previous solution and multipliers; ``solver="ipopt"`` builds
the same problem for IPOPT as a reference. Nothing is printed.

:func:`step_function` chains the bound computation of Algorithm 1 (steps 2-4), the
solver and the KKT check of a :class:`~vpf_gym.mpc_agents.transcription.Problem` into
one Function with one flat input and one flat output vector (sliced by
:class:`Layout`), which :mod:`~vpf_gym.mpc_agents.codegen` generates as C and compiles
once when a compiler is present (else CasADi's virtual machine evaluates it, about 2x
slower); :func:`count_iterations_patch` makes the generated SQP publish its iteration
count. Which backend a controller runs is decided in
:class:`~vpf_gym.mpc_agents.nmpc.NMPCController`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca

from vpf_gym.mpc_agents.nmpc_config import NMPCConfig
from vpf_gym.mpc_agents.transcription import Problem

ITER_SYMBOL = "vpf_sqp_iterations"


def sqp_options(cfg: NMPCConfig) -> dict[str, Any]:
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


def ipopt_options(cfg: NMPCConfig) -> dict[str, Any]:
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


def count_iterations_patch(source: str) -> str:
    """Make the generated SQP loop publish its iteration count in a global.

    The generated code has no stats output; this adds ``long long vpf_sqp_iterations``
    incremented once per loop pass (the loop runs iterations + 1 times). If the
    expected loop marker is missing (another CasADi version) the source is unchanged
    and iterations are reported as -1.
    """
    marker = "/* MAIN OPTIMIZATION LOOP */\n  while (1) {"
    if source.count(marker) != 1:
        return source
    source = source.replace(marker, f"{ITER_SYMBOL} = -1;\n  {marker}\n    {ITER_SYMBOL}++;")
    return f"long long {ITER_SYMBOL} = 0;\n" + source


@dataclass(frozen=True)
class Layout:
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


def step_function(solver: ca.Function, prob: Problem) -> ca.Function:
    """bounds (Algorithm 1) -> solver -> KKT check, as one flat-in flat-out Function."""
    lay = Layout(prob.n_u, prob.n_p, prob.n_g, prob.tp)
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
