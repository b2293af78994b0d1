"""A local Ray instance that a sweep starts is shut down: before ``run_cells`` returns
(library calls), or in the background inside ``background_shutdown()`` (the CLI), where
the next sweep and the end of the context wait for it. Real local Ray, no mock."""

from __future__ import annotations

import pytest
import sweep_cells

from vpf_gym.experiments.sweep import ray_backend, run_cells


@pytest.fixture
def ray():
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()  # each sweep here starts its own local instance
    return ray


def test_a_library_sweep_returns_with_its_ray_shut_down(ray):
    before = ray_backend._shutdown
    assert run_cells(sweep_cells.square, [(2,), (3,)], 2, backend="ray") == [4, 9]
    assert not ray.is_initialized()
    assert ray_backend._shutdown is before  # no thread: shut down within the call


def test_in_background_shutdown_the_next_sweep_and_the_exit_wait_for_it(ray):
    with ray_backend.background_shutdown():
        assert run_cells(sweep_cells.square, [(2,), (3,)], 2, backend="ray") == [4, 9]
        first = ray_backend._shutdown
        assert first is not None
        # a second sweep at once: its session waits for the first one's shutdown
        assert run_cells(sweep_cells.square, [(4,), (5,)], 2, backend="ray") == [16, 25]
        assert not first.is_alive()
        last = ray_backend._shutdown
    assert last is not first and not last.is_alive()
    assert not ray.is_initialized()
