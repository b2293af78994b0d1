"""The paper's NMPC agents: frame -> features -> NMPC -> u -> omega -> the env's action.

``NominalNMPC``, ``StableNMPC`` and ``FeasibleNMPC`` wrap an
:class:`~vpf_gym.mpc_agents.nmpc.NMPCController` (NC, SC, FC) in the generic
:class:`vpf_gym.agents.FrameAgent`: one ``predict`` call is one camera frame,
observation -> features (Z, theta_r, c) -> NMPC -> u -> omega (eq 40) -> saturation
(eq 41) -> the env's normalised action. Observations, the held command when the path
is not visible and the action mapping are the generic agent's (:mod:`vpf_gym.agents`);
a frame without a solve leaves ``last_report`` at ``None``.
"""

from __future__ import annotations

from typing import Any, ClassVar

from vpf_gym.agents import FrameAgent, Observation
from vpf_gym.agents.base import check_spec
from vpf_gym.envs.task import TaskSpec
from vpf_gym.mpc_agents.nmpc import NMPCController
from vpf_gym.mpc_agents.nmpc_config import NMPCConfig
from vpf_gym.mpc_agents.reporting import SolveReport


class NMPCAgent(FrameAgent):
    """Base of the three NMPC agents; ``variant`` is fixed by each subclass.

    Built from the task's ``spec`` (:class:`vpf_gym.agents.FrameAgent`), plus
    ``preview`` (True: use the vision's curvature look-ahead along the horizon instead
    of holding c constant as the paper does) and any :class:`NMPCConfig` field as a
    keyword
    (``reference="equilibrium"``, ``on_failure="saturate"``, ``compile=False``, ...).
    FC's field-of-view bounds (eq 39) follow ``view_window``.
    """

    variant: ClassVar[str] = "NC"

    def __init__(
        self,
        spec: TaskSpec,
        source: str = "auto",
        preview: bool = False,
        vision_method: str = "lsq",
        **config: Any,
    ) -> None:
        check_spec(type(self).__name__, spec)
        # The error model's parameters are the task's: Ts, the robot's omega_max (eq 41)
        # and, for FC's relaxed state bounds (eq 39), the vision's field of view.
        if spec.view_window is not None:
            config.setdefault("fov", tuple(spec.view_window))
        cfg = NMPCConfig(
            variant=self.variant,  # type: ignore[arg-type]
            dt=spec.dt,
            omega_max=spec.robot.omega_max,
            **config,
        )
        super().__init__(
            spec,
            source,
            vision_method,
            preview=cfg.horizon - 1 if preview else 0,
            preview_step=max(0.005, min(0.5, float(spec.speed) * cfg.dt)),
        )
        self.controller = NMPCController(cfg)
        self.last_report: SolveReport | None = None

    @property
    def config(self) -> NMPCConfig:
        return self.controller.config

    def reset(self) -> None:
        """Start a new episode: drop the warm start and the held command."""
        super().reset()
        self.controller.reset()
        self.last_report = None

    def hold(self) -> None:
        self.last_report = None

    def decide(self, o: Observation) -> float:
        """Solve the NMPC problem for the frame; its omega (eq 40, saturated by eq 41)."""
        c = o.preview if o.preview is not None else o.curvature
        rep = self.controller.solve((o.Z, o.theta_r), c, self.speed, self.H)
        self.last_report = rep
        return rep.omega


class NominalNMPC(NMPCAgent):
    """The paper's Nominal Case (NC): eqs 32-35 with the input and state bounds."""

    variant = "NC"


class StableNMPC(NMPCAgent):
    """The paper's Stable Case (SC): terminal cost and region, eqs 16-31."""

    variant = "SC"


class FeasibleNMPC(NMPCAgent):
    """The paper's Feasible Case (FC): lifted input bound, relaxed state bounds (eqs 38-39)."""

    variant = "FC"
