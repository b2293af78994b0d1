"""examples/rllib_ppo.py trains RLlib's PPO on the env by id, sampling on a Ray actor.

RLlib pins its own gymnasium, so it lives in a venv of its own (``pip install -e
".[rllib]"``) and this test skips where it is missing, except with ``VPF_REQUIRE_RLLIB=1``
(as .ci/run sets in that venv): then a missing RLlib fails, so CI cannot skip it silently.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"
BATCH = 200  # env steps of the one iteration


def _require_rllib() -> None:
    if os.environ.get("VPF_REQUIRE_RLLIB") == "1":
        try:
            import ray.rllib  # noqa: F401
        except ImportError as e:
            pytest.fail(f"VPF_REQUIRE_RLLIB=1 but RLlib does not import: {e!r}")
    else:
        pytest.importorskip("ray.rllib", reason='RLlib: pip install -e ".[rllib]" (own venv)')


@pytest.fixture(scope="module")
def example() -> Iterator[ModuleType]:
    """The example as a module, with a local Ray (1 CPU for PPO, 1 for the env runner)
    that is shut down after the test."""
    _require_rllib()
    import ray

    spec = importlib.util.spec_from_file_location("rllib_ppo", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        yield module
    finally:
        ray.shutdown()


def test_one_ppo_iteration_on_a_remote_env_runner(example: ModuleType, capsys) -> None:
    # --env-runners 1: the env is made in a Ray actor that never imported vpf_gym, so
    # this fails (NameNotFound) unless the id itself makes gymnasium import the package
    results = example.main(["--iterations", "1", "--env-runners", "1", "--batch", str(BATCH)])
    assert len(results) == 1
    result: dict[str, Any] = results[0]
    assert result["training_iteration"] == 1
    runners, learner = result["env_runners"], result["learners"]["default_policy"]
    assert runners["num_env_steps_sampled_lifetime"] >= BATCH
    # a random policy loses the path within a few steps: episodes ended, each with the
    # env's one-off path_lost penalty (-100), so RLlib saw our rewards and terminations
    assert runners["num_episodes_lifetime"] >= 1
    assert math.isfinite(runners["episode_return_mean"])
    assert runners["episode_return_min"] < -50
    # PPO's update ran on the batch, with finite losses
    assert learner["num_module_steps_trained"] >= BATCH
    for key in ("policy_loss", "vf_loss", "total_loss", "entropy"):
        assert math.isfinite(float(learner[key])), (key, learner[key])
    assert "iteration 1:" in capsys.readouterr().out
