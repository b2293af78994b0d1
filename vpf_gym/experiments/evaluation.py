"""An episode of an agent on a modelled computer, and the one cell every experiment runs.

:func:`run_episode` is :func:`vpf_gym.agents.rollout.run_episode` with a ``platform``
(:mod:`vpf_gym.experiments.platform`): each decision's compute time is modelled on
that computer and applied as the env's compute delay, so a slow solver drops camera
frames as the paper's did. :func:`run_cell` is one seeded episode of a named agent
(:func:`vpf_gym.agents.registry.make_agent`) in a fresh env: the paper, latency and
evaluation experiments and the sweeps all run their cells through it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym

from vpf_gym.agents import rollout
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.platform import PlatformModel, agent_work, make_platform
from vpf_gym.metrics import Trace


def run_episode(
    env: gym.Env,
    agent: Any,
    seed: int | None = None,
    max_steps: int | None = None,
    platform: str | PlatformModel | Mapping[str, Any] | None = None,
) -> Trace:
    """Run one episode of ``agent`` in ``env`` from ``reset(seed=seed)``
    (:func:`vpf_gym.agents.rollout.run_episode`).

    ``platform`` (a name such as ``"paper_pc"``, a
    :class:`~vpf_gym.experiments.platform.PlatformModel` or a dict of its fields; see
    :func:`~vpf_gym.experiments.platform.make_platform`): after each ``predict`` the
    agent's work (:func:`~vpf_gym.experiments.platform.agent_work`) is priced on that
    platform and set as the env's ``compute_delay`` before ``env.step``; the trace gets
    it as ``platform_time`` [s] (and, from the env's ``info``, ``compute_delay`` and
    ``frames_dropped``). The env's previous delay is restored at the end. ``None``
    leaves the env's delay alone.
    """
    if platform is None:
        return rollout.run_episode(env, agent, seed, max_steps)
    model = make_platform(platform)
    try:
        saved_delay = env.get_wrapper_attr("compute_delay")
    except AttributeError:
        raise TypeError(
            f"run_episode(platform={model.name!r}) needs an env with a compute_delay "
            f"(VisualPathFollowEnv), got {env}"
        ) from None

    def price(agent: Any) -> dict[str, float]:
        delay = model.compute_time(agent_work(agent))
        env.set_wrapper_attr("compute_delay", delay, force=False)
        return {"platform_time": delay}

    try:
        return rollout.run_episode(env, agent, seed, max_steps, price, {"platform_time": 0.0})
    finally:
        env.set_wrapper_attr("compute_delay", saved_delay, force=False)


def run_cell(
    agent: str,
    env_kwargs: Mapping[str, Any],
    seed: int,
    agent_kwargs: Mapping[str, Any] | None = None,
    platform: str | PlatformModel | Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    configure: Callable[[Any, int], None] | None = None,
) -> tuple[Trace, Any]:
    """One seeded episode of the agent named ``agent`` in a new ``VisualPathFollow-v1``
    made with ``env_kwargs`` (closed after): its trace and the agent (for its solver
    counters). ``agent_kwargs`` go to the agent, ``platform`` to :func:`run_episode`.
    ``configure(agent, seed)``, if given, adjusts the agent before the episode (a probe
    of what an experiment's agents see; picklable for worker processes)."""
    import vpf_gym  # noqa: F401  (registers the env, in worker processes too)

    env = gym.make("VisualPathFollow-v1", **env_kwargs)
    try:
        bot = make_agent(agent, env, **dict(agent_kwargs or {}))
        if configure is not None:
            configure(bot, seed)
        trace = run_episode(env, bot, seed=seed, max_steps=max_steps, platform=platform)
    finally:
        env.close()
    return trace, bot
