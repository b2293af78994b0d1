"""The agents: the frame-by-frame agent base, classical baselines, the distilled FC,
the registry of agents by name and the episode loop.

* :mod:`~vpf_gym.agents.base`: :class:`FrameAgent` (observation -> features -> omega ->
  the env's action) and its parts;
* :mod:`~vpf_gym.agents.baselines`: a PID on (Z, theta_r) and pure pursuit;
* :mod:`~vpf_gym.agents.distilled`: FC distilled into a small MLP;
* :mod:`~vpf_gym.agents.registry`: :func:`make_agent` by name (the paper's NMPC agents
  live in :mod:`vpf_gym.mpc_agents`, trained policies in :mod:`vpf_gym.rl`);
* :mod:`~vpf_gym.agents.rollout`: :func:`run_episode`, one episode into a trace.
"""

from vpf_gym.agents.base import (
    ACTION_TYPES,
    SOURCES,
    VISION_METHODS,
    ActionMapper,
    FeatureReader,
    FrameAgent,
    Observation,
)

__all__ = [
    "ACTION_TYPES",
    "SOURCES",
    "VISION_METHODS",
    "ActionMapper",
    "FeatureReader",
    "FrameAgent",
    "Observation",
]
