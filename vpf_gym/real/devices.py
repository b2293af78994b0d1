"""Simulated devices for tests and dry runs: an EV3 brick and the bridge firmware.

Each device runs in its own thread behind a real OS transport -- a pseudo-terminal pair
(``os.openpty``; the host opens ``device.url``, a ``/dev/pts/N`` path, exactly like
``/dev/rfcomm0``) or a TCP socket (``socket://127.0.0.1:PORT``) -- and drives a
:class:`~vpf_gym.real.sim_robot.SimDrive` (the simulator's pymunk robot) in real time:

* :class:`SimEV3Brick` interprets LEGO direct commands (the subset the EV3 link uses
  plus a few neighbours), including the time limit of ``opOUTPUT_TIME_SPEED``: a motor
  whose run time is over brakes by itself.
* :class:`SimBridgeFirmware` runs :class:`~vpf_gym.real.bridge_protocol.BridgeCore`,
  the same state machine as ``firmware/bridge_core.c``, with its watchdog; the wheel
  PID is the robot's own.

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
import os
import random
import select
import socket
import struct
import threading
import time
import tty
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from vpf_gym.config import RobotConfig
from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.sim_robot import SimDrive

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


# ================================================================ transports
class _Endpoint:
    url: str

    def read(self, timeout: float) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    def unplug(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.unplug()


class _PtyEndpoint(_Endpoint):
    """The device holds the master side; the host opens the slave path."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line discipline before the host configures it
        os.set_blocking(self._master, False)
        self.url = os.ttyname(self._slave)
        self.plugged = True

    def read(self, timeout: float) -> bytes:
        if not self.plugged:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select([self._master], [], [], timeout)
            return os.read(self._master, 4096) if ready else b""
        except (OSError, ValueError):
            return b""

    def write(self, data: bytes) -> None:
        if not self.plugged:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # a host that does not read loses bytes, as on a real UART

    def unplug(self) -> None:
        if self.plugged:
            self.plugged = False
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class _SocketEndpoint(_Endpoint):
    """A TCP server on localhost accepting one host at a time (reconnects allowed)."""

    def __init__(self) -> None:
        self._server: socket.socket | None = socket.create_server(("127.0.0.1", 0))
        self._server.setblocking(False)
        self.url = f"socket://127.0.0.1:{self._server.getsockname()[1]}"
        self._conn: socket.socket | None = None

    def read(self, timeout: float) -> bytes:
        socks = [s for s in (self._conn, self._server) if s is not None]
        if not socks:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):
            return b""
        if self._server is not None and self._server in ready:
            try:
                conn, _ = self._server.accept()
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if self._conn is not None:
                    self._conn.close()
                self._conn = conn
            except OSError:
                pass
        if self._conn is not None and self._conn in ready:
            try:
                data = self._conn.recv(4096)
            except OSError:
                data = b""
            if not data:
                self._conn.close()
                self._conn = None
            return data
        return b""

    def write(self, data: bytes) -> None:
        if self._conn is not None:
            try:
                self._conn.sendall(data)
            except OSError:
                pass

    def unplug(self, refuse: bool = True) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if refuse and self._server is not None:
            self._server.close()
            self._server = None


# ================================================================ device base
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
        self.received_bytes = 0
        self.ignored_bytes = 0  # host bytes dropped while muted (the silence fault)
        self.ticks = 0  # control ticks run so far
        # [s] time of the tick since which both wheels are below STANDSTILL (inf: moving)
        self.at_rest_since = math.inf
        self.host_stops = 0  # stop commands from the host that reached the drive wheels
        self._progress = threading.Condition()  # notified after every pass of the loop
        self._rng = random.Random(seed)
        self._endpoint: _Endpoint = _PtyEndpoint() if transport == "pty" else _SocketEndpoint()
        self._outbox: list[tuple[float, bytes]] = []
        self._last_reply = b""
        self._last_motion = -math.inf
        self._pending_standstill: StopEvent | None = None
        self._next_tick = clock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._error: BaseException | None = None
        self._thread.start()

    @property
    def url(self) -> str:
        """What the host passes to ``serial.serial_for_url``."""
        return self._endpoint.url

    # ------------------------------------------------------------ lifecycle
    def unplug(self) -> None:
        """Pull the cable: the transport closes; a pty path disappears for good."""
        self.injected["unplug"] += 1
        self._endpoint.unplug()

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
                data = self._endpoint.read(0.002)
                now = self.clock()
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

    def _watchdog_stop(self, when: float) -> None:
        event = StopEvent(self._last_motion, when)
        self.stop_events.append(event)
        self._pending_standstill = event

    def _track_standstill(self, now: float) -> None:
        ev = self._pending_standstill
        if ev is None:
            return
        s = self.drive.snapshot()
        if abs(s.w1) < STANDSTILL and abs(s.w2) < STANDSTILL:
            self.stop_events[self.stop_events.index(ev)] = StopEvent(
                ev.silent_since, ev.commanded_stop, now
            )
            self._pending_standstill = None

    def _track_rest(self, now: float) -> None:
        s = self.drive.snapshot()
        if abs(s.w1) < STANDSTILL and abs(s.w2) < STANDSTILL:
            if self.at_rest_since == math.inf:
                self.at_rest_since = now
        else:
            self.at_rest_since = math.inf

    # ------------------------------------------------------------ device specifics
    def _on_bytes(self, data: bytes, now: float) -> None:
        raise NotImplementedError

    def _tick(self, now: float) -> None:
        raise NotImplementedError


# ================================================================ EV3 brick
@dataclass
class _Motor:
    speed_pct: int = 0
    running: bool = False
    until: float = math.inf  # [s] end of a timed command
    count_offset: float = 0.0  # [deg] subtracted by CLR_COUNT


class SimEV3Brick(SimDevice):
    """An EV3 brick with two large motors on ``right_port`` and ``left_port``.

    The regulator reaches ``speed % * deg_per_s_at_full / 100`` [deg/s]; a timed command
    brakes at its end. A command it cannot execute -- unknown opcode, malformed or
    truncated parameter, a variable where a constant belongs -- is answered with
    DIRECT_REPLY_ERROR, as the brick does (operations before the faulty one have run),
    and counted in :attr:`errors`; the device thread never dies on host input.
    """

    def __init__(
        self,
        right_port: str = "B",
        left_port: str = "C",
        polarity: tuple[int, int] = (1, 1),
        deg_per_s_at_full: float = 1050.0,
        **kwargs: object,
    ) -> None:
        self.ports = (right_port.upper(), left_port.upper())
        self.polarity = polarity
        self.deg_per_s_at_full = deg_per_s_at_full
        self.motors = {p: _Motor() for p in "ABCD"}
        self._reader = ev3.MessageReader(min_length=5)
        self.commands = 0
        self.errors = 0
        super().__init__(**kwargs)  # type: ignore[arg-type]

    def _degrees(self, port: str) -> float:
        s = self.drive.snapshot()
        if port not in self.ports:
            return -self.motors[port].count_offset
        i = self.ports.index(port)
        theta = s.tacho1 if i == 0 else s.tacho2
        return self.polarity[i] * math.degrees(theta) - self.motors[port].count_offset

    def _apply(self) -> None:
        refs = []
        for i, port in enumerate(self.ports):
            m = self.motors[port]
            pct = m.speed_pct if m.running else 0
            refs.append(self.polarity[i] * math.radians(pct * self.deg_per_s_at_full / 100.0))
        self.drive.set_refs(refs[0], refs[1])

    def _tick(self, now: float) -> None:
        expired = False
        for port in self.ports:
            m = self.motors[port]
            if m.running and now >= m.until:
                m.running, m.until = False, math.inf
                expired = True
        if expired:
            self._apply()
            if not any(self.motors[p].running for p in self.ports):
                self._watchdog_stop(now)

    def _on_bytes(self, data: bytes, now: float) -> None:
        for message in self._reader.feed(data):
            try:
                cmd = ev3.parse_direct_command(message)
            except ev3.EV3ProtocolError:
                self.errors += 1
                continue
            self.commands += 1
            memory = bytearray(cmd.global_bytes)
            try:
                self._execute(cmd.ops, memory, now)
                ok = True
            except Exception as exc:  # any malformed command: the brick answers an error
                # ValueError (incl. EV3ProtocolError, UnicodeDecodeError of an LCS, a
                # missing NUL), TypeError (a variable where a number belongs),
                # IndexError / struct.error (truncated), KeyError, OverflowError, ...
                logger.debug("%s: command %d rejected: %r", type(self).__name__, cmd.counter, exc)
                self.errors += 1
                ok = False
            if cmd.reply:
                self._send(ev3.direct_reply(cmd.counter, bytes(memory), ok), now)

    # ---------------------------------------------------------------- interpreter
    @staticmethod
    def _param(ops: bytes, i: int) -> tuple[object, int]:
        """Decode one parameter at ``ops[i]``; returns (value, next index).

        Constants come back as int (str for LCS); global-variable references as
        ``("GV", offset)``; local ones as ``("LV", offset)``.
        """
        b = ops[i]
        if not b & 0x80:  # short format
            if not b & 0x40:
                v = b & 0x3F
                return (v - 64 if v & 0x20 else v), i + 1
            return ("GV" if b & 0x20 else "LV", b & 0x1F), i + 1
        if not b & 0x40:  # long constant
            kind = b & 0x07
            if kind == 4:
                end = ops.index(0, i + 1)
                return ops[i + 1 : end].decode("ascii"), end + 1
            fmt = {1: "<b", 2: "<h", 3: "<i"}[kind]
            size = struct.calcsize(fmt)
            return struct.unpack_from(fmt, ops, i + 1)[0], i + 1 + size
        kind = b & 0x07  # long variable reference
        fmt = {1: "<B", 2: "<H", 3: "<I"}[kind]
        size = struct.calcsize(fmt)
        index = struct.unpack_from(fmt, ops, i + 1)[0]
        return ("GV" if b & 0x20 else "LV", index), i + 1 + size

    def _params(self, ops: bytes, i: int, n: int) -> tuple[list[object], int]:
        out = []
        for _ in range(n):
            v, i = self._param(ops, i)
            out.append(v)
        return out, i

    @staticmethod
    def _ports_of(mask: object) -> list[str]:
        if not isinstance(mask, int):
            raise ev3.EV3ProtocolError("port bit field must be a constant")
        return [p for p, bit in ev3.PORT_BITS.items() if mask & bit]

    @staticmethod
    def _store(memory: bytearray, ref: object, fmt: str, value: float) -> None:
        if not (isinstance(ref, tuple) and ref[0] == "GV"):
            raise ev3.EV3ProtocolError("result must go to a global variable")
        struct.pack_into(fmt, memory, ref[1], value)

    def _execute(self, ops: bytes, memory: bytearray, now: float) -> None:
        i = 0
        while i < len(ops):
            op = ops[i]
            i += 1
            if op == ev3.OP_NOP:
                continue
            if op == ev3.OP_OUTPUT_TIME_SPEED:
                (_, nos, speed, t1, t2, t3, _brake), i = self._params(ops, i, 7)
                for p in self._ports_of(nos):
                    m = self.motors[p]
                    m.speed_pct = max(-100, min(100, int(speed)))  # type: ignore[call-overload]
                    m.running = m.speed_pct != 0
                    m.until = now + (int(t1) + int(t2) + int(t3)) / 1000.0  # type: ignore[call-overload]
                if any(p in self.ports for p in self._ports_of(nos)):
                    self._motion_command(now)
                self._apply()
            elif op == ev3.OP_OUTPUT_SPEED:
                (_, nos, speed), i = self._params(ops, i, 3)
                for p in self._ports_of(nos):
                    self.motors[p].speed_pct = max(-100, min(100, int(speed)))  # type: ignore[call-overload]
                self._apply()
            elif op == ev3.OP_OUTPUT_START:
                (_, nos), i = self._params(ops, i, 2)
                for p in self._ports_of(nos):
                    m = self.motors[p]
                    m.running = True
                    if m.until <= now:
                        m.until = math.inf
                self._motion_command(now)
                self._apply()
            elif op == ev3.OP_OUTPUT_STOP:
                (_, nos, _brake), i = self._params(ops, i, 3)
                for p in self._ports_of(nos):
                    self.motors[p].running, self.motors[p].until = False, math.inf
                if any(p in self.ports for p in self._ports_of(nos)):
                    self.host_stops += 1
                self._apply()
            elif op in (ev3.OP_OUTPUT_CLR_COUNT, ev3.OP_OUTPUT_RESET):
                (_, nos), i = self._params(ops, i, 2)
                for p in self._ports_of(nos):
                    self.motors[p].count_offset += self._degrees(p)
            elif op == ev3.OP_OUTPUT_GET_COUNT:
                (_, no, ref), i = self._params(ops, i, 3)
                port = "ABCD"[int(no)]  # type: ignore[call-overload]
                self._store(memory, ref, "<i", round(self._degrees(port)))
            elif op == ev3.OP_INPUT_DEVICE:
                sub, i = self._param(ops, i)
                if sub != ev3.INPUT_DEVICE_READY_SI:
                    raise ev3.EV3ProtocolError(f"opINPUT_DEVICE sub-code {sub} not simulated")
                (_, no, _type, _mode, values), i = self._params(ops, i, 5)
                refs, i = self._params(ops, i, int(values))  # type: ignore[call-overload]
                self._store(memory, refs[0], "<f", self._sensor(int(no)))  # type: ignore[call-overload]
            elif op == ev3.OP_INPUT_READSI:
                (_, no, _type, _mode, ref), i = self._params(ops, i, 5)
                self._store(memory, ref, "<f", self._sensor(int(no)))  # type: ignore[call-overload]
            else:
                raise ev3.EV3ProtocolError(f"opcode 0x{op:02X} not simulated")

    def _sensor(self, no: int) -> float:
        if 16 <= no <= 19:
            return float(round(self._degrees("ABCD"[no - 16])))
        return 0.0  # nothing plugged into the sensor ports


# ================================================================ bridge firmware
class SimBridgeFirmware(SimDevice):
    """The bridge firmware: :class:`BridgeCore` and its watchdog over the robot's wheel PID."""

    def __init__(
        self,
        control_rate: int = 100,
        counts_per_rev: int = 360,
        limit_mrad: int = 15000,
        **kwargs: object,
    ) -> None:
        self.core = bp.BridgeCore(control_rate, counts_per_rev, limit_mrad)
        self.counts_per_rev = counts_per_rev
        self.tick_period = 1.0 / control_rate
        clock = kwargs.get("clock", time.monotonic)
        self._t0: float = clock()  # type: ignore[operator]
        self._accepted = 0
        self._stops = 0
        super().__init__(**kwargs)  # type: ignore[arg-type]

    def _ms(self, now: float) -> int:
        return int((now - self._t0) * 1000.0) & 0xFFFFFFFF

    def _measure(self) -> bp.Measurement:
        s = self.drive.snapshot()
        k = self.counts_per_rev / (2.0 * math.pi)
        return bp.Measurement(
            round(s.tacho1 * k),
            round(s.tacho2 * k),
            max(-32767, min(32767, round(s.w1 * 1000))),
            max(-32767, min(32767, round(s.w2 * 1000))),
        )

    def _apply(self) -> None:
        self.drive.set_refs(self.core.ref1_mrad / 1000.0, self.core.ref2_mrad / 1000.0)

    def _tick(self, now: float) -> None:
        if self.core.tick(self._ms(now)):
            self._apply()
            self._watchdog_stop(now)

    def _on_bytes(self, data: bytes, now: float) -> None:
        for reply in self.core.feed(data, self._ms(now), self._measure()):
            self._send(reply, now)
        if self.core.set_refs_accepted != self._accepted:
            self._accepted = self.core.set_refs_accepted
            if self.core.lease_active:
                self._motion_command(now)
        self._apply()
        if self.core.stops_accepted != self._stops:
            self.host_stops += self.core.stops_accepted - self._stops
            self._stops = self.core.stops_accepted
