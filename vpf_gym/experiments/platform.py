"""Deterministic compute-time models: an agent's solver work in seconds on a named computer.

The paper's NC and SC lose the path at 0.2 m/s because their optimisation on the
authors' PC (DONLP2 on an Intel i5 M 430) outlasts the 0.2 s camera period: frames
captured meanwhile are never processed (section 4.4, Fig 12), and an infeasible problem
takes longest. Timing our own solver on whatever machine runs the test would make that
result depend on the machine, so a :class:`PlatformModel` turns the *work* a decision
took (:class:`Work`: SQP iterations, NLP solves, failure, policy evaluations; read from
the agent by :func:`agent_work`) into seconds with fixed per-unit costs, never from the
wall clock. :func:`vpf_gym.experiments.evaluation.run_episode` sets the result as the env's
``compute_delay`` before each step.

Named platforms (:func:`make_platform`): ``"none"`` (no delay) and ``"paper_pc"``, whose
costs are fitted to the paper and stored under ``"platform"`` in the package data file
``vpf_gym/paper_fit.json``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from vpf_gym.config import INF, Config, field_range
from vpf_gym.paper_fit import FIT_FILE, fitted_paper_values

PLATFORMS = ("none", "paper_pc")


@dataclasses.dataclass(frozen=True)
class Work:
    """What one decision of an agent cost, in units a platform model prices.

    ``iterations`` [-] SQP iterations reported by the solver, ``stages`` [-] NLP solves
    started, ``failed`` True when no solution was found, ``evaluations`` [-] policy
    evaluations of an agent without a solver (RL policies, classical controllers).
    """

    iterations: int = 0
    stages: int = 0
    failed: bool = False
    evaluations: int = 0

    def __post_init__(self) -> None:
        for name in ("iterations", "stages", "evaluations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"Work.{name} must be an int >= 0, got {value!r}")
        if not isinstance(self.failed, bool):
            raise TypeError(f"Work.failed must be a bool, got {self.failed!r}")


def agent_work(agent: Any) -> Work:
    """The work of ``agent``'s last ``predict`` call.

    Agents with a ``last_report`` (the NMPC agents; a
    :class:`~vpf_gym.mpc_agents.nmpc.SolveReport`) are charged its ``iterations``,
    ``stages`` and ``not success``; a ``last_report`` of ``None`` (the path was not
    visible, nothing was solved) is no solver work. Any other agent (RL policies,
    classical baselines, SB3 models) did one policy evaluation. A successful solve that
    could not count its iterations (``iterations = -1``, compiled code without the
    counter) raises ``ValueError``: the model would otherwise silently under-charge.
    """
    if not hasattr(agent, "last_report"):
        return Work(evaluations=1)
    rep = agent.last_report
    if rep is None:
        return Work()
    failed = not bool(rep.success)
    iterations = int(rep.iterations)
    if iterations < 0:
        if not failed:
            raise ValueError(
                "the solver reported iterations = -1 (it could not count them) for a "
                "successful solve; a platform model needs the SQP iteration count"
            )
        iterations = 0  # a failed solve is charged the platform's iteration limit anyway
    return Work(iterations=iterations, stages=max(int(rep.stages), 0), failed=failed)


@dataclasses.dataclass(frozen=True)
class PlatformModel(Config):
    """Fixed costs of a computer in the loop; :meth:`compute_time` prices a :class:`Work`.

    compute_time = per_frame + per_stage x stages + per_iteration x iterations
    + per_evaluation x evaluations, where a failed solve is charged
    ``failed_iterations`` iterations instead of the reported ones (the platform's solver
    runs to its iteration limit on an infeasible problem).
    """

    name: str = "custom"
    per_frame: float = 0.0  # [s] image capture + feature extraction, every decision
    per_iteration: float = 0.0  # [s] per SQP iteration
    per_stage: float = 0.0  # [s] per NLP solve set up
    failed_iterations: float = 0.0  # [-] iterations charged for a failed solve
    per_evaluation: float = 0.0  # [s] per policy evaluation

    _ranges = {
        "per_frame": field_range(0.0, INF, "s", hi_open=True),
        "per_iteration": field_range(0.0, INF, "s", hi_open=True),
        "per_stage": field_range(0.0, INF, "s", hi_open=True),
        "failed_iterations": field_range(0.0, INF, "", hi_open=True),
        "per_evaluation": field_range(0.0, INF, "s", hi_open=True),
    }

    def _validate(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"PlatformModel.name must be a non-empty str, got {self.name!r}")

    def compute_time(self, work: Work) -> float:
        """Seconds [s] the decision ``work`` takes on this platform (deterministic)."""
        iterations = self.failed_iterations if work.failed else work.iterations
        return float(
            self.per_frame
            + self.per_stage * work.stages
            + self.per_iteration * iterations
            + self.per_evaluation * work.evaluations
        )


NO_DELAY = PlatformModel(name="none")  # every decision takes no time


def load_paper_pc() -> PlatformModel:
    """The paper's PC, from ``"platform"`` in the package data file ``paper_fit.json``."""
    fields = fitted_paper_values().get("platform")
    if not isinstance(fields, Mapping):
        raise ValueError(
            f"vpf_gym/{FIT_FILE} has no 'platform' dict of PlatformModel fields "
            f"({', '.join(PlatformModel.field_names())})"
        )
    return PlatformModel.from_dict({"name": "paper_pc", **fields})


def make_platform(spec: str | PlatformModel | Mapping[str, Any] | None) -> PlatformModel:
    """A platform model from a name, a :class:`PlatformModel` or a dict of its fields.

    ``None`` or ``"none"``: no delay; ``"paper_pc"``: the paper's PC (fitted, from
    ``paper_fit.json``). Unknown names raise ``ValueError`` naming the allowed ones,
    unknown dict keys ``TypeError`` naming the allowed fields.
    """
    if spec is None:
        return NO_DELAY
    if isinstance(spec, PlatformModel):
        return spec
    if isinstance(spec, str):
        if spec == "none":
            return NO_DELAY
        if spec == "paper_pc":
            return load_paper_pc()
        raise ValueError(f"unknown platform {spec!r}; allowed: {', '.join(PLATFORMS)}")
    if isinstance(spec, Mapping):
        return PlatformModel.from_dict(spec)
    raise TypeError(
        f"platform must be a name ({', '.join(PLATFORMS)}), a PlatformModel, a dict of its "
        f"fields or None, got {spec!r}"
    )
