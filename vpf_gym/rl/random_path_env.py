"""The training envs: random paths kept for a step budget, vectorised for SB3."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from vpf_gym.rl.config import EnvSpec, TrainConfig


class RandomPathEnv(gym.Env):
    """Random paths like ``path="random"``, each one kept for ``resample_steps`` env steps.

    ``VisualPathFollow-v1`` with ``path="random"`` draws a path *and rasterises its
    floor* at every reset (~0.1 s, 10 MB); early in training, when episodes last a few
    steps, that dominates the run time. This env draws a path from the same generator
    (:func:`vpf_gym.paths.make_path` with ``path_options``) and keeps it, in an inner env
    built with that fixed path, until ``resample_steps`` env steps were spent on it;
    then the next reset draws a new one. All randomness comes from the reset seed.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        spec: EnvSpec,
        path_options: Mapping[str, Any] | None = None,
        resample_steps: int = 1_000,
        **env_kwargs: Any,
    ) -> None:
        import numpy as np

        if resample_steps < 1:
            raise ValueError(f"resample_steps must be >= 1, got {resample_steps}")
        self.env_spec = spec
        self.path_options = dict(path_options or {})
        self.resample_steps = int(resample_steps)
        self.env_kwargs = env_kwargs
        self._rng = np.random.default_rng()
        self._inner: gym.Env | None = None
        self._steps_on_path = 0
        probe = spec.make("line", **env_kwargs)
        self.observation_space, self.action_space = probe.observation_space, probe.action_space
        probe.close()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        import numpy as np

        from vpf_gym.paths import make_path

        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self._inner is None or self._steps_on_path >= self.resample_steps:
            if self._inner is not None:
                self._inner.close()
            path = make_path("random", self._rng, self.path_options)
            self._inner = self.env_spec.make(path, **self.env_kwargs)
            self._steps_on_path = 0
        return self._inner.reset(seed=int(self._rng.integers(2**31)), options=options)

    def step(self, action: Any):
        assert self._inner is not None, "call reset() before step()"
        self._steps_on_path += 1
        return self._inner.step(action)

    def close(self) -> None:
        if self._inner is not None:
            self._inner.close()
            self._inner = None


def make_vec_env(cfg: TrainConfig) -> Any:
    """The training VecEnv: ``cfg.num_envs`` sub-envs on random paths from
    ``cfg.path_options``, each path kept for ``cfg.resample_steps`` env steps of its
    sub-env, seeded ``seed, seed + 1, ...`` by the algorithm (``seed(s)`` then
    ``reset()``, as SB3's ``make_vec_env``), ``is_success`` in the episode log and
    episodes cut at ``vpf_gym.MAX_EPISODE_STEPS``.

    ``cfg.vec_env == "native"`` (the default): one :class:`VisualPathFollowVectorEnv`
    with ``path="random", path_steps=resample_steps`` through :class:`GymnasiumVecEnv`
    and ``VecMonitor``. ``"dummy"``: SB3's ``DummyVecEnv`` of monitored
    :class:`RandomPathEnv`. Both draw paths and starts from the same distributions, but
    from different random streams, so the same seed gives different episodes.
    """
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import VecMonitor

    from vpf_gym.rl.sb3_vec_env import GymnasiumVecEnv

    spec = cfg.env_spec
    env_kwargs = {"randomization": dict(cfg.randomization), "reward": dict(cfg.reward)}
    if cfg.vec_env == "native":
        venv = spec.make_vec(
            cfg.num_envs,
            "random",
            path_options=dict(cfg.path_options),
            path_steps=cfg.resample_steps,
            **env_kwargs,
        )
        return VecMonitor(GymnasiumVecEnv(venv), info_keywords=("is_success",))
    return sb3_make_vec_env(
        lambda: RandomPathEnv(spec, cfg.path_options, cfg.resample_steps, **env_kwargs),
        n_envs=cfg.num_envs,
        seed=cfg.seed,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )
