"""Wrappers that model the computer in the loop: compute latency and lost camera frames.

The paper's key finding at 0.2 m/s (Figs 11-12) is that an optimisation slower than the
camera period costs frames: while the controller is busy the robot keeps executing its
previous command and the frames captured meanwhile are never processed. The env core
models this (its ``compute_delay``); :class:`ComputeLatency` sets that delay per step
from a fixed value or the agent's measured wall time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from vpf_gym.config import TaskConfig

MAX_DELAY = TaskConfig._ranges["compute_delay"][1]  # [s] the env's compute_delay limit


class ComputeLatency(gym.Wrapper):
    """Set the env's compute delay of each action from a fixed value or the agent's time.

    The delay d of an action is either ``fixed`` [s], or ``slowdown`` times the time
    between this wrapper handing out the observation and receiving the action (the
    agent's real compute time, scaled to emulate a slower computer), read from
    ``clock`` (default :func:`time.perf_counter`). Before each step d is set on the env
    core with ``env.set_wrapper_attr("compute_delay", d)``; the core applies it (see
    :class:`~vpf_gym.envs.visual_path_follow.VisualPathFollowEnv`): the previous command
    runs for d, and d >= Ts drops floor(d / Ts) frames. ``info`` carries
    ``compute_delay``, ``frames_dropped`` and ``skipped_frames`` from the core.

    For a reproducible compute time that does not depend on this machine, use a
    platform model instead (:mod:`vpf_gym.experiments.platform`,
    ``run_episode(..., platform="paper_pc")``).
    """

    def __init__(
        self,
        env: gym.Env,
        fixed: float | None = None,
        slowdown: float = 1.0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        super().__init__(env)
        if fixed is not None and not (math.isfinite(fixed) and 0.0 <= fixed <= MAX_DELAY):
            raise ValueError(f"fixed delay must be in [0, {MAX_DELAY}] s, got {fixed}")
        if not (math.isfinite(slowdown) and slowdown >= 0):
            raise ValueError(f"slowdown must be >= 0, got {slowdown}")
        try:
            env.get_wrapper_attr("compute_delay")
        except AttributeError:
            raise TypeError(
                f"ComputeLatency needs an env with a compute_delay attribute "
                f"(VisualPathFollowEnv), got {env}"
            ) from None
        self.fixed, self.slowdown, self.clock = fixed, float(slowdown), clock
        self._handed_out = clock()

    def reset(self, **kwargs: Any):
        result = self.env.reset(**kwargs)
        self._handed_out = self.clock()
        return result

    def step(self, action):
        if self.fixed is not None:
            delay = self.fixed
        else:
            delay = self.slowdown * (self.clock() - self._handed_out)
        self.env.set_wrapper_attr("compute_delay", delay, force=False)
        result = self.env.step(action)
        self._handed_out = self.clock()
        return result
