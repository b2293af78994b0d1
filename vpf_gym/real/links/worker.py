"""The link's I/O in a thread of its own, apart from the agent's computing (as SenseAct
does): a slow solve or vision frame cannot delay a STOP or the refresh of a lease.

:class:`LinkWorker` owns every exchange with the device. The control loop hands it the
newest wheel references (:meth:`LinkWorker.command`, never blocking on I/O), asks for a
measurement taken *now* at the end of a step (:meth:`LinkWorker.fresh_state`,
ros_control's read) and for stops (:meth:`LinkWorker.stop`). Meanwhile the thread

* sends each new command at once, and repeats it every ``refresh`` [s] so that the
  device's own lease never runs out while the agent keeps up;
* treats a command as valid for ``command_lease`` [s] only: an agent that stalls longer
  (a hung solver, a frozen camera callback) gets an explicit STOP from the thread at
  that instant, counted in :attr:`LinkWorker.command_expiries`; the next command
  resumes the motion;
* sends every STOP after any command already on the wire, so a STOP is never overtaken.

If the thread is gone or hung, :meth:`LinkWorker.stop` falls back to the link's own
``stop()`` after ``stop_wait`` [s]; the device-side lease remains the last line.
"""

from __future__ import annotations

import logging
import math
import threading
import time

from vpf_gym.real.links.base import Link, WheelState

logger = logging.getLogger(__name__)


class LinkWorker:
    """Run ``link``'s exchanges in a daemon thread; see the module docstring.

    ``refresh`` [s] defaults to a third of the link's ``lease``, ``command_lease`` [s]
    to the link's ``lease``. Counters: ``exchanges`` (requests the thread made),
    ``command_expiries`` (commands not renewed within ``command_lease``, stopped),
    ``max_refresh_gap`` [s] (the longest time between two exchanges while a command was
    valid: what a stalled agent would otherwise have cost the lease), ``stale_reads``
    (:meth:`fresh_state` calls that got no fresh measurement: timed out, or the
    exchange failed).
    """

    def __init__(
        self,
        link: Link,
        refresh: float | None = None,
        command_lease: float | None = None,
        stop_wait: float | None = None,
    ) -> None:
        lease = float(getattr(link, "lease", 0.25))
        reply = float(getattr(link, "reply_timeout", 0.05))
        self.link = link
        self.refresh = lease / 3.0 if refresh is None else float(refresh)
        self.command_lease = lease if command_lease is None else float(command_lease)
        for name, value in (("refresh", self.refresh), ("command_lease", self.command_lease)):
            if not 0.0 < value <= 10.0:
                raise ValueError(f"{name} must be in (0, 10] s, got {value}")
        self.reply_timeout = reply  # [s] the link's bound on one exchange
        self.stop_wait = 3.0 * reply + 0.1 if stop_wait is None else float(stop_wait)
        self.exchanges = 0
        self.command_expiries = 0
        self.max_refresh_gap = 0.0
        self.stale_reads = 0
        self._cond = threading.Condition(threading.RLock())  # RLock: signal handlers stop too
        self._command: tuple[float, float] | None = None
        self._command_t = -math.inf  # [s] when the agent gave the current command
        self._generation = 0  # bumped by every command and stop
        self._sent_generation = -1  # the generation of the last command on the wire
        self._last_exchange = -math.inf  # [s] start of the last command exchange
        self._stop_requests = self._stops_done = 0
        self._stop_acked = False
        self._read_requests = self._reads_done = 0
        self._state: WheelState | None = None
        self._answer: WheelState | None = None  # the state that answered the last reads
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="link-io", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ control loop side
    def command(self, w1: float, w2: float) -> None:
        """The newest wheel references [rad/s] (1 = right); sent by the thread at once."""
        w1, w2 = float(w1), float(w2)
        if not (math.isfinite(w1) and math.isfinite(w2)):
            raise ValueError(f"wheel speeds must be finite, got w1={w1}, w2={w2}")
        with self._cond:
            self._command = (w1, w2)
            self._command_t = time.monotonic()
            self._generation += 1
            self._cond.notify_all()

    @property
    def fresh_timeout(self) -> float:
        """[s] the default wait of :meth:`fresh_state`: an exchange in flight, then ours."""
        return 2.0 * self.reply_timeout + 0.05

    def fresh_state(self, timeout: float | None = None) -> WheelState | None:
        """A measurement from an exchange that started after this call (None if none came
        within ``timeout`` [s], default :attr:`fresh_timeout`)."""
        wait = self.fresh_timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        with self._cond:
            self._read_requests += 1
            mine = self._read_requests
            self._cond.notify_all()
            while self._reads_done < mine:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not self._thread.is_alive():
                    self.stale_reads += 1
                    return None
                self._cond.wait(remaining)
            if self._answer is None:
                self.stale_reads += 1
            return self._answer

    def latest_state(self) -> WheelState | None:
        """The newest measurement the thread received (may be old: compare ``t``)."""
        with self._cond:
            return self._state

    def request_stop(self) -> None:
        """Drop the command and have the thread STOP at once (after anything already on
        the wire), without waiting for the device: what the end of an episode inside a
        control step does, so that the step is not held up by the acknowledgement.
        :meth:`stop` (reset, close) waits for it. Never raises; a thread that is gone
        leaves the STOP to the link's own ``stop()``, called from here."""
        try:
            with self._cond:
                self._command = None
                self._generation += 1
                self._stop_requests += 1
                self._cond.notify_all()
            if not self._thread.is_alive():
                self.link.stop()
        except Exception:  # stop must never raise
            logger.exception("link worker: stop request failed")

    def stop(self) -> bool:
        """Drop the command and STOP (after anything already on the wire); whether the
        device acknowledged it. Never raises; bounded by ``stop_wait`` [s], after which
        the link's own ``stop()`` is called from here."""
        try:
            deadline = time.monotonic() + self.stop_wait
            with self._cond:
                self._command = None
                self._generation += 1
                self._stop_requests += 1
                mine = self._stop_requests
                self._cond.notify_all()
                while self._stops_done < mine and self._thread.is_alive():
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._cond.wait(remaining)
                if self._stops_done >= mine:
                    return self._stop_acked
            logger.warning("link I/O thread did not stop the motors in time; stopping directly")
            return self.link.stop()
        except Exception:  # stop must never raise (signal / atexit paths)
            logger.exception("link worker: stop failed")
            return False

    def close(self, timeout: float = 2.0) -> None:
        """End the thread (joined within ``timeout`` [s]); the link stays open."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if self._thread.is_alive():
            logger.warning("link I/O thread did not end within %.1f s", timeout)

    # ------------------------------------------------------------ the thread
    def _next_action(self) -> tuple[str, tuple[float, float] | None, int, int]:
        """Wait (lock held) for something to do: (action, refs, generation, reads)."""
        while not self._closing:
            now = time.monotonic()
            if self._stops_done < self._stop_requests:  # a STOP answers no read (EV3: no tachos)
                return "stop", None, self._stop_requests, self._reads_done
            if self._command is not None:
                expiry = self._command_t + self.command_lease
                if now >= expiry:
                    self.command_expiries += 1
                    logger.warning(
                        "link: no new command for %.2f s (agent stalled?); motors stopped",
                        now - self._command_t,
                    )
                    self._command = None
                    self._stop_requests += 1
                    return "stop", None, self._stop_requests, self._reads_done
                due = self._last_exchange + self.refresh
                if (
                    self._sent_generation != self._generation
                    or self._reads_done < self._read_requests
                    or now >= due
                ):
                    return "refs", self._command, self._generation, self._read_requests
                self._cond.wait(min(due, expiry) - now)
                continue
            if self._reads_done < self._read_requests:
                return "read", None, self._generation, self._read_requests
            self._cond.wait()
        return "close", None, 0, 0

    def _run(self) -> None:
        while True:
            with self._cond:
                action, refs, token, reads = self._next_action()
            if action == "close":
                return
            state: WheelState | None = None
            acked = False
            started = time.monotonic()
            try:
                if action == "stop":
                    acked = self.link.stop()
                    state = self.link.latest_state()
                elif action == "refs":
                    assert refs is not None
                    if math.isfinite(self._last_exchange):
                        gap = started - self._last_exchange
                        self.max_refresh_gap = max(self.max_refresh_gap, gap)
                    # Under the link's own lock: a stop() that bumped the generation
                    # meanwhile (and may send its STOP directly, if this thread was
                    # starved) must not be followed by this stale command.
                    with self.link.exclusive():
                        with self._cond:
                            current = self._generation == token
                        state = self.link.send_wheel_refs(*refs) if current else None
                else:
                    state = self.link.read_state()
            except Exception:  # the link counts its faults; the thread must live on
                logger.exception("link I/O thread: %s failed", action)
            with self._cond:
                self.exchanges += 1
                if state is not None:
                    self._state = state
                if action == "stop":
                    self._stops_done = max(self._stops_done, token)
                    self._stop_acked = acked
                    self._last_exchange = -math.inf
                elif action == "refs":
                    self._sent_generation = token
                    self._last_exchange = started
                if reads > self._reads_done:  # this exchange started after those requests
                    self._reads_done = reads
                    self._answer = state  # None: that exchange failed
                self._cond.notify_all()
