"""The EV3 brick's stock firmware as a link: LEGO direct commands over Bluetooth SPP."""

from __future__ import annotations

import logging
import math
import time
from collections import deque

from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.links.base import LinkError, WheelState
from vpf_gym.real.links.serial_port import SerialLink

logger = logging.getLogger(__name__)

TIMESTAMP_JITTER = 0.25  # [s] host-side timing slack of the tacho-jump check


class EV3DirectLink(SerialLink):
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

    Wheel speeds are tacho differences over at least ``speed_window`` [s] (0.1): the
    I/O thread refreshes the lease between steps and reads the wheels at each step's
    end, so two replies can be milliseconds apart, where a 1 degree count would be
    rad/s of noise.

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
        hello_timeout: float = 3.0,
        speed_window: float = 0.1,
    ) -> None:
        if not 0.0 <= speed_window <= 2.0:
            raise ValueError(f"speed_window must be in [0, 2] s, got {speed_window}")
        self.speed_window = speed_window  # [s]
        self._history: deque[tuple[float, float, float]] = deque(maxlen=64)
        if not 0.0 < hello_timeout <= 60.0:
            raise ValueError(f"hello_timeout must be in (0, 60] s, got {hello_timeout}")
        self.hello_timeout = hello_timeout
        self.brick_name: str | None = None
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

    @property
    def identity(self) -> str:  # type: ignore[override]
        return "" if self.brick_name is None else f"EV3 brick {self.brick_name!r}"

    def _on_open(self) -> None:
        self._reader.clear()
        self._prev = None
        self._history.clear()
        self._candidate, self._candidate_run = None, 0
        self._port.reset_input_buffer()
        if self.brick_name is None:
            self.brick_name = self._ask_name()

    def _ask_name(self) -> str:
        """The brick's name, asked until ``hello_timeout``; LinkError if none answers."""
        deadline = time.monotonic() + self.hello_timeout
        sent: list[int] = []
        while self._port is not None:
            wait = min(max(self.reply_timeout, 0.25), deadline - time.monotonic())
            if wait <= 0.0:
                break
            ops = ev3.op_com_get_brickname(0)
            counter, reply = self._transact(ops, ev3.BRICKNAME_LENGTH, wait, tuple(sent))
            sent.append(counter)
            if reply is not None:
                return reply.string(0, ev3.BRICKNAME_LENGTH)
        raise LinkError(
            f"no EV3 brick answers on {self.url!r} within {self.hello_timeout} s "
            f"({len(sent)} requests for its name): is the brick on and paired, and is "
            "this its Bluetooth serial port (e.g. /dev/rfcomm0)?"
        )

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
        if not self._exchange(msg, handle, wait):
            self._reader.clear()  # a half-received reply would poison the next one
            return counter, None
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
            return None if reply is None else self._counts_to_state(reply)

    def read_state(self) -> WheelState | None:
        """The tachos now (two ``opOUTPUT_GET_COUNT``), the motors untouched."""
        ops = ev3.op_output_get_count(self.ports[0], 0) + ev3.op_output_get_count(self.ports[1], 4)
        with self._lock:
            _, reply = self._transact(ops, 8)
            return None if reply is None else self._counts_to_state(reply)

    def _counts_to_state(self, reply: ev3.DirectReply) -> WheelState | None:
        """The wheel state of a reply holding both tachos [deg] (None if implausible)."""
        deg1 = self.polarity[0] * reply.int32(0)
        deg2 = self.polarity[1] * reply.int32(4)
        now = self._sent + 0.5 * self.stats.last_rtt  # no brick clock: mid-exchange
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
                self._history.clear()  # it holds the corrupted anchor
        self._candidate, self._candidate_run = None, 0
        if self._history:
            # over at least speed_window: the newest accepted sample that old, else the
            # oldest one there is
            ref = self._history[0]
            for sample in self._history:
                if now - sample[0] >= self.speed_window:
                    ref = sample
            if now - ref[0] > 1e-3:
                s1, s2, _ = self._speeds(ref, now, deg1, deg2)
        self._prev = (now, deg1, deg2)
        self._history.append(self._prev)
        self._latest = WheelState(
            now,
            math.radians(deg1),
            math.radians(deg2),
            s1,
            s2,
            self.stats.last_rtt,
            received=self._received,
        )
        return self._latest

    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        # With reply: a fire-and-forget STOP written just before the port closes can be
        # lost unnoticed (it was, under load); the reply proves the brick executed it.
        ops = ev3.op_output_stop(self.ports[0] + self.ports[1], brake=True)
        counter, reply = self._transact(ops, 0, timeout, earlier)
        return counter, reply is not None
