"""Today's envs reproduce the rollouts recorded before the task core owned the step."""

import json

import pytest
from step_reference import CASES, REFERENCE, single_digest, vector_digest

RECORDED = json.loads(REFERENCE.read_text())


@pytest.mark.parametrize("name", sorted(CASES))
def test_single_env_reproduces_the_recorded_rollout(name):
    assert single_digest(**CASES[name]) == RECORDED[f"single/{name}"]


@pytest.mark.parametrize("name", ["rgb", "state_delay", "random_noise", "dict_delay"])
def test_vector_env_reproduces_the_recorded_rollout(name):
    assert vector_digest(**CASES[name]) == RECORDED[f"vector/{name}"]
