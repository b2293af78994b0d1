"""Roll an agent through an env and record what happened, step by step.

An *agent* is anything with an SB3-style ``predict(obs, state, episode_start,
deterministic) -> (action, state)``: the NMPC agents, the classical baselines and
Stable-Baselines3 models all qualify. :func:`make_agent` builds the project's agents by
name; :func:`run_episode` returns a :class:`~vpf_gym.metrics.Trace` with the env's
ground truth, the commands, the agent's compute time and, for NMPC agents, the
solver's report of every frame. With a ``platform`` (:mod:`vpf_gym.platform`) each
decision's compute time is modelled on that computer and applied as the env's compute
delay, so a slow solver drops camera frames as the paper's did.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from vpf_gym.metrics import Trace
from vpf_gym.platform import PlatformModel, agent_work, make_platform

if TYPE_CHECKING:
    from vpf_gym.rl import EnvSpec


def _nmpc(variant: str, reference: str = "zero") -> Callable[..., Any]:
    def build(env: gym.Env, **kwargs: Any) -> Any:
        from vpf_gym.mpc_agents import agent

        cls = {"nc": agent.NominalNMPC, "sc": agent.StableNMPC, "fc": agent.FeasibleNMPC}
        kwargs.setdefault("reference", reference)
        return cls[variant].from_env(env, **kwargs)

    return build


def _baseline(name: str) -> Callable[..., Any]:
    def build(env: gym.Env, **kwargs: Any) -> Any:
        from vpf_gym import baselines

        return getattr(baselines, name).from_env(env, **kwargs)

    return build


def _distilled(env: gym.Env, **kwargs: Any) -> Any:
    from vpf_gym.distilled import DistilledFC

    return DistilledFC.from_env(env, **kwargs)


AGENTS: dict[str, Callable[..., Any]] = {
    "nc": _nmpc("nc"),
    "sc": _nmpc("sc"),
    "fc": _nmpc("fc"),
    # The same with the stage cost regulating theta_r to the curve's equilibrium.
    "nc_eq": _nmpc("nc", "equilibrium"),
    "sc_eq": _nmpc("sc", "equilibrium"),
    "fc_eq": _nmpc("fc", "equilibrium"),
    "pid": _baseline("PIDController"),
    "pure_pursuit": _baseline("PurePursuit"),
    # FC distilled into a small MLP (vpf_gym/data/distilled_fc.npz; benchmarks/distill_fc.py).
    "distilled_fc": _distilled,
}


SB3_ALGOS = ("ppo", "sac")  # what vpf_gym.rl trains and loads


def parse_policy_name(name: str) -> tuple[str | None, str] | None:
    """``(algo, model file)`` if ``name`` names a saved SB3 policy, else None.

    ``ppo:models/ppo_features.zip`` gives ``("ppo", "models/ppo_features.zip")``; a bare
    ``models/ppo_features.zip`` gives ``(None, ...)`` (the algorithm is then read from
    the policy's JSON sidecar). A shipped policy by name, ``ppo:features_best`` or its
    stem ``ppo_features_best``, gives ``("ppo", "features_best")`` or ``(None,
    "ppo_features_best")`` (:func:`vpf_gym.rl.policy_io.shipped_policy` finds the
    file). An unknown algorithm raises ``ValueError``.
    """
    algo, sep, model_path = name.partition(":")
    if not sep:
        if name.endswith(".zip"):
            return None, name
        from vpf_gym.rl.policy_io import shipped_policies

        return (None, name) if name not in AGENTS and name in shipped_policies() else None
    if algo in SB3_ALGOS and not model_path:
        raise ValueError(f"{name!r} names no model file; expected {algo}:<model.zip>")
    if algo not in SB3_ALGOS:
        raise ValueError(
            f"unknown SB3 algorithm {algo!r} in {name!r}; expected <algo>:<model.zip> with "
            f"algo one of {', '.join(SB3_ALGOS)}"
        )
    return algo, model_path


def policy_spec(name: str) -> EnvSpec | None:
    """The :class:`vpf_gym.rl.EnvSpec` a named SB3 policy was trained with (observation
    type, camera size, speed), read from its JSON sidecar without loading the model;
    None for the project's own agents. Missing files and an ``algo:`` prefix that
    disagrees with the sidecar raise errors naming the files."""
    parsed = parse_policy_name(name)
    if parsed is None:
        return None
    from vpf_gym.rl import read_policy_meta

    return read_policy_meta(parsed[1], parsed[0])[1]


def _check_policy_env(model_file: str, spec: EnvSpec, model: Any, env: gym.Env) -> None:
    """Raise ``ValueError`` when ``env`` does not give the policy what it was trained on.

    The observation type must be the sidecar's: ``state`` (ground truth) and ``features``
    (the vision estimate) share a layout but not a meaning, so a ``state`` policy runs on
    a ``state`` env only. Image policies also need the camera size they were trained on.
    """
    from vpf_gym.config import CameraConfig

    task = env.get_wrapper_attr("task_spec")
    if task.obs_type != spec.obs_type:
        raise ValueError(
            f"{model_file} was trained on obs_type {spec.obs_type!r} (its JSON sidecar), "
            f"this env has obs_type {task.obs_type!r}"
        )
    camera = task.camera
    if spec.is_image:  # a vector policy's input does not depend on the image size
        default = CameraConfig()
        want = spec.camera_size or (default.width, default.height)
        if (camera.width, camera.height) != tuple(want):
            raise ValueError(
                f"{model_file} was trained on {want[0]} x {want[1]} px images (its JSON "
                f"sidecar), this env's camera is {camera.width} x {camera.height} px"
            )
    want_action = getattr(model.action_space, "shape", None)
    if want_action != env.action_space.shape:
        raise ValueError(
            f"{model_file} acts in a space of shape {want_action}, this env's action space "
            f"is {env.action_space}"
        )


def make_agent(name: str, env: gym.Env, **kwargs: Any) -> Any:
    """Build an agent for ``env`` by name.

    ``nc``, ``sc``, ``fc`` (the paper's NMPC), ``nc_eq``, ``sc_eq``, ``fc_eq`` (the same
    regulating theta_r to the curve's equilibrium), ``pid``, ``pure_pursuit``,
    ``distilled_fc`` (FC distilled into an MLP, :mod:`vpf_gym.distilled`), or a
    saved Stable-Baselines3 policy: ``<algo>:<file.zip>`` (``ppo:models/ppo.zip``) or
    just ``<file.zip>``, or a policy shipped with the package by name
    (``ppo:features_best``; :func:`vpf_gym.rl.policy_io.shipped_policies`). A policy is
    loaded by :func:`vpf_gym.rl.load_policy` from its ``.zip`` (a shipped one's ``.pt``)
    and JSON sidecar (which names the algorithm and the observation type); an
    env whose observation type, image size or action space differ from the policy's
    raises ``ValueError``, as do unknown names. ``kwargs`` go to the agent's
    constructor (to SB3's ``load`` for a policy).
    """
    parsed = parse_policy_name(name)
    if parsed is not None:
        from vpf_gym.rl import load_policy

        model, spec, _ = load_policy(parsed[1], parsed[0], **kwargs)
        _check_policy_env(parsed[1], spec, model, env)
        return model
    if name not in AGENTS:
        raise ValueError(
            f"unknown agent {name!r}; allowed: {', '.join(AGENTS)} or "
            "<algo>:<model.zip> for a Stable-Baselines3 model"
        )
    return AGENTS[name](env, **kwargs)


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


def run_episode(
    env: gym.Env,
    agent: Any,
    seed: int | None = None,
    max_steps: int | None = None,
    platform: str | PlatformModel | Mapping[str, Any] | None = None,
) -> Trace:
    """Run one episode of ``agent`` in ``env`` from ``reset(seed=seed)``.

    Stops at termination, truncation or ``max_steps`` decisions. ``compute_time`` [s] is
    the wall time of each ``predict`` call (image to action for image observations).

    ``platform`` (a name such as ``"paper_pc"``, a
    :class:`~vpf_gym.platform.PlatformModel` or a dict of its fields; see
    :func:`~vpf_gym.platform.make_platform`): after each ``predict`` the agent's work
    (:func:`~vpf_gym.platform.agent_work`) is priced on that platform and set as the
    env's ``compute_delay`` before ``env.step``; the trace gets it as ``platform_time``
    [s] (and, from the env's ``info``, ``compute_delay`` and ``frames_dropped``). The
    env's previous delay is restored at the end. ``None`` leaves the env's delay alone.
    The trace has one row per camera frame: frames dropped while the agent computed are
    rows with ``decision = 0``.
    """
    model = None if platform is None else make_platform(platform)
    saved_delay = None
    if model is not None:
        try:
            saved_delay = env.get_wrapper_attr("compute_delay")
        except AttributeError:
            raise TypeError(
                f"run_episode(platform={model.name!r}) needs an env with a compute_delay "
                f"(VisualPathFollowEnv), got {env}"
            ) from None
    obs, info = env.reset(seed=seed)
    trace = Trace(dt=env.get_wrapper_attr("task_spec").dt)
    first = {"compute_time": 0.0, **{k: math.nan for k in _report_columns(agent)}}
    if model is not None:
        first["platform_time"] = 0.0
    trace.record(info, first)
    if hasattr(agent, "reset"):
        agent.reset()
    state, start = None, True
    steps = 0
    try:
        while max_steps is None or steps < max_steps:
            t0 = time.perf_counter()
            action, state = agent.predict(
                obs, state=state, episode_start=np.array([start]), deterministic=True
            )
            compute = time.perf_counter() - t0
            start = False
            extra = {"compute_time": compute, **_report_columns(agent)}
            if model is not None:
                delay = model.compute_time(agent_work(agent))
                env.set_wrapper_attr("compute_delay", delay, force=False)
                extra["platform_time"] = delay
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            trace.record(info, extra)
            if terminated or truncated:
                trace.terminated, trace.truncated = bool(terminated), bool(truncated)
                break
    finally:
        if model is not None:
            env.set_wrapper_attr("compute_delay", saved_delay, force=False)
    trace.success = bool(info.get("is_success", False))
    return trace
