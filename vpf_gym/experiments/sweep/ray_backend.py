"""The Ray backend of :func:`vpf_gym.experiments.sweep.run_cells`: one Ray task per cell.

Local by default: Ray is started in this process with ``num_cpus=workers`` (one CPU per
task, so ``workers`` cells run at once) and shut down after, even if a cluster runs on
this machine or ``RAY_ADDRESS`` is set; with ``address`` the sweep joins that cluster. A
Ray session that is already initialised is used as it is and left running. Ray's own
output stays out of the terminal: no dashboard, worker logs not forwarded to the driver,
Ray's loggers at ERROR.

A local Ray instance takes about a second to stop: Ray waits for each of its processes
to exit in turn. Inside :func:`background_shutdown` (``vpf-gym`` runs every command in
it) the shutdown runs in a background thread instead, so the work after a sweep (the
tables and figures) overlaps it; the next session, and the end of the context, wait for
it. Outside it, as for any library call, Ray is shut down before ``run_cells`` returns:
code after it may start Ray again at once.

A task whose worker process died is rerun by Ray (``max_retries``), as is one that
raised an exception of :data:`~vpf_gym.experiments.sweep.runner.TRANSIENT`; a cell still failing
after that is returned as failed with Ray's error.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from vpf_gym.experiments.sweep.cell import TRANSIENT, Outcome, call_cell

_background = False  # inside background_shutdown()
_shutdown: threading.Thread | None = None  # the background shutdown of the last local Ray


def _wait_for_shutdown() -> None:
    if _shutdown is not None:
        _shutdown.join()


@contextlib.contextmanager
def background_shutdown() -> Iterator[None]:
    """Within: a local Ray instance that a sweep started is shut down in a background
    thread (about a second, in which the caller goes on). On exit: waits for it, so no
    Ray session is left behind. For a program that owns its process, such as the CLI."""
    global _background
    _background = True
    try:
        yield
    finally:
        _background = False
        _wait_for_shutdown()


@contextlib.contextmanager
def _driver_path() -> Iterator[None]:
    """``PYTHONPATH`` = the driver's ``sys.path`` while the local Ray starts: its workers
    inherit it, so they import what the driver imports (as a forked process pool does),
    e.g. cell functions in tests/ or a benchmark's folder. Restored after."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    try:
        yield
    finally:
        if old is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = old


@contextlib.contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[Any]:
    """The ``ray`` module with a connected session: the current one if Ray is already
    initialised, else a new local instance (``num_cpus=workers``) or a connection to the
    cluster at ``address``, shut down on exit (see :func:`background_shutdown`)."""
    import ray

    global _shutdown
    _wait_for_shutdown()
    if ray.is_initialized():
        yield ray
        return
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address:
        ray.init(address=address, **quiet)
    else:
        with _driver_path():
            # "local": a new instance of our own even when a cluster started with `ray
            # start` runs here or RAY_ADDRESS is set (ray.init() would join it instead,
            # and refuse num_cpus); joining one is what `address` is for.
            ray.init(address="local", num_cpus=workers, include_dashboard=False, **quiet)
    try:
        yield ray
    finally:
        if _background and not address:
            # Not a daemon: the interpreter waits for it at exit, so no Ray process outlives us.
            _shutdown = threading.Thread(target=ray.shutdown, name="ray-shutdown")
            _shutdown.start()
        else:
            ray.shutdown()


def _one_cpu_cell(fn: Callable[..., Any], cell: Sequence[Any]) -> tuple[str, Any, float]:
    """:func:`call_cell` in a worker that owns one CPU: OpenCV's thread pool cut to one
    thread, as Ray does for OpenMP, so that ``workers`` tasks do not oversubscribe the
    cores with OpenCV's own threads (each warp's result is the same on any thread count)."""
    import cv2

    cv2.setNumThreads(1)
    return call_cell(fn, cell)


def run_on_ray(
    fn: Callable[..., Any],
    items: Sequence[tuple[int, Any]],
    workers: int,
    address: str | None,
    max_retries: int,
) -> Iterator[Outcome]:
    """Submit every ``(index, cell)`` as a task; yield each outcome as it finishes."""
    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=list(TRANSIENT))(
            _one_cpu_cell
        )
        fn_ref = ray.put(fn)
        index = {task.remote(fn_ref, cell): i for i, cell in items}
        pending = list(index)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                try:
                    status, value, seconds = ray.get(ref)
                except ray.exceptions.RayError as exc:  # worker died, or TRANSIENT retries spent
                    text = " ".join(str(exc).split())
                    status, value, seconds = "failed", f"{type(exc).__name__}: {text}", math.nan
                yield index[ref], status, value, seconds
