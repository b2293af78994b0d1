"""The vector env's batches: observation buffers and Gymnasium's dict-of-arrays infos."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

# The single env's info keys the vector env reports, as (N,) or (N, k) arrays.
INFO_KEYS = (
    "Z",
    "theta_r",
    "curvature",
    "s",
    "progress",
    "path_visible",
    "v",
    "omega",
    "is_success",
    "v_cmd",
    "omega_cmd",
    "time",
    "pose",
    "wheel_speeds",
    "wheel_refs",
)
REWARD_TERMS = ("progress", "lateral", "heading", "action_change", "path_lost")


def new_obs(space: spaces.Space[Any]) -> Any:
    """An uninitialised batch of the (batched) observation ``space``: an array or a dict
    of them (the caller writes every row)."""
    if isinstance(space, spaces.Dict):
        return {key: np.empty(sub.shape or (), sub.dtype) for key, sub in space.spaces.items()}
    return np.empty(space.shape or (), space.dtype)


def put_obs(obs: Any, i: int, o: Any) -> None:
    """Write sub-env ``i``'s observation ``o`` into the batch ``obs``."""
    if isinstance(obs, dict):
        for key in obs:
            obs[key][i] = o[key]
    else:
        obs[i] = o


def copy_rows(dst: Any, src: Any, rows: np.ndarray) -> None:
    """Copy the sub-envs where ``rows`` (N,) is True from batch ``src`` to ``dst``."""
    if isinstance(dst, dict):
        for key in dst:
            dst[key][rows] = src[key][rows]
    else:
        dst[rows] = src[rows]


def info_columns(n: int) -> dict[str, Any]:
    """Zeroed info columns of ``n`` sub-envs (``reward_terms``: a dict of columns)."""
    cols: dict[str, Any] = {key: np.zeros(n) for key in INFO_KEYS}
    cols["path_visible"] = np.zeros(n, dtype=bool)
    cols["is_success"] = np.zeros(n, dtype=bool)
    cols["pose"] = np.zeros((n, 3))
    cols["wheel_speeds"] = np.zeros((n, 2))
    cols["wheel_refs"] = np.zeros((n, 2))
    cols["reward_terms"] = {name: np.zeros(n) for name in REWARD_TERMS}
    return cols


def put_info(cols: dict[str, Any], i: int, info: Mapping[str, Any]) -> None:
    """Write a single env's ``info`` into row ``i`` of the columns."""
    for key in INFO_KEYS:
        cols[key][i] = info[key]
    for name, col in cols["reward_terms"].items():
        col[i] = info["reward_terms"].get(name, 0.0)


def gymnasium_infos(cols: dict[str, Any], n: int) -> dict[str, Any]:
    """Copies of the columns with Gymnasium's ``_key`` masks (every sub-env has each key)."""
    infos: dict[str, Any] = {}
    everywhere = np.ones(n, dtype=bool)
    for key, col in cols.items():
        if key == "reward_terms":
            infos[key] = {name: values.copy() for name, values in col.items()}
        else:
            infos[key] = col.copy()
        infos["_" + key] = everywhere.copy()
    return infos
