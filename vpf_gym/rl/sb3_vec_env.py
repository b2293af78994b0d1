"""A Gymnasium ``VectorEnv`` as a Stable-Baselines3 ``VecEnv``.

SB3 algorithms take only their own ``VecEnv``, whose step API differs from Gymnasium's:
``step_wait`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated or
truncated``, a list of per-env info dicts, and a sub-env that finished is reset *at
once*: its row of ``obs`` is already the new episode's first observation, the final one
is ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` says
the episode was cut by the time limit rather than ended (``truncated and not
terminated``), exactly as SB3's ``DummyVecEnv`` does. Gymnasium's default
(``AutoresetMode.NEXT_STEP``) resets on the *next* step instead, so the adapter resets
the finished sub-envs itself right after the step with ``reset(options={"reset_mask":
dones})`` (native vector env, ``SyncVectorEnv`` and ``AsyncVectorEnv`` all accept it),
which also clears their pending autoreset.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices


class GymnasiumVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` in next-step autoreset mode.

    ``venv`` e.g. ``gym.make_vec("VisualPathFollow-v1", num_envs=16, obs_type="state")``.
    Seeds follow SB3: ``seed(s)`` then ``reset()`` seeds sub-env i with ``s + i`` (as
    ``DummyVecEnv`` does, and as the native vector env does with ``reset(seed=s)``).
    Attribute access (``get_attr``, ``env_method``) reaches the vector env itself, the
    same object for every index.
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode is not AutoresetMode.NEXT_STEP:
            raise ValueError(
                f"GymnasiumVecEnv needs a VectorEnv in AutoresetMode.NEXT_STEP, got {mode}"
            )
        self.venv = venv
        self.render_mode = venv.render_mode  # rgb_array: get_images() is venv.render()
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> Any:
        seeds, options = self._seeds, self._options
        seed: Any = None if all(s is None for s in seeds) else list(seeds)
        if any(options) and any(o != options[0] for o in options):
            raise ValueError("GymnasiumVecEnv passes one options dict to every sub-env")
        obs, info = self.venv.reset(seed=seed, options=options[0] or None)
        self.reset_infos = _info_list(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = np.logical_or(terminated, truncated)
        infos = _info_list(info, self.num_envs)
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if dones.any():
            finished = [int(j) for j in np.nonzero(dones)[0]]
            for j in finished:
                infos[j]["terminal_observation"] = _row(obs, j)
            fresh, reset_info = self.venv.reset(options={"reset_mask": dones})
            obs = _merge_rows(obs, fresh, dones)
            reset_list = _info_list(reset_info, self.num_envs)
            for j in finished:
                self.reset_infos[j] = reset_list[j]
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv.unwrapped, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        method = getattr(self.venv.unwrapped, method_name)
        return [method(*method_args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each sub-env's frame (Gymnasium's ``render()`` tuple) with ``render_mode=
        "rgb_array"``; SB3's ``render()`` tiles them. Without it, None for each."""
        frames = self.venv.render() if self.render_mode == "rgb_array" else None
        if frames is None:
            return [None for _ in range(self.num_envs)]
        return [np.asarray(frame) for frame in frames]

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))


def _info_list(info: dict[str, Any], num: int) -> list[dict[str, Any]]:
    """Gymnasium's dict of arrays (with ``_key`` masks) as SB3's list of dicts."""
    out: list[dict[str, Any]] = [{} for _ in range(num)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        rows = range(num) if mask is None else np.flatnonzero(mask).tolist()
        if isinstance(value, dict):
            subs = _info_list(value, num)
            for i in rows:
                out[i][key] = subs[i]
        elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
            items = value.tolist()  # Python scalars, as .item() gives, in one call
            for i in rows:
                out[i][key] = items[i]
        else:
            for i in rows:
                item = value[i]
                out[i][key] = item.item() if isinstance(item, np.generic) else item
    return out


def _row(obs: Any, i: int) -> Any:
    if isinstance(obs, dict):
        return {key: value[i].copy() for key, value in obs.items()}
    return obs[i].copy()


def _merge_rows(obs: Any, fresh: Any, rows: np.ndarray) -> Any:
    if isinstance(obs, dict):
        return {key: _merge_rows(obs[key], fresh[key], rows) for key in obs}
    out = np.array(obs, copy=True)
    out[rows] = fresh[rows]
    return out
