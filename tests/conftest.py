"""Shared test set-up: headless SDL, the ``hardware`` marker skipped unless asked for,
and the ``make_any`` fixture: the env under test, single or a sub-env of the vector env."""

from __future__ import annotations

import os
from functools import partial
from typing import Any

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--hardware", action="store_true", help="run tests that need a real EV3 robot and webcam"
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs hardware; run with --hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


# The envs the tests taking ``make_any`` run on: the single env, and sub-envs of the
# native vector env seen as single envs (tests/vector_views.py), so that every env test
# that means something for a vector env passes on both (the "nothing is lost").
ENV_KINDS = ("single", "vector1", "vector3")


def make_kind(kind: str, **kwargs: Any) -> Any:
    """``single``: gym.make's env; ``vector1``: the sub-env of a 1-env vector env;
    ``vector3``: sub-env 1 of a 3-env one, the others stepped with random actions."""
    import gymnasium as gym

    import vpf_gym  # noqa: F401  (registers the env)

    if kind == "single":
        return gym.make("VisualPathFollow-v1", **kwargs)
    from vector_views import SubEnvView

    return SubEnvView(1, 0, **kwargs) if kind == "vector1" else SubEnvView(3, 1, **kwargs)


@pytest.fixture(params=ENV_KINDS)
def make_any(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Any:
    """A factory of the env under test, one of :data:`ENV_KINDS` (``vector3`` with the
    batched tick, RobotBatch; ``vector1`` runs the scalar one). A test may take fewer:
    ``@pytest.mark.parametrize("make_any", ["single", "vector3"], indirect=True)``."""
    if request.param == "vector3":
        from vpf_gym.envs import sim_backend  # where SimBackend reads it

        monkeypatch.setattr(sim_backend, "SCALAR_TICK_MAX", 0)
    return partial(make_kind, request.param)
