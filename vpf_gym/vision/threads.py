"""Batches of frames on all cores: contiguous parts run at once on Python threads.

The per-frame loops are compiled with ``nogil=True``, so a compiled call on a batch's
part runs while other threads run theirs. The threads are this module's own
persistent workers rather than numba's ``prange`` pool: numba's default pool without
TBB is GNU OpenMP, which terminates a forked child that uses it once the parent has
(Gymnasium's ``AsyncVectorEnv`` forks), whereas these threads are simply not inherited
and new ones are made in the child. Each frame is computed by the same code on its own
inputs and writes only its own output rows, so the result does not depend on the number
of threads. :func:`start` runs one job on a thread of its own while the caller goes on
(the vector env draws images there while it closes the period and resets sub-envs).

A hand-over to a worker is a pair of lock releases: about 30 us a ``run_split`` or a
``start`` on this project's 2-vCPU virtual machine, against 65-75 us through a
``concurrent.futures`` pool (its queue, conditions and futures); a vector step hands
over up to four times.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

__all__ = ["Job", "check_num_threads", "run_split", "start"]

T = TypeVar("T")


def check_num_threads(owner: str, num_threads: object) -> int:
    """``num_threads`` as an int >= 1 (None: one per CPU), else a ValueError naming it."""
    if num_threads is None:
        return max(os.cpu_count() or 1, 1)
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
        raise ValueError(f"{owner}.num_threads must be an int >= 1 or None, got {num_threads!r}")
    return num_threads


class _Worker:
    """A daemon thread that runs one call at a time: :meth:`submit` hands it over,
    :meth:`wait` returns its value or raises its exception. One caller at a time (the
    caller holds the worker's group lock)."""

    def __init__(self, name: str) -> None:
        self._go = threading.Lock()  # released: a call is ready
        self._done = threading.Lock()  # released: the call has ended
        self._go.acquire()
        self._done.acquire()
        self._call: tuple[Callable[..., Any], tuple[Any, ...]] | None = None
        self._outcome: tuple[Any, BaseException | None] = (None, None)
        threading.Thread(target=self._loop, name=name, daemon=True).start()

    def _loop(self) -> None:
        while True:
            self._go.acquire()
            assert self._call is not None
            fn, args = self._call
            self._call = None
            try:
                self._outcome = (fn(*args), None)
            except BaseException as error:  # raised in the caller's thread by wait()
                self._outcome = (None, error)
            self._done.release()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        self._call = (fn, args)
        self._go.release()

    def wait(self) -> Any:
        interrupted = _acquire_fully(self._done)
        value, error = self._outcome
        self._outcome = (None, None)
        if interrupted is not None:  # (raised once the worker is free again)
            raise interrupted
        if error is not None:
            raise error
        return value


def _acquire_fully(lock: threading.Lock) -> BaseException | None:
    """``lock.acquire()`` that a signal cannot cut short: an exception that a signal
    handler raised while waiting (KeyboardInterrupt) is returned once the lock is
    held, for the caller to raise when its worker is no longer running its call (else
    the next call would get this one's outcome)."""
    interrupted: BaseException | None = None
    while True:
        try:
            lock.acquire()
            return interrupted
        except BaseException as error:  # the lock was not taken: wait again
            interrupted = error


class _Group:
    """Workers made on first use and the lock of their use: a forked child starts with
    none and the lock free (the parent's threads are not in it)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.forget()

    def forget(self) -> None:
        self.lock = threading.Lock()  # held by the one caller using the workers
        self._workers: list[_Worker] = []

    def workers(self, count: int) -> list[_Worker]:
        """``count`` workers (call with :attr:`lock` held)."""
        while len(self._workers) < count:
            self._workers.append(_Worker(f"{self.prefix}-{len(self._workers)}"))
        return self._workers[:count]


_split_group = _Group("vpf-vision")
_start_group = _Group("vpf-overlap")


def _forget_workers() -> None:
    _split_group.forget()
    _start_group.forget()


if hasattr(os, "register_at_fork"):  # (POSIX)
    os.register_at_fork(after_in_child=_forget_workers)


class Job(Generic[T]):
    """A call of :func:`start`: :meth:`result` waits for its end."""

    def __init__(
        self,
        worker: _Worker | None,
        lock: threading.Lock | None = None,
        done: tuple[T, float] | None = None,
    ) -> None:
        self._worker, self._lock, self._done = worker, lock, done

    def result(self) -> tuple[T, float]:
        """(what the call returned, its thread's CPU time in it [s]), or what it raised."""
        if self._done is None:
            assert self._worker is not None and self._lock is not None
            try:
                self._done = self._worker.wait()
            finally:  # the worker has ended the call, even on an interrupt
                self._worker = None
                self._lock.release()
        return self._done


def _timed(
    fn: Callable[..., T], args: tuple[Any, ...], begun: threading.Lock | None
) -> tuple[T, float]:
    if begun is not None:
        begun.release()
    t0 = time.thread_time()
    value = fn(*args)
    return value, time.thread_time() - t0


def start(fn: Callable[..., T], *args: object) -> Job[T]:
    """Run ``fn(*args)`` on a worker thread of its own (not one of :func:`run_split`'s),
    for work that overlaps the caller's; returns once the worker has begun. ``fn``
    should be compiled code that releases the GIL: waiting here for the start hands
    the GIL over at once (else a caller busy in Python keeps it for up to the switch
    interval, 5 ms). ``result()`` of the job waits for the end and gives (what ``fn``
    returned, the worker thread's CPU time in it [s], which excludes its waits for the
    GIL), or raises what ``fn`` raised. While another caller's job runs, ``fn`` runs
    here at once (the same result; an error it raises is raised here)."""
    group = _start_group
    lock = group.lock
    if not lock.acquire(blocking=False):
        return Job(None, done=_timed(fn, args, None))
    try:
        (worker,) = group.workers(1)
    except BaseException:
        lock.release()
        raise
    job: Job[T] = Job(worker, lock)
    begun = threading.Lock()
    begun.acquire()
    worker.submit(_timed, fn, args, begun)
    interrupted = _acquire_fully(begun)  # the worker holds the GIL until fn releases it
    if interrupted is not None:
        with contextlib.suppress(BaseException):  # the call runs on: wait for its end
            job.result()
        raise interrupted
    return job


def run_split(chunk: Callable[[slice], None], n: int, num_threads: int) -> None:
    """Run ``chunk(part)`` over ``range(n)`` cut into ``num_threads`` contiguous parts.

    One part (``num_threads`` 1, or n <= 1) runs on the calling thread; otherwise the
    parts but the first go to worker threads, the first runs here, and every part has
    finished when this returns (an exception in a part is raised here). While another
    caller (another thread, or a part itself) uses the workers, every part runs here
    in turn (the same result).
    """
    parts = min(num_threads, n)
    if parts <= 1:
        chunk(slice(0, n))
        return
    bounds = [n * k // parts for k in range(parts + 1)]
    slices = [slice(bounds[k], bounds[k + 1]) for k in range(parts)]
    group = _split_group
    lock = group.lock
    if not lock.acquire(blocking=False):
        for part in slices:
            chunk(part)
        return
    try:
        workers = group.workers(len(slices) - 1)
        for worker, part in zip(workers, slices[1:], strict=True):
            worker.submit(chunk, part)
        error: BaseException | None = None
        try:
            chunk(slices[0])
        except BaseException as raised:
            error = raised
        for worker in workers:  # every part ends before the caller's arrays are reused
            try:
                worker.wait()
            except BaseException as raised:
                error = error or raised
        if error is not None:
            raise error
    finally:
        lock.release()
