"""Roll an agent through an env and record what happened, frame by frame.

An *agent* is anything with an SB3-style ``predict(obs, state, episode_start,
deterministic) -> (action, state)``: the NMPC agents, the classical baselines and
Stable-Baselines3 models all qualify. :func:`run_episode` returns a
:class:`~vpf_gym.metrics.Trace` with the env's ground truth, the commands, the agent's
compute time and, for NMPC agents, the solver's report of every frame. ``before_step``
lets a caller act between a decision and its step (the experiments' platform model
sets the env's compute delay there).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from vpf_gym.metrics import Trace


def _report_columns(agent: Any) -> dict[str, float]:
    """Numbers of the agent's last solver report (NaN on frames without a solve)."""
    rep = getattr(agent, "last_report", None)
    if not hasattr(agent, "last_report"):
        return {}
    if rep is None:
        return {
            "cost": math.nan,
            "u": math.nan,
            "solve_time": math.nan,
            "relax_Z": math.nan,
            "relax_theta": math.nan,
            "solver_ok": 0.0,
        }
    return {
        "cost": float(rep.cost),
        "u": float(rep.u),
        "solve_time": float(rep.solve_time),
        "relax_Z": float(rep.relaxation[0]),
        "relax_theta": float(rep.relaxation[1]),
        "solver_ok": float(rep.success),
    }


def _seen_columns(agent: Any) -> dict[str, float]:
    """The curvature [1/m] the agent read from its observation (frame agents only):
    beside the truth of the frame it read, it measures the vision's error."""
    o = getattr(agent, "last_observation", None)
    return {} if o is None else {"seen_curvature": float(o.curvature)}


def run_episode(
    env: gym.Env,
    agent: Any,
    seed: int | None = None,
    max_steps: int | None = None,
    before_step: Callable[[Any], dict[str, float]] | None = None,
    first: dict[str, float] | None = None,
) -> Trace:
    """Run one episode of ``agent`` in ``env`` from ``reset(seed=seed)``.

    Stops at termination, truncation or ``max_steps`` decisions. ``compute_time`` [s] is
    the wall time of each ``predict`` call (image to action for image observations);
    ``seen_curvature`` [1/m] what a frame agent read from the observation it was given
    (the previous decision row's frame; see :func:`vpf_gym.metrics.curvature_error`).
    ``before_step(agent)``, if given, runs after each ``predict`` and before its
    ``env.step``; the columns it returns join the decision's row (``first``: their
    values in row 0, the reset's). The trace has one row per camera frame: frames
    dropped while the agent computed are rows with ``decision = 0``.
    """
    obs, info = env.reset(seed=seed)
    trace = Trace(dt=env.get_wrapper_attr("task_spec").dt)
    row0 = {"compute_time": 0.0, **{k: math.nan for k in _report_columns(agent)}}
    trace.record(info, {**row0, **(first or {})})
    if hasattr(agent, "reset"):
        agent.reset()
    state, start = None, True
    steps = 0
    while max_steps is None or steps < max_steps:
        t0 = time.perf_counter()
        action, state = agent.predict(
            obs, state=state, episode_start=np.array([start]), deterministic=True
        )
        compute = time.perf_counter() - t0
        start = False
        extra = {"compute_time": compute, **_report_columns(agent), **_seen_columns(agent)}
        if before_step is not None:
            extra.update(before_step(agent))
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        trace.record(info, extra)
        if terminated or truncated:
            trace.terminated, trace.truncated = bool(terminated), bool(truncated)
            break
    trace.success = bool(info.get("is_success", False))
    return trace
