"""Links to the robot's wheels: one interface, three backends.

* :class:`EV3DirectLink` -- the EV3 brick's stock firmware over LEGO direct commands
  (:mod:`vpf_gym.real.ev3_protocol`) via Bluetooth SPP, e.g. ``"ev3:/dev/rfcomm0"``
  (the EV3's USB port is a HID device, not a serial port).
* :class:`BridgeLink` -- a microcontroller running the wheel PID loop and the bridge
  protocol (:mod:`vpf_gym.real.bridge_protocol`), e.g. ``"bridge:/dev/ttyACM0"``.
* :class:`SimLink` -- the same interface over the simulator's pymunk robot in-process,
  ``"sim"``.

The serial backends accept any pyserial URL through ``serial.serial_for_url``: a tty
(``/dev/ttyUSB0``, ``/dev/rfcomm0``), a Windows ``COM3``, ``socket://host:port``,
``loop://``. Use :func:`open_link` to build one from a spec string.

Wheel 1 is the right wheel, wheel 2 the left one (eq 42 of the paper). Speeds [rad/s],
positive forward.

Safety model: every motion command is a lease. The EV3 gets ``opOUTPUT_TIME_SPEED``
with a run time of ``lease`` [s]; the bridge gets ``SET_REFS`` with ``ttl = lease``.
If the host stops talking -- crash, hang, unplugged cable -- the motors stop on their
own after ``lease``. ``stop()``, ``close()`` and the context-manager exit additionally
send an explicit stop (best effort, never raising):

* :meth:`Link.stop` sends one STOP and waits up to ``reply_timeout`` for the device's
  acknowledgement (the EV3 direct-command reply, the bridge's ``STATE`` with
  ``FLAG_STOPPED``); it returns whether the acknowledgement came. It is called from
  control steps, signal handlers and ``atexit``, so it never retries.
* :meth:`Link.close` (and the context-manager exit) must leave the wheels stopped, so
  it repeats the STOP until the device acknowledges it: at most ``stop_attempts``
  STOPs within ``stop_timeout`` [s], a late reply to an earlier attempt counting too.
  A STOP never acknowledged is logged as a warning and counted in
  :attr:`LinkStats.stops_unconfirmed`; the motors then still stop, by the device-side
  lease (the EV3's ``opOUTPUT_TIME_SPEED`` run time, the bridge firmware's watchdog)
  at most ``lease`` after the last motion command -- which is also what stops them
  when the serial link itself is lost.

Errors: transient I/O faults never raise from :meth:`Link.send_wheel_refs`; they are
counted in :attr:`Link.stats` and the call returns ``None`` (no fresh state). The port
is reopened automatically (at most every ``reconnect_interval`` [s]). Only
construction raises :class:`LinkError` (bad spec, port cannot be opened), and
:class:`ValueError` for a non-finite wheel speed.
"""

from __future__ import annotations

import abc
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vpf_gym.config import RobotConfig
from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.sim_robot import SimDrive

logger = logging.getLogger(__name__)


class LinkError(RuntimeError):
    """A link that cannot be built or opened (bad spec, missing port, wrong device)."""


@dataclass(frozen=True)
class WheelState:
    """One measurement of the wheels, as received by the host."""

    t: float  # [s] host monotonic time when the reply arrived
    tacho1: float  # [rad] right wheel angle since the link opened
    tacho2: float  # [rad] left wheel angle
    speed1: float  # [rad/s] measured right wheel speed
    speed2: float  # [rad/s] measured left wheel speed
    rtt: float  # [s] request -> reply round-trip time
    flags: int = 0  # backend flags (bridge: bridge_protocol.FLAG_*)


@dataclass
class LinkStats:
    """Counters of a link's life; all monotonically increasing."""

    requests: int = 0  # motion/stop commands written
    replies: int = 0  # matching replies received
    timeouts: int = 0  # requests whose reply did not arrive within reply_timeout
    stale_replies: int = 0  # replies to an earlier request (arrived late), dropped
    crc_errors: int = 0  # frames with a bad CRC (bridge) dropped by the host
    framing_errors: int = 0  # undecodable frames / bytes discarded while resyncing
    device_crc_errors: int = 0  # CRC errors the device reports (bridge STATE)
    io_errors: int = 0  # OS-level read/write failures (cable pulled, port gone)
    reconnects: int = 0  # successful reopenings of the port
    watchdog_trips: int = 0  # device-reported lease expiries (bridge)
    stop_acks: int = 0  # STOPs the device acknowledged
    stop_retries: int = 0  # STOPs repeated by close() because no acknowledgement came
    stops_unconfirmed: int = 0  # close()s whose STOP was never acknowledged (lease stops)
    last_rtt: float = math.nan  # [s]

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


class Link(abc.ABC):
    """Send wheel speed references, read the wheels back, stop safely."""

    def __init__(self) -> None:
        self.stats = LinkStats()
        self._latest: WheelState | None = None
        self._closed = False

    @abc.abstractmethod
    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        """Command wheel speeds [rad/s] (1 = right, 2 = left) for one lease.

        Returns the state that came back with the reply, or ``None`` when no valid reply
        arrived in time (the fault is counted in :attr:`stats`).
        """

    def latest_state(self) -> WheelState | None:
        """The newest state received so far (may be old: compare ``state.t``)."""
        return self._latest

    @abc.abstractmethod
    def stop(self) -> bool:
        """Stop both wheels now: one STOP, waiting (bounded) for its acknowledgement.

        Best effort: never raises. Returns whether the device acknowledged the STOP.
        """

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """Whether the transport is currently open."""

    def close(self) -> None:
        """Stop the wheels (confirmed, see :meth:`_final_stop`), release the transport.

        Idempotent; never raises for a device that does not answer.
        """
        if self._closed:
            return
        try:
            self._final_stop()
        finally:
            self._closed = True
            self._release()

    def _final_stop(self) -> bool:
        """The STOP of :meth:`close`; backends with a transport retry until acknowledged."""
        return self.stop()

    def _release(self) -> None:  # noqa: B027 - optional hook, not abstract on purpose
        """Backend-specific cleanup after the final stop."""

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _check_speeds(w1: float, w2: float) -> tuple[float, float]:
        w1, w2 = float(w1), float(w2)
        if not (math.isfinite(w1) and math.isfinite(w2)):
            raise ValueError(f"wheel speeds must be finite, got w1={w1}, w2={w2}")
        return w1, w2


# ================================================================ serial plumbing
class _SerialLink(Link):
    """A pyserial port that survives being unplugged: reopen on demand, count faults.

    ``stop_timeout`` [s] and ``stop_attempts`` bound the confirmed STOP of
    :meth:`close` (see the module docstring).
    """

    def __init__(
        self,
        url: str,
        baudrate: int,
        reply_timeout: float,
        lease: float,
        reconnect_interval: float,
        open_timeout: float | None = None,
        stop_timeout: float = 1.0,
        stop_attempts: int = 3,
    ) -> None:
        super().__init__()
        if not url:
            raise LinkError("empty port URL; give e.g. /dev/rfcomm0, COM3 or socket://host:port")
        if not 0.0 < reply_timeout <= 5.0:
            raise ValueError(f"reply_timeout must be in (0, 5] s, got {reply_timeout}")
        if not 0.02 <= lease <= 10.0:
            raise ValueError(f"lease must be in [0.02, 10] s, got {lease}")
        if not 0.0 < stop_timeout <= 10.0:
            raise ValueError(f"stop_timeout must be in (0, 10] s, got {stop_timeout}")
        if isinstance(stop_attempts, bool) or not isinstance(stop_attempts, int):
            raise ValueError(f"stop_attempts must be an int in [1, 10], got {stop_attempts!r}")
        if not 1 <= stop_attempts <= 10:
            raise ValueError(f"stop_attempts must be an int in [1, 10], got {stop_attempts!r}")
        self.url = url
        self.baudrate = baudrate
        self.reply_timeout = reply_timeout
        self.lease = lease
        self.reconnect_interval = reconnect_interval
        self.stop_timeout = stop_timeout
        self.stop_attempts = stop_attempts
        self._port: Any = None
        self._last_open_attempt = -math.inf
        self._closers: list[threading.Thread] = []  # background closes of dropped ports
        self._lock = threading.RLock()  # stop() may come from a signal handler or atexit
        if not self._open():
            raise LinkError(f"cannot open {url!r}: {self._open_error}")
        try:
            self._on_open()
        except BaseException:
            self._release()
            raise

    # ------------------------------------------------------------ port handling
    def _open(self) -> bool:
        try:
            import serial  # pyserial is an optional dependency (the "real" extra)
        except ModuleNotFoundError as exc:
            raise ModuleNotFoundError(
                f'the serial links need pyserial: pip install "vpf_gym[real]" (or '
                f'pip install ".[real]" in a checkout); link="sim" needs neither ({exc})',
                name=exc.name,
            ) from exc

        self._last_open_attempt = time.monotonic()
        try:
            port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0.0, write_timeout=self.reply_timeout
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._open_error = str(exc)
            return False
        self._port = port
        return True

    def _drop_port(self, exc: BaseException) -> None:
        logger.warning("link %s: I/O error (%s); will reopen", self.url, exc)
        self.stats.io_errors += 1
        port, self._port = self._port, None
        if port is not None:
            # Closing can block (pyserial's socket:// close sleeps 0.3 s "for quick
            # reconnects"); a control step must not, so close in the background
            # (the thread is joined by close()).
            closer = threading.Thread(
                target=_close_quietly, args=(port,), name=f"close-{self.url}", daemon=True
            )
            closer.start()
            self._closers = [t for t in self._closers if t.is_alive()] + [closer]

    def _ensure_open(self) -> bool:
        if self._port is not None:
            return True
        if self._closed:
            return False
        if time.monotonic() - self._last_open_attempt < self.reconnect_interval:
            return False
        if self._open():
            self.stats.reconnects += 1
            logger.info("link %s: reopened", self.url)
            try:
                self._on_open()
            except Exception as exc:  # a flaky device during resync
                self._drop_port(exc)
                return False
            return True
        return False

    def _on_open(self) -> None:
        """Hook run after each (re)open, e.g. to flush and handshake."""

    @property
    def connected(self) -> bool:
        return self._port is not None

    def _write(self, data: bytes) -> bool:
        import serial

        if not self._ensure_open():
            return False
        try:
            self._port.write(data)
            return True
        except (serial.SerialException, OSError) as exc:
            self._drop_port(exc)
            return False

    def _read_until(self, handle: Callable[[bytes], bool], timeout: float) -> bool:
        """Feed received bytes to ``handle`` until it returns True or ``timeout`` [s]."""
        import serial

        deadline = time.monotonic() + timeout
        while True:
            if self._port is None:
                return False
            try:
                waiting = self._port.in_waiting
                data = self._port.read(max(1, waiting)) if waiting else b""
            except (serial.SerialException, OSError) as exc:
                self._drop_port(exc)
                return False
            if data and handle(data):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            if not data:
                time.sleep(min(0.002, remaining))  # poll: pyserial URLs lack a common select

    # ------------------------------------------------------------ stopping
    @abc.abstractmethod
    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        """Send one STOP and wait up to ``timeout`` [s] for its acknowledgement.

        A reply to one of the ``earlier`` STOPs (their counters / sequence numbers)
        counts as an acknowledgement too. Returns (this STOP's counter, acknowledged).
        Called with the lock held.
        """

    def stop(self) -> bool:
        """One STOP, waiting up to ``reply_timeout`` for the device's acknowledgement.

        Never retries (control steps, signal handlers and ``atexit`` call this) and
        never raises; returns whether the device acknowledged it.
        """
        try:
            with self._lock:
                _, acked = self._send_stop(self.reply_timeout, ())
                if acked:
                    self.stats.stop_acks += 1
                return acked
        except Exception:  # stop must never raise (signal/atexit paths)
            logger.exception("link %s: stop failed", self.url)
            return False

    def _final_stop(self) -> bool:
        """The STOP of :meth:`close`: repeated until the device acknowledges it.

        At most ``stop_attempts`` STOPs within ``stop_timeout`` [s], each waiting for its
        share of the remaining time; a late reply to an earlier attempt counts. If none
        is acknowledged (device silent, cable gone) this logs a warning and counts
        ``stats.stops_unconfirmed``: the motors then stop by the device-side lease
        (EV3 run time / bridge watchdog) at most ``lease`` [s] after the last motion
        command, the same mechanism that covers a lost serial link.
        """
        deadline = time.monotonic() + self.stop_timeout
        sent: list[int] = []
        try:
            with self._lock:
                for attempt in range(self.stop_attempts):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    if attempt:
                        self.stats.stop_retries += 1
                    share = remaining / (self.stop_attempts - attempt)
                    token, acked = self._send_stop(share, tuple(sent))
                    if acked:
                        self.stats.stop_acks += 1
                        return True
                    sent.append(token)
        except Exception:  # close must not raise for a broken device
            logger.exception("link %s: stop on close failed", self.url)
        self.stats.stops_unconfirmed += 1
        logger.warning(
            "link %s: STOP on close not acknowledged (%d sent within %.2f s); the device's "
            "lease stops the motors at most %.2f s after the last command",
            self.url,
            len(sent),
            self.stop_timeout,
            self.lease,
        )
        return False

    def _release(self) -> None:
        with self._lock:
            if self._port is not None:
                try:
                    self._port.close()
                except Exception:
                    pass
                self._port = None
            closers, self._closers = self._closers, []
        for closer in closers:  # a dropped port's background close (bounded: ~0.3 s)
            closer.join(1.0)
            if closer.is_alive():
                logger.warning("link %s: closing a dropped port did not finish", self.url)


def _close_quietly(port: Any) -> None:
    try:
        port.close()
    except Exception:  # a dead port may fail to close in any way
        logger.debug("closing a dead port failed", exc_info=True)


# ================================================================ EV3 direct commands
TIMESTAMP_JITTER = 0.25  # [s] host-side timing slack of the tacho-jump check


class EV3DirectLink(_SerialLink):
    """The EV3 brick's stock firmware: LEGO direct commands over Bluetooth SPP (RFCOMM).

    The EV3's USB port is a HID device, not a serial port, so pyserial cannot reach it
    over USB: pair the brick and use its RFCOMM port (``/dev/rfcomm0``, ``COM5``), or
    any pyserial URL that carries that stream (e.g. ``socket://`` to a relay).

    Each :meth:`send_wheel_refs` is one direct command with reply that holds two
    ``opOUTPUT_TIME_SPEED`` (run time = ``lease``, then brake) and two
    ``opOUTPUT_GET_COUNT`` (tacho [deg] into global memory bytes 0-3 and 4-7); the reply
    is matched by its message counter. Wheel speeds are measured as tacho differences
    between consecutive replies.

    The EV3 protocol has no checksum, so a reply whose tachos jumped further since the
    last accepted reply (the anchor) than ``max_plausible_speed`` [rad/s] allows over the
    time between the two, plus ``TIMESTAMP_JITTER`` (0.25 s) for the host's timestamps,
    is dropped as corrupted (counted in :attr:`implausible` and
    ``stats.framing_errors``). The anchor can itself be corrupted -- nothing checks the
    first reply after the port opens -- so ``reanchor_after`` consecutive replies that
    agree with each other but not with the anchor replace it: a corrupted anchor costs
    ``reanchor_after - 1`` dropped replies, a single corrupted reply costs one.

    Arguments: ``url`` (pyserial URL), ``right_port``/``left_port`` (motor ports, default
    B and C), ``polarity`` (+1/-1 per wheel for mirrored motors), ``deg_per_s_at_full``
    [deg/s] (the regulated speed at 100 %, about 1050 for the large motor), ``lease`` [s],
    ``reply_timeout`` [s], ``max_plausible_speed`` [rad/s] and ``reanchor_after`` (the
    check above), ``stop_timeout`` [s] and ``stop_attempts`` (the confirmed STOP of
    :meth:`close`). STOP is ``opOUTPUT_STOP`` (brake) sent as a direct command with
    reply: the reply, matched by its counter, is the brick's acknowledgement.
    """

    def __init__(
        self,
        url: str,
        right_port: str = "B",
        left_port: str = "C",
        polarity: tuple[int, int] = (1, 1),
        deg_per_s_at_full: float = 1050.0,
        lease: float = 0.25,
        reply_timeout: float = 0.1,
        baudrate: int = 115200,
        reconnect_interval: float = 0.5,
        max_plausible_speed: float = 40.0,
        stop_timeout: float = 1.0,
        stop_attempts: int = 3,
        reanchor_after: int = 3,
    ) -> None:
        ev3.port_number(right_port)
        ev3.port_number(left_port)
        if right_port.upper() == left_port.upper():
            raise ValueError(f"right_port and left_port must differ, both are {right_port!r}")
        if any(p not in (1, -1) for p in polarity):
            raise ValueError(f"polarity entries must be +1 or -1, got {polarity}")
        if not 100.0 <= deg_per_s_at_full <= 3000.0:
            raise ValueError(
                f"deg_per_s_at_full must be in [100, 3000] deg/s, got {deg_per_s_at_full}"
            )
        self.ports = (right_port.upper(), left_port.upper())
        self.polarity = polarity
        self.deg_per_s_at_full = deg_per_s_at_full
        if isinstance(reanchor_after, bool) or not isinstance(reanchor_after, int):
            raise ValueError(f"reanchor_after must be an int in [2, 20], got {reanchor_after!r}")
        if not 2 <= reanchor_after <= 20:
            raise ValueError(f"reanchor_after must be an int in [2, 20], got {reanchor_after!r}")
        self.max_plausible_speed = max_plausible_speed  # [rad/s]
        self.reanchor_after = reanchor_after
        self.implausible = 0  # replies rejected because their tachos jump impossibly
        self.reanchors = 0  # times the anchor was replaced (it was the corrupted one)
        self._counter = 0
        self._reader = ev3.ReplyReader()
        self._prev: tuple[float, float, float] | None = None  # anchor: (t, deg1, deg2)
        # replies rejected against the anchor but consistent with each other: the newest
        # one and how many in a row
        self._candidate: tuple[float, float, float] | None = None
        self._candidate_run = 0
        super().__init__(
            url,
            baudrate,
            reply_timeout,
            lease,
            reconnect_interval,
            stop_timeout=stop_timeout,
            stop_attempts=stop_attempts,
        )

    def _on_open(self) -> None:
        self._reader.clear()
        self._prev = None
        self._candidate, self._candidate_run = None, 0
        self._port.reset_input_buffer()

    def _speeds(
        self, ref: tuple[float, float, float], now: float, deg1: float, deg2: float
    ) -> tuple[float, float, bool]:
        """Wheel speeds [rad/s] since ``ref`` = (t, deg1, deg2), and whether plausible."""
        dt = now - ref[0]
        d1, d2 = math.radians(deg1 - ref[1]), math.radians(deg2 - ref[2])
        # Replies are stamped when the host reads them: on a loaded PC two stamps can be
        # far closer (or further) apart than the brick's measurements. The margin covers
        # that jitter; a corrupted count (one flipped bit >= 2^17 deg) is far beyond it.
        limit = self.max_plausible_speed * (max(dt, 0.0) + TIMESTAMP_JITTER)
        plausible = max(abs(d1), abs(d2)) <= limit
        if dt <= 1e-3:
            return 0.0, 0.0, plausible
        return d1 / dt, d2 / dt, plausible

    def _next_counter(self) -> int:
        self._counter = (self._counter + 1) & 0xFFFF
        return self._counter

    def _transact(
        self,
        ops: bytes,
        global_bytes: int,
        timeout: float | None = None,
        also_accept: tuple[int, ...] = (),
    ) -> tuple[int, ev3.DirectReply | None]:
        """One direct command with reply; returns (its counter, the valid reply or None).

        A reply whose counter is in ``also_accept`` (an earlier command with the same
        effect, e.g. a repeated STOP) is accepted as well. ``timeout`` defaults to
        ``reply_timeout``.
        """
        counter = self._next_counter()
        msg = ev3.direct_command(ops, counter, reply=True, global_bytes=global_bytes)
        sent_at = time.monotonic()
        self.stats.requests += 1
        if not self._write(msg):
            return counter, None
        found: list[ev3.DirectReply] = []

        def handle(data: bytes) -> bool:
            before = self._reader.discarded + self._reader.malformed
            replies = self._reader.feed_replies(data)
            self.stats.framing_errors += self._reader.discarded + self._reader.malformed - before
            for reply in replies:
                if reply.counter == counter or reply.counter in also_accept:
                    found.append(reply)
                    return True
                self.stats.stale_replies += 1
            return False

        wait = self.reply_timeout if timeout is None else timeout
        if not self._read_until(handle, wait):
            self.stats.timeouts += 1
            self._reader.clear()  # a half-received reply would poison the next one
            return counter, None
        self.stats.replies += 1
        self.stats.last_rtt = time.monotonic() - sent_at
        reply = found[0]
        if not reply.ok or len(reply.data) < global_bytes:
            self.stats.framing_errors += 1
            return counter, None
        return counter, reply

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        w1, w2 = self._check_speeds(w1, w2)
        run_ms = round(self.lease * 1000)
        ops = b""
        for port, w, pol in zip(self.ports, (w1, w2), self.polarity, strict=True):
            pct = ev3.speed_percent(pol * w, self.deg_per_s_at_full)
            if pct == 0:
                ops += ev3.op_output_stop(port, brake=True)
            else:
                ops += ev3.op_output_time_speed(port, pct, 0, run_ms, 0, brake=True)
        ops += ev3.op_output_get_count(self.ports[0], 0) + ev3.op_output_get_count(self.ports[1], 4)
        with self._lock:
            _, reply = self._transact(ops, 8)
            if reply is None:
                return None
            deg1 = self.polarity[0] * reply.int32(0)
            deg2 = self.polarity[1] * reply.int32(4)
            now = time.monotonic()
            s1 = s2 = 0.0
            if self._prev is not None:
                s1, s2, plausible = self._speeds(self._prev, now, deg1, deg2)
                if not plausible:
                    # The EV3 protocol has no checksum (Bluetooth carries its own): a
                    # tacho jump no motor can make means this reply or the anchor is
                    # corrupted. Replies that agree with each other outvote the anchor.
                    run, c1, c2 = 1, 0.0, 0.0
                    if self._candidate is not None:
                        c1, c2, agree = self._speeds(self._candidate, now, deg1, deg2)
                        if agree:
                            run = self._candidate_run + 1
                    if run < self.reanchor_after:
                        self._candidate, self._candidate_run = (now, deg1, deg2), run
                        self.implausible += 1
                        self.stats.framing_errors += 1
                        return None
                    logger.warning(
                        "link %s: %d consecutive replies disagree with the tacho anchor; "
                        "the anchor was a corrupted reply, re-anchored",
                        self.url,
                        run,
                    )
                    self.reanchors += 1
                    s1, s2 = c1, c2
            self._candidate, self._candidate_run = None, 0
            self._prev = (now, deg1, deg2)
            self._latest = WheelState(
                now, math.radians(deg1), math.radians(deg2), s1, s2, self.stats.last_rtt
            )
            return self._latest

    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        # With reply: a fire-and-forget STOP written just before the port closes can be
        # lost unnoticed (it was, under load); the reply proves the brick executed it.
        ops = ev3.op_output_stop(self.ports[0] + self.ports[1], brake=True)
        counter, reply = self._transact(ops, 0, timeout, earlier)
        return counter, reply is not None


# ================================================================ bridge microcontroller
class BridgeLink(_SerialLink):
    """A microcontroller running the wheel PID loop, speaking ``firmware/PROTOCOL.md``.

    On (re)open the link sends a delimiter to flush the receiver and a HELLO, and checks
    the protocol version of the HELLO_REPLY (:class:`LinkError` on a mismatch or no
    answer at construction). At construction the HELLO is repeated (every
    ``max(reply_timeout, 0.25)`` s, a late reply to an earlier one counting too) for up
    to ``hello_timeout`` [s], default 3: an Arduino Uno resets when the port opens and
    its bootloader ignores the host for 0.5-2 s. A reopen during a run tries once,
    within ``reply_timeout``, so as not to stall the control step.

    Each :meth:`send_wheel_refs` is a ``SET_REFS`` with
    ``ttl = lease`` answered by a ``STATE`` matched by its echoed sequence number; a
    ``STOP`` is acknowledged by a ``STATE`` with ``FLAG_STOPPED`` set. ``stop_timeout``
    [s] and ``stop_attempts`` bound the confirmed STOP of :meth:`close`.
    """

    def __init__(
        self,
        url: str,
        lease: float = 0.25,
        reply_timeout: float = 0.1,
        baudrate: int = 115200,
        reconnect_interval: float = 0.5,
        hello_timeout: float = 3.0,
        stop_timeout: float = 1.0,
        stop_attempts: int = 3,
    ) -> None:
        if not 0.0 < hello_timeout <= 60.0:
            raise ValueError(f"hello_timeout must be in (0, 60] s, got {hello_timeout}")
        self._seq = 0
        self._decoder = bp.FrameDecoder()
        self.hello_timeout = hello_timeout
        self.firmware: bp.HelloReply | None = None
        self._tacho_offset: tuple[int, int] | None = None
        super().__init__(
            url,
            baudrate,
            reply_timeout,
            lease,
            reconnect_interval,
            stop_timeout=stop_timeout,
            stop_attempts=stop_attempts,
        )

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _on_open(self) -> None:
        self._port.reset_input_buffer()
        self._decoder.reset()
        # a reconnect happens inside a control step: do not block it for long
        timeout = self.hello_timeout if self.firmware is None else self.reply_timeout
        deadline = time.monotonic() + timeout
        sent: list[int] = []
        reply: bp.Message | None = None
        while True:
            # repeated: a board that resets on open (Uno) loses HELLOs in its bootloader
            seq = self._next_seq()
            remaining = deadline - time.monotonic()
            wait = min(max(self.reply_timeout, 0.25), remaining)
            reply = self._request(bp.Hello(seq), bp.HelloReply, wait, tuple(sent))
            sent.append(seq)
            if isinstance(reply, bp.HelloReply) or self._port is None:
                break
            if deadline - time.monotonic() <= 0.0:
                break
        if not isinstance(reply, bp.HelloReply):
            raise LinkError(
                f"no HELLO_REPLY from {self.url!r} within {timeout} s "
                f"({len(sent)} HELLO sent); is it the bridge firmware, at {self.baudrate} baud?"
            )
        if reply.version != bp.PROTOCOL_VERSION:
            raise LinkError(
                f"{self.url!r} speaks bridge protocol v{reply.version}, "
                f"this host speaks v{bp.PROTOCOL_VERSION}"
            )
        self.firmware = reply

    def _sync_decoder_stats(self, before: tuple[int, int, int]) -> None:
        self.stats.crc_errors += self._decoder.crc_errors - before[0]
        self.stats.framing_errors += (
            self._decoder.framing_errors - before[1] + self._decoder.malformed - before[2]
        )

    def _request(
        self,
        msg: bp.Message,
        want: type[bp.Message],
        timeout: float,
        also_accept: tuple[int, ...] = (),
    ) -> bp.Message | None:
        """Send ``msg``; the ``want`` reply echoing its seq (or one in ``also_accept``)."""
        sent_at = time.monotonic()
        self.stats.requests += 1
        # a leading delimiter ends any partial frame garbage left in the firmware's buffer
        if not self._write(b"\x00" + bp.encode(msg)):
            return None
        found: list[bp.Message] = []
        before = (self._decoder.crc_errors, self._decoder.framing_errors, self._decoder.malformed)

        def handle(data: bytes) -> bool:
            for m in self._decoder.feed(data):
                if isinstance(m, want) and (m.seq == msg.seq or m.seq in also_accept):
                    found.append(m)
                    return True
                self.stats.stale_replies += 1
            return False

        ok = self._read_until(handle, timeout)
        self._sync_decoder_stats(before)
        if not ok:
            self.stats.timeouts += 1
            return None
        self.stats.replies += 1
        self.stats.last_rtt = time.monotonic() - sent_at
        return found[0]

    def _to_state(self, m: bp.State) -> WheelState:
        cpr = self.firmware.counts_per_rev if self.firmware else 360
        if self._tacho_offset is None:
            self._tacho_offset = (m.tacho1, m.tacho2)
        if m.flags & bp.FLAG_WATCHDOG:
            self.stats.watchdog_trips += 1
        self.stats.device_crc_errors = m.crc_errors
        k = 2.0 * math.pi / cpr
        return WheelState(
            time.monotonic(),
            (m.tacho1 - self._tacho_offset[0]) * k,
            (m.tacho2 - self._tacho_offset[1]) * k,
            m.speed1,
            m.speed2,
            self.stats.last_rtt,
            m.flags,
        )

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        w1, w2 = self._check_speeds(w1, w2)
        with self._lock:
            msg = bp.SetRefs.from_rad_s(self._next_seq(), w1, w2, self.lease)
            reply = self._request(msg, bp.State, self.reply_timeout)
            if not isinstance(reply, bp.State):
                return None
            self._latest = self._to_state(reply)
            return self._latest

    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        seq = self._next_seq()
        reply = self._request(bp.Stop(seq), bp.State, timeout, earlier)
        if not isinstance(reply, bp.State):
            return seq, False
        self._latest = self._to_state(reply)
        return seq, bool(reply.flags & bp.FLAG_STOPPED)


# ================================================================ simulation
class SimLink(Link):
    """The link interface over an in-process :class:`~vpf_gym.real.sim_robot.SimDrive`,
    the simulator's pymunk robot.

    The drive is advanced to the wall clock (``time.monotonic``) on every call, so it
    behaves like a robot running in real time; a STOP (or an expired lease) brakes its
    wheels to rest. Share ``drive`` with a synthetic camera
    (:class:`~vpf_gym.real.camera_source.SyntheticSource`) for full dry runs.
    ``lease`` [s] emulates the device watchdog.
    """

    def __init__(
        self,
        drive: SimDrive | None = None,
        robot: RobotConfig | None = None,
        lease: float = 0.25,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.clock = clock
        self.drive = drive or SimDrive(robot, t0=clock())
        self.lease = lease
        self._lease_end = -math.inf
        self._lock = threading.Lock()

    @property
    def connected(self) -> bool:
        return not self._closed

    def _advance(self) -> float:
        now = self.clock()
        if now > self._lease_end:
            # the lease expired somewhere before now: integrate to that instant first
            snap = self.drive.snapshot()
            if snap.ref1 or snap.ref2:
                self.drive.advance_to(self._lease_end)
                self.drive.set_refs(0.0, 0.0)
        self.drive.advance_to(now)
        return now

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        w1, w2 = self._check_speeds(w1, w2)
        with self._lock:
            t_sent = self.clock()
            now = self._advance()
            self.drive.set_refs(w1, w2)
            self._lease_end = now + self.lease
            self.stats.requests += 1
            self.stats.replies += 1
            self.stats.last_rtt = self.clock() - t_sent
            return self._read(now)

    def _read(self, now: float) -> WheelState:
        s = self.drive.snapshot()
        self._latest = WheelState(now, s.tacho1, s.tacho2, s.w1, s.w2, self.stats.last_rtt)
        return self._latest

    def latest_state(self) -> WheelState | None:
        with self._lock:
            if self._closed:
                return self._latest
            return self._read(self._advance())

    def stop(self) -> bool:
        with self._lock:
            self._advance()
            self.drive.set_refs(0.0, 0.0)
            self._lease_end = -math.inf
            self.stats.requests += 1
            self.stats.stop_acks += 1  # in-process: applied before returning
            return True


# ================================================================ spec strings
_SCHEMES = ("sim", "ev3", "bridge")


def parse_link_spec(spec: str) -> tuple[str, str]:
    """Split ``"ev3:/dev/rfcomm0"`` into ``("ev3", "/dev/rfcomm0")``; ``"sim"`` -> ``("sim", "")``.

    The URL part is everything after the first colon, so ``bridge:socket://h:5000`` and
    ``ev3:COM4`` work. Raises :class:`LinkError` naming the allowed forms.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise LinkError(
            f"link spec must be a non-empty string like 'ev3:/dev/rfcomm0', "
            f"'bridge:socket://localhost:5000' or 'sim', got {spec!r}"
        )
    scheme, sep, url = spec.strip().partition(":")
    scheme = scheme.lower()
    if scheme not in _SCHEMES:
        raise LinkError(
            f"unknown link type {scheme!r} in {spec!r}; allowed: "
            "'ev3:<port or URL>', 'bridge:<port or URL>', 'sim'"
        )
    if scheme == "sim":
        if url:
            raise LinkError(f"'sim' takes no port, got {spec!r}")
        return scheme, ""
    if not sep or not url:
        raise LinkError(
            f"{scheme!r} needs a port, e.g. '{scheme}:/dev/rfcomm0', "
            f"'{scheme}:COM3' or '{scheme}:socket://localhost:5000'; got {spec!r}"
        )
    return scheme, url


def open_link(spec: str | Link, **options: Any) -> Link:
    """Build a link from a spec string (``"ev3:..."``, ``"bridge:..."``, ``"sim"``) or
    return a :class:`Link` instance unchanged. Options go to the backend's constructor."""
    if isinstance(spec, Link):
        if options:
            raise TypeError("options cannot be applied to an already built Link")
        return spec
    scheme, url = parse_link_spec(spec)
    if scheme == "sim":
        return SimLink(**options)
    if scheme == "ev3":
        return EV3DirectLink(url, **options)
    return BridgeLink(url, **options)
