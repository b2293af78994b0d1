"""Rollout digests of the simulator recorded before the task core owned the step.

The step loops of the single and the vector env moved into one core
(:class:`vpf_gym.envs.core.TaskCore`) with every number unchanged: the digests in
``tests/data/step_reference.json`` were recorded on commit 189be00 (the three separate
step loops) and ``tests/test_step_reference.py`` checks that today's envs reproduce
them, observations, rewards and every info key, bit for bit. They run
``VisualPathFollow-v0`` (release 0.2.0's raster images, which 189be00 drew; v1 draws
them from the tape's geometry). Re-record only for a change that is meant to alter
results: ``python tests/step_reference.py --write``.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
from typing import Any

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the env)

REFERENCE = pathlib.Path(__file__).parent / "data" / "step_reference.json"
# Every observation type, every action type, delays within and beyond Ts, each kind of
# randomization and random paths.
CASES: dict[str, dict[str, Any]] = {
    "rgb": {},
    "gray": {"obs_type": "gray"},
    "features": {"obs_type": "features"},
    "state_delay": {"obs_type": "state", "compute_delay": 0.45},
    "dict_delay": {"obs_type": "dict", "compute_delay": 0.15},
    "random_noise": {
        "obs_type": "features",
        "path": "random",
        "randomization": {
            "image_noise": 4.0,
            "start_offset": 0.02,
            "camera_jitter": 0.01,
            "line_width": 0.2,
        },
    },
    "unicycle_state": {"obs_type": "state", "action_type": "unicycle", "path": "s_curve"},
    "wheels_gray_delay": {"obs_type": "gray", "action_type": "wheels", "compute_delay": 0.6},
}


def _info_text(info: dict[str, Any]) -> str:
    parts = []
    for key in sorted(info):
        value = info[key]
        if key == "skipped_frames":
            parts.append(repr([_info_text(frame) for frame in value]))
        elif isinstance(value, dict):
            parts.append(repr(sorted(value.items())))
        else:
            parts.append(f"{key}={np.asarray(value).tolist()!r}")
    return ";".join(parts)


def _policy(info: dict[str, Any], rng: np.random.Generator, size: int) -> np.ndarray:
    """A noisy PD on the true errors: long episodes, some lost (then a reset)."""
    a = float(np.clip(-8 * info["Z"] - 2 * info["theta_r"] + 0.3 * rng.standard_normal(), -1, 1))
    return np.array([a] if size == 1 else [0.6, a], np.float32)


def single_digest(steps: int = 60, **kwargs: Any) -> str:
    """The single env's rollout: every observation, reward, flag and info."""
    env = gym.make("VisualPathFollow-v0", **kwargs)
    h = hashlib.sha256()
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(steps):
        for part in obs.values() if isinstance(obs, dict) else (obs,):
            h.update(np.asarray(part).tobytes())
        h.update(_info_text(info).encode())
        obs, reward, terminated, truncated, info = env.step(
            _policy(info, rng, env.action_space.shape[0])
        )
        h.update(repr((reward, terminated, truncated)).encode())
        if terminated or truncated:
            obs, info = env.reset()
    return h.hexdigest()


def vector_digest(steps: int = 40, num_envs: int = 3, **kwargs: Any) -> str:
    """The vector env's rollout with random actions (autoresets included)."""
    env = gym.make_vec("VisualPathFollow-v0", num_envs=num_envs, **kwargs)
    h = hashlib.sha256()
    obs, info = env.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(steps):
        for part in obs.values() if isinstance(obs, dict) else (obs,):
            h.update(np.asarray(part).tobytes())
        h.update(repr(sorted((k, np.asarray(v).tolist()) for k, v in info.items())).encode())
        actions = rng.uniform(-0.4, 0.4, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(actions)
        h.update(reward.tobytes() + terminated.tobytes() + truncated.tobytes())
    return h.hexdigest()


def digests() -> dict[str, str]:
    out = {f"single/{name}": single_digest(**kwargs) for name, kwargs in CASES.items()}
    for name in ("rgb", "state_delay", "random_noise", "dict_delay"):
        out[f"vector/{name}"] = vector_digest(**CASES[name])
    return out


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        REFERENCE.write_text(json.dumps(digests(), indent=1) + "\n")
    else:
        print(json.dumps(digests(), indent=1))
