"""The one schema of what a step reports: ``StepInfo`` columns, ``info`` and batches.

Every env's ``info``, the vector env's dict-of-arrays infos, the trace columns of
:mod:`vpf_gym.metrics` and the recordings come from here. A step's report is held as
*columns*, one row per sub-env (the single env and the robot have one row):
:data:`INFO_SCHEMA`'s keys as (N,) or (N, k) arrays, ``reward_terms`` a dict of (N,)
arrays, a backend's extra keys (the robot's link and camera health) as further (N,)
columns, and the step-only keys (:data:`STEP_KEYS`, which a reset's info lacks) with
the mask ``_stepped`` of the sub-envs that have them. :func:`frame_info` turns a row
into a single env's ``info`` dict, :func:`gymnasium_infos` the columns into
Gymnasium's vector infos.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import repeat
from typing import Any

import numpy as np
from gymnasium import spaces

# Every env's info keys, in order: (shape of one row, dtype, meaning with its unit).
INFO_SCHEMA: dict[str, tuple[tuple[int, ...], type, str]] = {
    "Z": ((), float, "[m] lateral error at P_r (true; the robot: the vision estimate)"),
    "theta_r": ((), float, "[rad] heading error at P_r"),
    "curvature": ((), float, "[1/m] path curvature at P_r"),
    "s": ((), float, "[m] arc length of P_r (the robot: integrated from odometry)"),
    "progress": ((), float, "[-] s / path length (NaN where the length is unknown)"),
    "path_visible": ((), bool, "the path crosses the horizon inside the view window"),
    "v": ((), float, "[m/s] forward speed measured by odometry over the last period"),
    "omega": ((), float, "[rad/s] yaw rate measured by odometry over the last period"),
    "wheel_speeds": ((2,), float, "[rad/s] (right, left) wheel speeds"),
    "is_success": ((), bool, "P_r reached the path's end"),
    "v_cmd": ((), float, "[m/s] commanded forward speed"),
    "omega_cmd": ((), float, "[rad/s] commanded yaw rate, after eq 41"),
    "wheel_refs": ((2,), float, "[rad/s] (right, left) wheel references, eq 42"),
    "pose": ((3,), float, "[m, m, rad] robot pose (x, y, theta); NaN where unknown"),
    "time": ((), float, "[s] periods Ts run in the episode, dropped ones included"),
}
INFO_KEYS = tuple(INFO_SCHEMA)
REWARD_TERMS = ("progress", "lateral", "heading", "action_change", "path_lost")
# The step-only keys: in a step's info, not in a reset's. ``skipped_frames`` is an
# object array, element i sub-env i's list of dicts (as SyncVectorEnv batches it).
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


ONE = np.ones(1, dtype=bool)  # the rows of a one-robot env (the single env, the robot)


def first_row(obs: Any) -> Any:
    """Row 0 of a batch of observations (a dict of them in the order ``image``,
    ``features``: the observation type's): a one-robot env's observation."""
    if isinstance(obs, dict):
        return {key: obs[key][0] for key in ("image", "features") if key in obs}
    return obs[0]


def copy_rows(dst: Any, src: Any, rows: np.ndarray) -> None:
    """Copy the sub-envs where ``rows`` (N,) is True from batch ``src`` to ``dst``."""
    if isinstance(dst, dict):
        for key in dst:
            dst[key][rows] = src[key][rows]
    else:
        dst[rows] = src[rows]


def info_columns(n: int, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Zeroed info columns of ``n`` sub-envs (``reward_terms``: a dict of columns;
    ``pose`` NaN: unknown until a backend reports it). ``extra``: a backend's further
    keys with the dtype of each (their columns zeroed, strings empty)."""
    cols: dict[str, Any] = {
        key: np.zeros((n, *shape), dtype=dtype) for key, (shape, dtype, _) in INFO_SCHEMA.items()
    }
    cols["pose"][:] = np.nan
    cols["reward_terms"] = {name: np.zeros(n) for name in REWARD_TERMS}
    for key, dtype in (extra or {}).items():
        cols[key] = np.zeros(n, dtype=dtype)
    add_step_columns(cols, n)
    return cols


def add_step_columns(cols: dict[str, Any], n: int) -> None:
    """Add the :data:`STEP_KEYS` columns (no sub-env has them yet) to ``cols``."""
    cols["compute_delay"] = np.zeros(n)  # [s]
    cols["frames_dropped"] = np.zeros(n, dtype=np.int64)
    cols["skipped_frames"] = np.full(n, None, dtype=object)
    cols[STEPPED] = np.zeros(n, dtype=bool)


def put_step_info(
    cols: dict[str, Any], stepped: np.ndarray, delay: float, skipped: list[list[Any]]
) -> None:
    """Give the sub-envs in ``stepped`` (N,) bool the :data:`STEP_KEYS`: the step's
    compute ``delay`` [s] and, from ``skipped`` (per sub-env its list of dropped frames'
    infos; empty: none dropped), ``frames_dropped`` and ``skipped_frames``."""
    n = len(stepped)
    if STEPPED not in cols:
        add_step_columns(cols, n)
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
    """Row ``i`` of the columns as a single env's info dict of one period (Python
    scalars, arrays copied, no :data:`STEP_KEYS`): a reset's info, the base of a step's,
    and an entry of ``skipped_frames``."""
    info: dict[str, Any] = {}
    for key, col in cols.items():
        if key == "reward_terms":
            info[key] = {name: float(values[i]) for name, values in col.items()}
        elif key in STEP_KEYS or key == STEPPED:
            continue
        elif col.ndim > 1:
            info[key] = col[i].copy()
        else:
            info[key] = _SCALAR[col.dtype.kind](col[i])
    return info


def step_info(cols: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i`` as a single env's step info: :func:`frame_info` with the STEP_KEYS."""
    info = frame_info(cols, i)
    info["compute_delay"] = float(cols["compute_delay"][i])
    info["frames_dropped"] = int(cols["frames_dropped"][i])
    info["skipped_frames"] = cols["skipped_frames"][i]
    return info


# Python scalars of a column's dtype kind: bool, int, unsigned, str; else float.
_SCALAR: dict[str, Any] = {"b": bool, "i": int, "u": int, "U": str, "f": float, "O": float}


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
