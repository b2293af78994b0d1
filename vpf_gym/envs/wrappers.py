"""Wrappers that model the computer in the loop: compute latency and lost camera frames.

The paper's key finding at 0.2 m/s (Figs 11-12) is that an optimisation slower than the
camera period costs frames: while the controller is busy the robot keeps executing its
previous command and the frames captured meanwhile are never processed.
:class:`ComputeLatency` reproduces this in simulation.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np


class ComputeLatency(gym.Wrapper):
    """Apply each action late by the agent's compute time, dropping frames beyond Ts.

    The delay d of an action is either ``fixed`` [s], or ``slowdown`` times the wall time
    between this wrapper handing out the observation and receiving the action (the
    agent's real compute time, scaled to emulate a slower computer). With d < Ts the
    previous command runs for d, the new one for the rest of the period. With d >= Ts
    the agent misses floor(d / Ts) frames: the env runs that many whole periods on the
    previous command (their observations are dropped, their rewards summed) before the
    new command takes over d mod Ts into the next period. Delays are rounded to the
    inner-loop period (10 ms).

    ``info`` gains ``compute_delay`` [s] (d), ``frames_dropped`` and ``frame_age`` [s]
    (the age of the frame the action came from when it took effect, = d).
    """

    def __init__(self, env: gym.Env, fixed: float | None = None, slowdown: float = 1.0) -> None:
        super().__init__(env)
        if fixed is not None and not (math.isfinite(fixed) and fixed >= 0):
            raise ValueError(f"fixed delay must be >= 0 s, got {fixed}")
        if not (math.isfinite(slowdown) and slowdown >= 0):
            raise ValueError(f"slowdown must be >= 0, got {slowdown}")
        self.fixed, self.slowdown = fixed, float(slowdown)
        self._handed_out = time.perf_counter()
        self._previous_action: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._previous_action = np.zeros(self.action_space.shape, dtype=self.action_space.dtype)
        self._handed_out = time.perf_counter()
        return obs, info

    def step(self, action):
        received = time.perf_counter()
        delay = (
            self.fixed if self.fixed is not None else self.slowdown * (received - self._handed_out)
        )
        base = self.env.unwrapped
        dt = base.task.dt
        dropped = int(delay // dt)
        total_reward = 0.0
        for _ in range(dropped):  # the agent is still busy: these frames are lost
            base.set_action_delay(0.0)
            obs, reward, terminated, truncated, info = self.env.step(self._previous_action)
            total_reward += float(reward)
            if terminated or truncated:
                info.update(compute_delay=delay, frames_dropped=dropped, frame_age=delay)
                self._handed_out = time.perf_counter()
                return obs, total_reward, terminated, truncated, info
        base.set_action_delay(min(delay - dropped * dt, np.nextafter(dt, 0.0)))
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        finally:
            base.set_action_delay(0.0)
        self._previous_action = np.asarray(action, dtype=self.action_space.dtype)
        info.update(compute_delay=delay, frames_dropped=dropped, frame_age=delay)
        self._handed_out = time.perf_counter()
        return obs, total_reward + float(reward), terminated, truncated, info
