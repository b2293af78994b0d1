"""What every simulated device shares: transport, thread, clocked physics, faults.

A :class:`SimDevice` runs in its own thread behind a real OS transport
(:mod:`vpf_gym.real.testing.transports`: a pseudo-terminal or a TCP socket) and drives a
:class:`~vpf_gym.real.sim_robot.SimDrive` (the simulator's pymunk robot) in real time,
one control tick every :attr:`SimDevice.tick_period`. The protocols are the
subclasses' (:mod:`~vpf_gym.real.testing.ev3_brick`,
:mod:`~vpf_gym.real.testing.bridge_firmware`).

Fault injection (:class:`Faults`, changeable while running): garbage bytes and
corrupted bytes on replies, corrupted host bytes, replies split into pieces or merged
with the next one, extra latency, silence (the device ignores the host) and
:meth:`SimDevice.unplug`. Every injected fault is counted in :attr:`SimDevice.injected`.

The device records when the host went silent and when the motors were then stopped
(:attr:`SimDevice.stop_events`), which is what the safety tests measure, since when the
wheels have been at rest (:attr:`SimDevice.at_rest_since`, a control tick's time, so a
starved device thread does not distort it), and counts the STOPs the host commanded
(:attr:`SimDevice.host_stops`) and its control ticks (:attr:`SimDevice.ticks`).
Tests synchronise on the device, not on sleeps:
:meth:`SimDevice.wait_until` blocks until a condition on the device holds (checked
after every pass of the device loop), :meth:`SimDevice.wait_ticks` until the device
has run a number of control ticks (i.e. simulated that much motion).

Threads are daemons, poll with short timeouts and are joined by :meth:`SimDevice.close`
(also the context-manager exit) within a bounded time.
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from vpf_gym.config import RobotConfig
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.real.testing.transports import Endpoint, PtyEndpoint, SocketEndpoint

logger = logging.getLogger(__name__)

STANDSTILL = 0.05  # [rad/s] wheel speed below which a wheel counts as stopped


@dataclass
class Faults:
    """What the device does wrong; the thread reads these fields on every event."""

    garbage_prob: float = 0.0  # per reply: prepend 1-8 random bytes
    corrupt_prob: float = 0.0  # per reply: replace one byte by a different value
    corrupt_input_prob: float = 0.0  # per received chunk from the host: corrupt one byte
    split: bool = False  # write each reply in 1-3 byte pieces, 1 ms apart
    merge: bool = False  # send the previous reply again, merged with the current one
    delay: float = 0.0  # [s] extra latency before each reply
    mute_until: float = -math.inf  # [s, monotonic] ignore the host and send nothing until then


@dataclass(frozen=True)
class StopEvent:
    """The host went silent at ``silent_since``; the device stopped the motors after."""

    silent_since: float  # [s] monotonic time of the last valid motion command
    commanded_stop: float  # [s] when the lease expired and the refs were zeroed
    standstill: float = math.nan  # [s] when both wheels were below STANDSTILL rad/s

    @property
    def stop_latency(self) -> float:
        """[s] from the host's silence to the zero command."""
        return self.commanded_stop - self.silent_since

    @property
    def standstill_latency(self) -> float:
        """[s] from the host's silence to both wheels (almost) at rest."""
        return self.standstill - self.silent_since


class SimDevice:
    """Common machinery: transport, thread, clocked physics, fault injection."""

    tick_period = 0.01  # [s] the firmware's control tick

    def __init__(
        self,
        drive: SimDrive | None = None,
        robot: RobotConfig | None = None,
        transport: str = "pty",
        faults: Faults | None = None,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if transport not in ("pty", "socket"):
            raise ValueError(f"transport must be 'pty' or 'socket', got {transport!r}")
        self.clock = clock
        self.drive = drive or SimDrive(robot, t0=clock())
        self.faults = faults or Faults()
        self.injected: Counter[str] = Counter()
        self.stop_events: list[StopEvent] = []
        # the host's own STOPs of a moving robot (e.g. the I/O thread's, when the agent
        # stalled): silent_since is the last motion command, commanded_stop the STOP
        self.host_stop_events: list[StopEvent] = []
        self.received_bytes = 0
        self.ignored_bytes = 0  # host bytes dropped while muted (the silence fault)
        self.ticks = 0  # control ticks run so far
        # [s] time of the tick since which both wheels are below STANDSTILL (inf: moving)
        self.at_rest_since = math.inf
        self.host_stops = 0  # stop commands from the host that reached the drive wheels
        self._progress = threading.Condition()  # notified after every pass of the loop
        self._rng = random.Random(seed)
        self._endpoint: Endpoint = PtyEndpoint() if transport == "pty" else SocketEndpoint()
        self._outbox: list[tuple[float, bytes]] = []
        self._last_reply = b""
        self._last_motion = -math.inf
        # the stop event waiting for the wheels to come to rest, and the list it is in
        self._pending_standstill: tuple[list[StopEvent], StopEvent] | None = None
        self._next_tick = clock()
        self._connections = 0  # host connections seen (socket: accepts)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._error: BaseException | None = None
        self._thread.start()

    @property
    def url(self) -> str:
        """What the host passes to ``serial.serial_for_url``."""
        return self._endpoint.url

    @property
    def last_motion(self) -> float:
        """[s] the device time of the last motion command from the host (-inf: none)."""
        return self._last_motion

    # ------------------------------------------------------------ lifecycle
    def unplug(self, replug: bool = False) -> None:
        """Pull the cable: the transport closes; a pty path disappears for good.

        ``replug`` (socket only): the cable goes back in, the host may reconnect.
        """
        self.injected["unplug"] += 1
        self._endpoint.unplug(replug)

    def wait_until(self, predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
        """Block until ``predicate()`` holds, checked after each pass of the device loop.

        Returns False when ``timeout`` [s] passed or the device thread ended first.
        The predicate runs in the caller's thread and should only read device state.
        """
        deadline = time.monotonic() + timeout
        with self._progress:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not self._thread.is_alive():
                    return False
                self._progress.wait(remaining)
            return True

    def wait_ticks(self, n: int, timeout: float = 2.0) -> bool:
        """Block until the device has run ``n`` more control ticks (see :meth:`wait_until`)."""
        target = self.ticks + n
        return self.wait_until(lambda: self.ticks >= target, timeout)

    def close(self, timeout: float = 2.0) -> None:
        """Stop the thread (joined within ``timeout`` [s]) and release the transport."""
        self._stop.set()
        self._thread.join(timeout)
        self._endpoint.close()
        if self._thread.is_alive():
            raise RuntimeError(f"{type(self).__name__} thread did not stop within {timeout} s")
        if self._error is not None:
            raise RuntimeError(f"{type(self).__name__} thread failed") from self._error

    def __enter__(self) -> SimDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ main loop
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                data = self._endpoint.read(self._idle_wait())
                now = self.clock()
                if self._endpoint.connections != self._connections:
                    self._connections = self._endpoint.connections
                    self._on_connect(now)
                ticks = self.ticks
                while now >= self._next_tick:
                    self.drive.advance_to(self._next_tick)
                    self._tick(self._next_tick)
                    self._track_standstill(self._next_tick)
                    self._track_rest(self._next_tick)
                    self._next_tick += self.tick_period
                    self.ticks += 1
                self.drive.advance_to(now)
                if data:
                    if now < self.faults.mute_until:
                        self.ignored_bytes += len(data)
                    else:
                        data = self._maybe_corrupt_input(data)
                        self.received_bytes += len(data)
                        self._on_bytes(data, now)
                self._flush(now)
                if data or self.ticks != ticks:
                    with self._progress:
                        self._progress.notify_all()
        except BaseException as exc:  # keep the failure for close() to report
            logger.exception("%s thread crashed", type(self).__name__)
            self._error = exc
        finally:
            with self._progress:  # waiters see the thread gone and give up at once
                self._progress.notify_all()

    def _idle_wait(self) -> float:
        """[s] how long the loop may wait for host bytes: until the next control tick or
        the next reply chunk falls due (at most one tick, at least 0). Waking only then,
        not every 2 ms, keeps the device thread from competing with the host's threads
        (same process) for the CPU and the interpreter lock on a loaded machine."""
        due = self._next_tick
        if self._outbox:  # a muted device sends nothing before the silence ends
            first = min(at for at, _ in self._outbox)
            due = min(due, max(first, self.faults.mute_until))
        return min(max(due - self.clock(), 0.0), self.tick_period)

    def _maybe_corrupt_input(self, data: bytes) -> bytes:
        if self.faults.corrupt_input_prob and self._rng.random() < self.faults.corrupt_input_prob:
            b = bytearray(data)
            i = self._rng.randrange(len(b))
            b[i] = (b[i] + self._rng.randrange(1, 256)) % 256 or 1
            self.injected["corrupt_input"] += 1
            return bytes(b)
        return data

    def _send(self, reply: bytes, now: float) -> None:
        f, rng = self.faults, self._rng
        if f.corrupt_prob and rng.random() < f.corrupt_prob:
            b = bytearray(reply)
            i = rng.randrange(len(b))
            b[i] = (b[i] + rng.randrange(1, 256)) % 256
            reply = bytes(b)
            self.injected["corrupt"] += 1
        if f.garbage_prob and rng.random() < f.garbage_prob:
            reply = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9))) + reply
            self.injected["garbage"] += 1
        if f.merge and self._last_reply:
            # two frames in one write: a stale duplicate, then the real reply
            self.injected["merge"] += 1
            reply, self._last_reply = self._last_reply + reply, reply
        else:
            self._last_reply = reply
        at = now + max(0.0, f.delay)
        if f.delay > 0:
            self.injected["delay"] += 1
        if f.split:
            self.injected["split"] += 1
            i = 0
            while i < len(reply):
                n = rng.randrange(1, 4)
                self._outbox.append((at, reply[i : i + n]))
                at += 0.001
                i += n
        else:
            self._outbox.append((at, reply))

    def _flush(self, now: float) -> None:
        if not self._outbox:
            return
        if now < self.faults.mute_until:
            return
        due = [chunk for at, chunk in self._outbox if at <= now]
        self._outbox = [(at, chunk) for at, chunk in self._outbox if at > now]
        for chunk in due:
            self._endpoint.write(chunk)

    # ------------------------------------------------------------ safety bookkeeping
    def _motion_command(self, now: float) -> None:
        self._last_motion = now

    def _host_stop(self, when: float) -> None:
        """A STOP from the host arrived while a motion command was in force."""
        if self._last_motion > -math.inf and self.at_rest_since == math.inf:
            event = StopEvent(self._last_motion, when)
            self.host_stop_events.append(event)
            self._pending_standstill = (self.host_stop_events, event)

    def _watchdog_stop(self, when: float) -> None:
        event = StopEvent(self._last_motion, when)
        self.stop_events.append(event)
        self._pending_standstill = (self.stop_events, event)

    def _track_standstill(self, now: float) -> None:
        if self._pending_standstill is None:
            return
        events, ev = self._pending_standstill
        s = self.drive.snapshot()
        if abs(s.w1) < STANDSTILL and abs(s.w2) < STANDSTILL:
            events[events.index(ev)] = StopEvent(ev.silent_since, ev.commanded_stop, now)
            self._pending_standstill = None

    def _track_rest(self, now: float) -> None:
        s = self.drive.snapshot()
        if abs(s.w1) < STANDSTILL and abs(s.w2) < STANDSTILL:
            if self.at_rest_since == math.inf:
                self.at_rest_since = now
        else:
            self.at_rest_since = math.inf

    # ------------------------------------------------------------ device specifics
    def _on_connect(self, now: float) -> None:
        """The host opened the port (socket transport: a new connection)."""

    def _on_bytes(self, data: bytes, now: float) -> None:
        raise NotImplementedError

    def _tick(self, now: float) -> None:
        raise NotImplementedError
