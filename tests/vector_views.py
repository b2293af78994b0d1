"""Helpers of the vector env's tests; chiefly a sub-env seen as a single ``gymnasium.Env``.

The single env's tests (``tests/test_env.py``) and Gymnasium's and SB3's single-env
checkers run on the vector env through :class:`SubEnvView`: each call goes to the whole
vector env and the view returns the row of its sub-env, so what is checked is what
the vector env computes for that sub-env while the others run beside it (with random
actions of their own: they lose the path and autoreset at other times than the viewed
one, so rows that leak into each other would show). Beside it: a policy that makes
long episodes and staggered path losses, comparisons of observations and infos, and
the vector env's rollout digest (tests/test_env.py compares it across processes).
"""

from __future__ import annotations

import hashlib
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

import vpf_gym  # noqa: F401  (registers the env)

ENV_ID = "VisualPathFollow-v1"


def policy(info, k, num, gains=(8.0, 2.0)):
    """Follow the path on the true errors for 60 steps, then turn hard (the path is
    lost, so every sub-env autoresets; sub-env i 4 i steps later than sub-env 0, so
    episodes end while others run on), then follow again: long episodes and resets.
    ``gains`` (on Z, theta_r): softer ones stay stable with a compute delay > Ts."""
    kz, kt = gains
    i = np.arange(num)
    a = -kz * info["Z"] - kt * info["theta_r"] + 0.05 * np.sin(0.3 * k + i)
    a[(60 + 4 * i <= k) & (k < 75 + 4 * i)] = 1.0
    return np.clip(a, -1, 1).astype(np.float32)[:, None]


def gap(a, b):
    """The largest absolute difference of two observations or infos (dicts: key by key)."""
    if isinstance(a, dict):
        assert set(a) == set(b)
        return max((gap(a[key], b[key]) for key in a), default=0.0)
    return float(np.abs(np.asarray(a, float) - np.asarray(b, float)).max())


def assert_same_frame(single, vec, where):
    """One period's info of the single env equals the vector env's (ground truth to
    rounding: HorizonBatch sums in another order; the rest exactly or to 1e-9)."""
    assert set(single) == set(vec), where
    for key, value in single.items():
        if key == "skipped_frames":
            assert len(value) == len(vec[key]), where
            for k, (a, b) in enumerate(zip(value, vec[key], strict=True)):
                assert_same_frame(a, b, (*where, "skipped", k))
        elif isinstance(value, (bool, np.bool_)):
            assert bool(vec[key]) == value, (*where, key)
        else:
            assert gap(value, vec[key]) <= 1e-9, (*where, key)


def vector_rollout_digest(seed: int, steps: int = 12, num_envs: int = 2, **kwargs: Any) -> str:
    """rollout_digest of the vector env: every sub-env's obs, info and reward, with the
    autoresets (no break), and a compute delay beyond Ts (dropped frames)."""
    vec = gym.make_vec(
        ENV_ID,
        num_envs=num_envs,
        path="random",
        randomization={"image_noise": 4.0, "start_offset": 0.02},
        compute_delay=0.25,
        **kwargs,
    )
    obs, info = vec.reset(seed=seed)
    h = hashlib.sha256(obs.tobytes())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, r, term, trunc, info = vec.step(rng.uniform(-1, 1, (num_envs, 1)).astype(np.float32))
        h.update(obs.tobytes() + r.tobytes() + term.tobytes() + trunc.tobytes())
        h.update(repr(sorted((k, np.asarray(v).tolist()) for k, v in info.items())).encode())
    return h.hexdigest()


def row_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-env ``i``'s info from a vector info: the keys its ``_key`` masks give it."""
    row: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_") or not info["_" + key][i]:
            continue
        if isinstance(value, dict):
            row[key] = row_info(value, i)
        else:
            item = value[i]
            row[key] = item.item() if isinstance(item, np.generic) else item
    return row


class _RobotView:
    """The viewed robot's state that the single env's tests read from ``env.robot``."""

    def __init__(self, view: SubEnvView) -> None:
        self._view = view

    @property
    def wheel_angles(self) -> tuple[float, float]:
        angles = self._view.vec.unwrapped.robots.wheel_angles[:, self._view.index]
        return float(angles[0]), float(angles[1])


class SubEnvView(gym.Env):
    """Sub-env ``index`` of ``gym.make_vec(ENV_ID, num_envs, **kwargs)`` as a single env.

    ``reset(seed=s)`` seeds the viewed sub-env with ``s`` (the others with ``s + 1 + j``);
    ``step(a)`` steps every sub-env, the viewed one with ``a``; ``place(s, Z, theta_r)``
    resets only the viewed sub-env with those ``reset`` options (the vector env has no
    ``place``; without randomization the start is the same). ``np_random`` is the
    viewed sub-env's own random stream, so the checkers' determinism checks see it.
    """

    def __init__(self, num_envs: int, index: int, **kwargs: Any) -> None:
        from vpf_gym.envs.vector import VisualPathFollowVectorEnv

        self.vec = gym.make_vec(ENV_ID, num_envs=num_envs, **kwargs)
        self.index, self.num = index, num_envs
        base = self.vec.unwrapped
        assert isinstance(base, VisualPathFollowVectorEnv), "the native vector env"
        self.observation_space = base.single_observation_space
        self.action_space = base.single_action_space
        self.render_mode = base.render_mode
        self.metadata = base.metadata
        self.spec = EnvSpec(
            id="VisualPathFollowSubEnvView-v0",
            entry_point=partial(SubEnvView, num_envs, index),
            kwargs={k: v for k, v in kwargs.items() if k != "render_mode"},
            max_episode_steps=base.max_episode_steps,
        )
        self.robot = _RobotView(self)
        self._others = np.random.default_rng(0)  # the other sub-envs' actions

    # The viewed sub-env's random stream (Gymnasium's checkers read env._np_random).
    @property  # type: ignore[override]
    def _np_random(self) -> np.random.Generator | None:
        return self.vec.unwrapped.scenes[self.index].np_random

    @_np_random.setter
    def _np_random(self, value: np.random.Generator | None) -> None:
        self.vec.unwrapped.scenes[self.index].np_random = value

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        seeds = None
        if seed is not None:
            seeds = [seed + 1 + j for j in range(self.num)]
            seeds[self.index] = seed
            self._others = np.random.default_rng(seed + 10_000)
        obs, info = self.vec.reset(seed=seeds, options=options)
        return self._row(obs), row_info(info, self.index)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float32)
        if a.shape == self.action_space.shape:
            actions = self._others.uniform(-1, 1, (self.num, *a.shape)).astype(np.float32)
            actions[self.index] = a
        else:  # let the vector env name the bad shape
            actions = np.tile(a, (self.num, 1))
        obs, reward, terminated, truncated, info = self.vec.step(actions)
        i = self.index
        return (
            self._row(obs),
            float(reward[i]),
            bool(terminated[i]),
            bool(truncated[i]),
            row_info(info, i),
        )

    def place(self, s: float, offset: float = 0.0, heading: float = 0.0) -> tuple[Any, dict]:
        mask = np.zeros(self.num, dtype=bool)
        mask[self.index] = True
        options = {"reset_mask": mask, "start_s": s, "start_offset": offset}
        obs, info = self.vec.reset(options={**options, "start_heading": heading})
        return self._row(obs), row_info(info, self.index)

    def render(self) -> Any:
        frames = self.vec.render()
        return None if frames is None else frames[self.index]

    def camera_image(self) -> np.ndarray:
        return self.vec.unwrapped.camera_images()[self.index]

    def close(self) -> None:
        self.vec.close()

    def _row(self, obs: Any) -> Any:
        if isinstance(obs, dict):
            return {key: value[self.index].copy() for key, value in obs.items()}
        return obs[self.index].copy()

    # What the single env's tests read from env.unwrapped.
    @property
    def camera(self) -> Any:
        return self.vec.unwrapped.camera

    @property
    def task(self) -> Any:
        return self.vec.unwrapped.task

    @property
    def robot_config(self) -> Any:
        return self.vec.unwrapped.robot_config

    @property
    def path(self) -> Any:
        return self.vec.unwrapped.scenes[self.index].path

    @property
    def scene(self) -> Any:
        return self.vec.unwrapped.scenes[self.index]

    @property
    def floor(self) -> Any:
        return self.scene.floor
