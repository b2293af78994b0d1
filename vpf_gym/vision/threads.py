"""Batches of frames on all cores: contiguous parts run at once on Python threads.

The per-frame loops are compiled with ``nogil=True``, so a compiled call on a batch's
part runs while other threads run theirs. Threads from a plain
:class:`~concurrent.futures.ThreadPoolExecutor` rather than numba's ``prange`` pool:
numba's default pool without TBB is GNU OpenMP, which terminates a forked child that
uses it once the parent has (Gymnasium's ``AsyncVectorEnv`` forks), whereas these
threads are simply not inherited and a new pool is made in the child. Each frame is
computed by the same code on its own inputs and writes only its own output rows, so
the result does not depend on the number of threads. :func:`start` runs one job on a
thread of its own while the caller goes on (the vector env draws images there while
sub-envs reset).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

__all__ = ["check_num_threads", "run_split", "start"]

T = TypeVar("T")
_lock = threading.Lock()
# by process id (a fork gets a new pool): the pool and its number of workers
_pool: dict[int, tuple[ThreadPoolExecutor, int]] = {}
_overlap: dict[int, ThreadPoolExecutor] = {}  # by process id: the thread of start()


def check_num_threads(owner: str, num_threads: object) -> int:
    """``num_threads`` as an int >= 1 (None: one per CPU), else a ValueError naming it."""
    if num_threads is None:
        return max(os.cpu_count() or 1, 1)
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
        raise ValueError(f"{owner}.num_threads must be an int >= 1 or None, got {num_threads!r}")
    return num_threads


def _executor(workers: int) -> ThreadPoolExecutor:
    pid = os.getpid()
    with _lock:
        pool, size = _pool.get(pid, (None, 0))
        if pool is None or size < workers:
            if pool is not None:
                pool.shutdown(wait=False)
            _pool.clear()  # a parent's pool (after a fork) has no threads here
            pool = ThreadPoolExecutor(workers, thread_name_prefix="vpf-vision")
            _pool[pid] = (pool, workers)
        return pool


def start(fn: Callable[..., T], *args: object) -> Future[tuple[T, float]]:
    """Run ``fn(*args)`` on a worker thread of its own (not one of :func:`run_split`'s),
    for work that overlaps the caller's; returns once the worker has begun. ``fn``
    should be compiled code that releases the GIL: waiting here for the start hands
    the GIL over at once (else a caller busy in Python keeps it for up to the switch
    interval, 5 ms). ``result()`` of the future waits for the end and gives (what
    ``fn`` returned, the worker thread's CPU time in it [s], which excludes its waits
    for the GIL), or raises what ``fn`` raised."""
    pid = os.getpid()
    with _lock:
        worker = _overlap.get(pid)
        if worker is None:
            _overlap.clear()  # a parent's thread (after a fork) is not here
            worker = _overlap[pid] = ThreadPoolExecutor(1, thread_name_prefix="vpf-overlap")
    begun = threading.Event()

    def job() -> tuple[T, float]:
        begun.set()
        t0 = time.thread_time()
        value = fn(*args)
        return value, time.thread_time() - t0

    future = worker.submit(job)
    begun.wait()
    return future


def run_split(chunk: Callable[[slice], None], n: int, num_threads: int) -> None:
    """Run ``chunk(part)`` over ``range(n)`` cut into ``num_threads`` contiguous parts.

    One part (``num_threads`` 1, or n <= 1) runs on the calling thread; otherwise the
    parts but the first go to worker threads, the first runs here, and every part has
    finished when this returns (an exception in a part is raised here).
    """
    parts = min(num_threads, n)
    if parts <= 1:
        chunk(slice(0, n))
        return
    bounds = [n * k // parts for k in range(parts + 1)]
    slices = [slice(bounds[k], bounds[k + 1]) for k in range(parts)]
    pool = _executor(parts - 1)
    futures = [pool.submit(chunk, part) for part in slices[1:]]
    try:
        chunk(slices[0])
    finally:
        for f in futures:
            f.result()
