"""Each registered version of the env keeps the behaviour of its release (CHANGELOG.md):
seeded rollouts give the results recorded in ``tests/data/env_v<k>.json``.
``VisualPathFollow-v0`` is release 0.2.0 (images warped from a floor raster),
``VisualPathFollow-v1`` release 0.3.0 (images drawn from the tape's geometry).

Gymnasium's rule: a change that alters results registers the id with the next version.
When this test fails, the env's results changed: either the change is a bug, or it is
wanted, and then the env gets the next version (its Version History and the CHANGELOG
say what changed) and this file a record of it, written with
``python tests/test_env_version.py --write <id>``. Rounding noise is not a change: floats
compare to 1e-9 relative; the camera images (uint8) exactly, by digest.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
RELEASES = {"VisualPathFollow-v0": "0.2.0", "VisualPathFollow-v1": "0.3.0"}  # id -> release
# (name, make kwargs, reset seed, steps): ground truth, images, a random path, the other
# two action types, and a compute delay beyond Ts (dropped frames)
ROLLOUTS: list[tuple[str, dict[str, Any], int, int]] = [
    ("state_paper", {"obs_type": "state", "path": "paper"}, 0, 150),
    ("rgb_paper", {"obs_type": "rgb", "path": "paper"}, 0, 40),
    ("features_random", {"obs_type": "features", "path": "random"}, 7, 80),
    (
        "unicycle_s_curve",
        {"obs_type": "state", "path": "s_curve", "action_type": "unicycle"},
        1,
        60,
    ),
    ("wheels_line", {"obs_type": "state", "path": "line", "action_type": "wheels"}, 2, 40),
    ("delay_paper", {"obs_type": "state", "path": "paper", "compute_delay": 0.3}, 3, 40),
]
INFO_KEYS = ("Z", "theta_r", "curvature", "s", "progress", "v", "omega", "time")


def record_file(env_id: str) -> str:
    return os.path.join(DATA, f"env_{env_id.rsplit('-', 1)[1]}.json")


def rollout(env_id: str, kwargs: dict[str, Any], seed: int, steps: int) -> dict[str, Any]:
    """A seeded rollout of PID plus seeded action noise (so the robot stays on the path
    and still exercises the whole action range): its rewards, last info and a digest of
    every observation."""
    from vpf_gym.agents.registry import make_agent

    env = gym.make(env_id, **kwargs)
    agent = make_agent("pid", env)
    noise = np.random.default_rng(seed).normal(0.0, 0.1, size=(steps, *env.action_space.shape))
    obs, info = env.reset(seed=seed)
    digest = hashlib.sha256(np.ascontiguousarray(obs).tobytes())
    rewards, ended = [], None
    for k in range(steps):
        action, _ = agent.predict(obs)
        obs, reward, terminated, truncated, info = env.step((action + noise[k]).astype(np.float32))
        digest.update(np.ascontiguousarray(obs).tobytes())
        rewards.append(float(reward))
        if terminated or truncated:
            ended = k
            break
    env.close()
    last = {key: float(info[key]) for key in INFO_KEYS}
    if np.asarray(obs).dtype != np.uint8:
        last["obs"] = [float(x) for x in np.asarray(obs).ravel()]
    return {"rewards": rewards, "ended": ended, "last": last, "obs_sha256": digest.hexdigest()}


def _record(env_id: str) -> dict[str, Any]:
    with open(record_file(env_id), encoding="utf-8") as f:
        return json.load(f)


@pytest.mark.parametrize("env_id", sorted(RELEASES))
@pytest.mark.parametrize(
    ("name", "kwargs", "seed", "steps"), ROLLOUTS, ids=[r[0] for r in ROLLOUTS]
)
def test_each_version_gives_the_results_of_its_release(env_id, name, kwargs, seed, steps):
    want = _record(env_id)["rollouts"][name]
    got = rollout(env_id, kwargs, seed, steps)
    bump = f"{env_id}'s results changed ({name}): a bug, or bump the id (see this module)"
    assert got["ended"] == want["ended"], bump
    np.testing.assert_allclose(got["rewards"], want["rewards"], rtol=1e-9, atol=1e-12, err_msg=bump)
    for key, value in want["last"].items():
        np.testing.assert_allclose(got["last"][key], value, rtol=1e-9, atol=1e-12, err_msg=bump)
    if kwargs["obs_type"] in ("rgb", "gray"):  # images: exactly, every pixel of every frame
        assert got["obs_sha256"] == want["obs_sha256"], bump


@pytest.mark.parametrize("env_id", sorted(RELEASES))
def test_the_record_is_of_the_registered_version_and_release(env_id):
    record = _record(env_id)
    assert record["env_id"] == env_id and env_id in gym.registry
    assert record["release"] == RELEASES[env_id]  # the release it names (CHANGELOG.md)
    assert {r[0] for r in ROLLOUTS} == set(record["rollouts"])


def test_the_newest_version_is_the_default():
    newest = max(RELEASES, key=lambda env_id: int(env_id.rsplit("-v", 1)[1]))
    assert gym.make(newest).unwrapped.task == vpf_gym.TaskConfig()


def main() -> None:
    if len(sys.argv) != 3 or sys.argv[1] != "--write" or sys.argv[2] not in RELEASES:
        ids = "|".join(RELEASES)
        raise SystemExit(f"usage: python tests/test_env_version.py --write {{{ids}}}")
    env_id = sys.argv[2]
    record = {
        "env_id": env_id,
        "release": RELEASES[env_id],
        "rollouts": {name: rollout(env_id, kw, seed, steps) for name, kw, seed, steps in ROLLOUTS},
    }
    with open(record_file(env_id), "w", encoding="utf-8") as f:
        json.dump(record, f, indent=1)
        f.write("\n")
    print(f"wrote {record_file(env_id)}")


if __name__ == "__main__":
    main()
