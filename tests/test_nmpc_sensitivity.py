"""benchmarks/nmpc_sensitivity.py: NC and FC are insensitive to rounding at their input;
SC's known sensitivity (its terminal-region branch choice) is an expected failure that
turns into a pass, and must be recorded, when it is fixed."""

from __future__ import annotations

import importlib.util
import os

import pytest

HERE = os.path.dirname(__file__)
spec = importlib.util.spec_from_file_location(
    "nmpc_sensitivity", os.path.join(HERE, "..", "benchmarks", "nmpc_sensitivity.py")
)
assert spec is not None and spec.loader is not None
sensitivity = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sensitivity)


def _max_command_change(agent: str) -> float:
    inputs, cfg = sensitivity.record_inputs(agent, 0.1, 0)
    return sensitivity.replay(inputs, cfg, 0)["max"]


@pytest.mark.parametrize("agent", ["nc", "fc"])
def test_a_rounding_change_of_the_state_moves_the_command_by_rounding(agent):
    assert _max_command_change(agent) < 1e-12


@pytest.mark.xfail(strict=True, reason="SC's terminal-region branch follows rounding at the vertex")
def test_sc_is_insensitive_to_rounding_too():
    assert _max_command_change("sc") < 1e-12
