"""The vector env's batches: observation buffers and Gymnasium's dict-of-arrays infos.

Info columns (:func:`info_columns`) hold one row per sub-env: the single env's keys as
(N,) or (N, k) arrays, ``reward_terms`` a dict of (N,) arrays, and the step-only keys
(:data:`STEP_KEYS`, which a single env's reset info lacks) with the mask ``_stepped`` of
the sub-envs that have them; :func:`gymnasium_infos` turns them into Gymnasium's infos.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import repeat
from typing import Any

import numpy as np
from gymnasium import spaces

# The single env's info keys the vector env reports, as (N,) or (N, k) arrays, in the
# single env's key order (VisualPathFollowEnv._info; a skipped frame's dict is built in it).
INFO_KEYS = (
    "Z",
    "theta_r",
    "curvature",
    "s",
    "progress",
    "path_visible",
    "v",
    "omega",
    "wheel_speeds",
    "is_success",
    "v_cmd",
    "omega_cmd",
    "wheel_refs",
    "pose",
    "time",
)
REWARD_TERMS = ("progress", "lateral", "heading", "action_change", "path_lost")
# The single env's step-only keys: in a step's info, not in a reset's. ``skipped_frames``
# is an object array, element i sub-env i's list of dicts (as SyncVectorEnv batches it).
STEP_KEYS = ("compute_delay", "frames_dropped", "skipped_frames")
STEPPED = "_stepped"  # the columns' mask of the sub-envs with STEP_KEYS


def sub_env_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """The seeds of ``n`` sub-envs for ``reset(seed=seed)``: ``seed + i`` for an int,
    all None for None, or a sequence of ``n`` seeds as given."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"reset(seed=...) needs an int or {n} seeds, got {len(seeds)}")
    return seeds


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
    add_step_columns(cols, n)
    return cols


def add_step_columns(cols: dict[str, Any], n: int) -> None:
    """Add the :data:`STEP_KEYS` columns (no sub-env has them yet) to ``cols``."""
    cols["compute_delay"] = np.zeros(n)  # [s]
    cols["frames_dropped"] = np.zeros(n, dtype=np.int64)
    cols["skipped_frames"] = np.full(n, None, dtype=object)
    cols[STEPPED] = np.zeros(n, dtype=bool)


def period_columns(
    truth: Mapping[str, np.ndarray],
    poses: np.ndarray,
    lengths: np.ndarray,
    success: np.ndarray,
    measured: np.ndarray,
    wheel_speeds: np.ndarray,
    command: tuple[np.ndarray, ...],
    terms: Mapping[str, np.ndarray],
    time: np.ndarray,
) -> dict[str, Any]:
    """The info columns of one period Ts of every sub-env (no sub-env in ``_stepped``).

    ``truth``: the ground truth (``Z`` [m], ``theta_r`` [rad], ``curvature`` [1/m],
    ``s`` [m], ``visible``) (N,); ``poses`` (N, 3) [m, m, rad]; ``lengths`` [m] of the
    paths (N,); ``success`` (N,) bool; ``measured`` (2, N) odometry (v [m/s], omega
    [rad/s]); ``wheel_speeds`` (2, N) [rad/s]; ``command`` the commanded (v [m/s] (N,),
    omega [rad/s] (N,), wheel refs [rad/s] (2, N)); ``terms`` the reward terms (N,);
    ``time`` [s] (N,) of each episode. Every array is copied.
    """
    v_cmd, omega_cmd, refs = command
    cols = {
        "Z": np.array(truth["Z"], dtype=float),
        "theta_r": np.array(truth["theta_r"], dtype=float),
        "curvature": np.array(truth["curvature"], dtype=float),
        "s": np.array(truth["s"], dtype=float),
        "progress": truth["s"] / lengths,
        "path_visible": np.array(truth["visible"], dtype=bool),
        "v": measured[0].copy(),
        "omega": measured[1].copy(),
        "is_success": success.copy(),
        "v_cmd": np.array(v_cmd, dtype=float),
        "omega_cmd": np.array(omega_cmd, dtype=float),
        "time": np.array(time, dtype=float),
        "pose": poses.copy(),
        "wheel_speeds": wheel_speeds.T.copy(),
        "wheel_refs": refs.T.copy(),
        "reward_terms": {name: np.array(values, dtype=float) for name, values in terms.items()},
    }
    add_step_columns(cols, len(poses))
    return cols


def put_info(cols: dict[str, Any], i: int, info: Mapping[str, Any]) -> None:
    """Write a single env's ``info`` into row ``i`` of the columns (a reset's info has no
    :data:`STEP_KEYS`: row ``i`` is then masked out of them)."""
    for key in INFO_KEYS:
        cols[key][i] = info[key]
    for name, col in cols["reward_terms"].items():
        col[i] = info["reward_terms"].get(name, 0.0)
    stepped = all(key in info for key in STEP_KEYS)
    cols[STEPPED][i] = stepped
    for key in STEP_KEYS:
        cols[key][i] = info[key] if stepped else (None if key == "skipped_frames" else 0)


def put_step_info(
    cols: dict[str, Any], stepped: np.ndarray, delay: float, skipped: list[list[Any]]
) -> None:
    """Give the sub-envs in ``stepped`` (N,) bool the :data:`STEP_KEYS`: the step's
    compute ``delay`` [s] and, from ``skipped`` (per sub-env its list of dropped frames'
    infos; empty: none dropped), ``frames_dropped`` and ``skipped_frames``."""
    n = len(stepped)
    cols["compute_delay"][stepped] = delay
    cols[STEPPED] = stepped.copy()
    # Object arrays filled in C (fromiter), not row by row: this runs every step.
    if skipped:
        frames = np.fromiter(skipped, dtype=object, count=n)
        cols["frames_dropped"][stepped] = np.fromiter(map(len, skipped), np.int64, n)[stepped]
    else:  # each sub-env its own empty list, as each single env returns its own
        frames = np.fromiter(map(list, repeat((), n)), dtype=object, count=n)
        cols["frames_dropped"][stepped] = 0
    cols["skipped_frames"][stepped] = frames[stepped]


def copy_info_rows(dst: dict[str, Any], src: dict[str, Any], rows: np.ndarray) -> None:
    """Copy the rows where ``rows`` (N,) is True from the columns ``src`` to ``dst``."""
    for key, col in src.items():
        if key == "reward_terms":
            for name, values in col.items():
                dst[key][name][rows] = values[rows]
        else:
            dst[key][rows] = col[rows]


def frame_info(cols: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i`` of the columns as the single env's info dict of one period (Python
    scalars, arrays copied, no :data:`STEP_KEYS`): an entry of ``skipped_frames``."""
    info: dict[str, Any] = {}
    for key in INFO_KEYS:
        value = cols[key][i]
        if isinstance(value, np.ndarray):
            info[key] = value.copy()
        elif isinstance(value, np.bool_):
            info[key] = bool(value)
        else:
            info[key] = float(value)
    info["reward_terms"] = {name: float(values[i]) for name, values in cols["reward_terms"].items()}
    return info


def gymnasium_infos(cols: dict[str, Any], n: int) -> dict[str, Any]:
    """Copies of the columns with Gymnasium's ``_key`` masks: every sub-env has the
    single env's keys, the sub-envs in ``_stepped`` the :data:`STEP_KEYS` (which are left
    out when none has them, as Gymnasium leaves out a key no sub-env returned) and the
    reward terms (a reset's ``reward_terms`` is empty; masks inside the dict, as
    Gymnasium nests them; the values of the others are 0; an empty dict when no
    sub-env stepped)."""
    infos: dict[str, Any] = {}
    everywhere = np.ones(n, dtype=bool)
    stepped = cols[STEPPED]
    any_stepped = bool(stepped.any())
    for key, col in cols.items():
        if key == STEPPED or (key in STEP_KEYS and not any_stepped):
            continue
        if key == "reward_terms":
            terms: dict[str, np.ndarray] = {}
            for name, values in col.items() if any_stepped else ():
                terms[name], terms["_" + name] = values.copy(), stepped.copy()
            infos[key] = terms
        else:
            infos[key] = col.copy()
        infos["_" + key] = (stepped if key in STEP_KEYS else everywhere).copy()
    return infos
