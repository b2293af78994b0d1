"""The worker threads of batches: every part once, errors raised to the caller, nested
and concurrent callers served (inline while the workers are busy), forks get new ones."""

from __future__ import annotations

import multiprocessing
import signal
import sys
import threading
import time

import numpy as np
import pytest

from vpf_gym.vision import threads
from vpf_gym.vision.threads import run_split, start


def _covering(n: int) -> tuple[np.ndarray, object]:
    seen = np.zeros(n, np.int64)

    def chunk(part: slice) -> None:
        seen[part] += 1

    return seen, chunk


def test_a_part_that_calls_run_split_runs_its_parts_itself():
    outer = np.zeros(8, np.int64)
    inner_names: list[str] = []

    def chunk(part: slice) -> None:
        seen, inner = _covering(6)
        run_split(lambda p: (inner(p), inner_names.append(threading.current_thread().name)), 6, 2)
        assert seen.tolist() == [1] * 6
        outer[part] += 1

    run_split(chunk, 8, 2)
    assert outer.tolist() == [1] * 8
    # the worker's part found the workers in use: its inner parts ran on its own thread
    assert any(name.startswith("vpf-vision") for name in inner_names)


def test_callers_on_two_threads_each_get_every_part_once():
    results: list[bool] = []
    ready = threading.Barrier(2)

    def caller() -> None:
        ready.wait()
        ok = True
        for _ in range(200):
            seen, chunk = _covering(16)
            run_split(chunk, 16, 2)
            ok &= seen.tolist() == [1] * 16
        results.append(ok)

    threads = [threading.Thread(target=caller) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [True, True]


def test_a_failed_part_leaves_the_workers_usable():
    def fail(part: slice) -> None:
        if part.start > 0:
            raise RuntimeError("part failed")

    for _ in range(3):
        with pytest.raises(RuntimeError, match="part failed"):
            run_split(fail, 10, 2)
    seen, chunk = _covering(10)
    run_split(chunk, 10, 2)
    assert seen.tolist() == [1] * 10


def test_start_gives_the_value_and_raises_the_error_of_its_call():
    job = start(lambda a, b: a + b, 2, 3)
    value, seconds = job.result()
    assert value == 5 and seconds >= 0.0
    assert job.result() == (5, seconds)  # read again: the same

    def fail() -> None:
        raise ValueError("drawing failed")

    with pytest.raises(ValueError, match="drawing failed"):
        start(fail).result()
    assert start(lambda: "again").result()[0] == "again"


def test_a_start_while_another_runs_is_done_at_once():
    release = threading.Event()
    first = start(release.wait, 30.0)  # holds the worker until released
    names: list[str] = []
    second = start(lambda: names.append(threading.current_thread().name) or 7)
    assert second.result()[0] == 7 and names == [threading.current_thread().name]
    release.set()
    assert first.result()[0] is True


def _split_in_child(queue) -> None:  # pragma: no cover (runs in the child)
    names: set[str] = set()
    seen, chunk = _covering(12)

    def named(part: slice) -> None:
        chunk(part)
        names.add(threading.current_thread().name)

    run_split(named, 12, 2)
    worker = any(name.startswith("vpf-vision") for name in names)
    queue.put((seen.tolist(), worker, start(lambda: 1).result()[0]))


def test_a_forked_child_makes_its_own_workers():
    seen, chunk = _covering(4)
    run_split(chunk, 4, 2)  # the parent's workers exist before the fork
    start(lambda: None).result()
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    # forked while another thread of the parent uses the workers: the child's are free
    with threads._split_group.lock:
        child = context.Process(target=_split_in_child, args=(queue,))
        child.start()
    got = queue.get(timeout=120)
    child.join(timeout=120)
    assert child.exitcode == 0 and got == ([1] * 12, True, 1)


class _Interrupt(Exception):
    """What the test's signal handler raises (as SIGINT raises KeyboardInterrupt)."""


def _await_main(main: int, ready) -> None:
    """Poll the main thread's innermost frame until ``ready(frame)``."""
    while not ready(sys._current_frames()[main]):
        time.sleep(0.001)


@pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="needs POSIX signals")
def test_an_interrupt_while_waiting_keeps_the_worker_in_step():
    assert threading.current_thread() is threading.main_thread()
    main = threading.get_ident()

    def raise_interrupt(signum, frame):
        raise _Interrupt

    previous = signal.signal(signal.SIGUSR1, raise_interrupt)
    try:
        release = threading.Event()
        job = start(release.wait, 60.0)

        def interrupter() -> None:
            waiting = lambda f: f.f_code.co_name == "_acquire_fully"  # noqa: E731
            _await_main(main, waiting)
            signal.pthread_kill(main, signal.SIGUSR1)
            # the interrupt was taken and the caller waits on for the call's end
            _await_main(main, lambda f: waiting(f) and f.f_locals["interrupted"] is not None)
            release.set()

        helper = threading.Thread(target=interrupter)
        helper.start()
        with pytest.raises(_Interrupt):
            job.result()
        helper.join()
        assert release.is_set()  # raised only after the call had ended
    finally:
        signal.signal(signal.SIGUSR1, previous)
    # the worker is in step: the next call gets its own outcome
    assert start(lambda: "next").result()[0] == "next"
