"""The link's I/O thread (vpf_gym.real.links.worker): a STOP is never overtaken by a
stale command, even when the thread is starved and stop() sends its STOP directly."""

from __future__ import annotations

import threading

from vpf_gym.real.links.base import Link, WheelState
from vpf_gym.real.links.worker import LinkWorker


class SpyLock:
    """A re-entrant lock that tells when another thread waits for it."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self.owner: int | None = None
        self.depth = 0
        self.contended = threading.Event()

    def __enter__(self) -> SpyLock:
        me = threading.get_ident()
        if self.owner not in (None, me):
            self.contended.set()
        self._lock.acquire()
        self.owner, self.depth = me, self.depth + 1
        return self

    def __exit__(self, *exc: object) -> None:
        self.depth -= 1
        if self.depth == 0:
            self.owner = None
        self._lock.release()


class Recorder(Link):
    """A link that records what went out, in order."""

    lease = 0.3  # [s]
    reply_timeout = 0.02  # [s]

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[str] = []
        self.spy = SpyLock()

    def exclusive(self) -> SpyLock:  # type: ignore[override]
        return self.spy

    @property
    def connected(self) -> bool:
        return True

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        with self.exclusive():
            self.sent.append(f"refs {w1:g} {w2:g}")
            return WheelState(0.0, 0.0, 0.0, w1, w2, 0.0)

    def stop(self) -> bool:
        with self.exclusive():
            self.sent.append("stop")
            return True


def test_a_starved_io_thread_does_not_send_its_stale_command_after_a_stop() -> None:
    link = Recorder()
    worker = LinkWorker(link, stop_wait=0.05)
    try:
        worker.command(1.0, 1.0)
        assert worker.fresh_state(1.0) is not None  # the thread runs: "refs 1 1" sent
        with link.exclusive():  # the thread cannot get at the link now (a starved thread)
            worker.command(2.0, 2.0)
            assert link.spy.contended.wait(2.0)  # the thread took (2, 2) and waits for the link
            # stop() waits 0.05 s for the thread, then sends its STOP itself (re-entrant)
            assert worker.stop()
            assert link.sent[-1] == "stop"
        # the thread now has the lock: its command was replaced by the stop meanwhile
        worker.stop()  # returns once the thread has done its own STOP: all is sent
        assert "refs 2 2" not in link.sent[link.sent.index("stop") :], link.sent
    finally:
        worker.close()


class SlowStop(Recorder):
    """A device that acknowledges a STOP only when the test lets it."""

    def __init__(self) -> None:
        super().__init__()
        self.stopping = threading.Event()  # the thread is sending a STOP
        self.answer = threading.Event()  # the device answers it

    def stop(self) -> bool:
        self.stopping.set()
        self.answer.wait(5.0)
        return super().stop()


def test_request_stop_sends_the_stop_without_waiting_for_its_acknowledgement() -> None:
    # the end of an episode inside a step: the STOP goes out at once, the step goes on
    link = SlowStop()
    worker = LinkWorker(link)
    try:
        worker.command(1.0, 1.0)
        assert worker.fresh_state(1.0) is not None
        worker.request_stop()  # returns although the device has not answered
        assert link.stopping.wait(2.0)  # the I/O thread is sending the STOP
        assert "stop" not in link.sent  # not acknowledged yet
        link.answer.set()
        assert worker.stop()  # the confirmed STOP of reset() and close()
        assert link.sent[-1] == "stop" and worker.command_expiries == 0
    finally:
        link.answer.set()
        worker.close()
