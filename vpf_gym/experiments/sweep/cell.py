"""One cell in a worker process, as every backend of the sweep runs it."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

# Retried (Ray's retry_exceptions, the same count on the other backends): failures of
# the machine, not of the cell. Any other exception of a seeded cell would recur on a
# retry, so it is recorded at once.
TRANSIENT: tuple[type[BaseException], ...] = (MemoryError, ConnectionError, TimeoutError)
# What one finished cell gives the driver: (index, "ok" | "failed", result | error, s).
Outcome = tuple[int, str, Any, float]


def call_cell(fn: Callable[..., Any], cell: Sequence[Any]) -> tuple[str, Any, float]:
    """Run one cell in a worker: ``("ok", result, s)`` or ``("failed", error, s)``.

    Imports ``vpf_gym`` first, so the env ids are registered in every worker process
    (an id registered only in the driver is missing on Ray workers). Exceptions in
    :data:`TRANSIENT` propagate, for the backend to retry.
    """
    import vpf_gym  # noqa: F401  (registers the env ids in this worker process)

    t0 = time.perf_counter()
    try:
        result = fn(*cell)
    except TRANSIENT:
        raise
    except Exception as exc:
        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        return "failed", f"{type(exc).__name__}: {exc}\n{text}", time.perf_counter() - t0
    return "ok", result, time.perf_counter() - t0
