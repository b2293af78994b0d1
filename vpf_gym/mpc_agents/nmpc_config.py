"""Settings of one NMPC controller (NC, SC or FC) and their validation.

:class:`NMPCConfig` holds the horizons, weights, bounds and solver options of
:class:`~vpf_gym.mpc_agents.nmpc.NMPCController`; the defaults are the paper's
(section 4). Construction checks every field and raises ``ValueError`` on a bad one,
including SC's eq 27, ``alpha p22 - q22 - r11 alpha^2 >= q11`` (see
:mod:`~vpf_gym.mpc_agents.transcription` for what the fields mean in the NLP).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from vpf_gym.config import PAPER_BOUNDS, PAPER_VIEW_WINDOW
from vpf_gym.mpc_agents.model import HOLDS, Hold

Variant = Literal["NC", "SC", "FC"]
VARIANTS: tuple[str, ...] = ("NC", "SC", "FC")
REFERENCES: tuple[str, ...] = ("zero", "equilibrium")
SOLVERS: tuple[str, ...] = ("sqp", "ipopt")
ON_FAILURE: tuple[str, ...] = ("fallback", "saturate")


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
    on_failure: Literal["fallback", "saturate"] = "fallback"  # see mpc_agents.reporting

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
