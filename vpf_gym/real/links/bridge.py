"""The bridge microcontroller as a link: the wheel PID on the board, ``firmware/PROTOCOL.md``
on the wire."""

from __future__ import annotations

import logging
import math
import time
from collections import deque

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.links.base import LinkError, WheelState
from vpf_gym.real.links.serial_port import SerialLink

logger = logging.getLogger(__name__)

RESET_SLACK = 0.5  # [s] how far the device clock may lag the host's before it counts as reset


class BridgeLink(SerialLink):
    """A microcontroller running the wheel PID loop, speaking ``firmware/PROTOCOL.md``.

    On open the link sends a delimiter to flush the receiver and a HELLO, and checks the
    protocol version of the HELLO_REPLY (:class:`LinkError` on a mismatch or no answer
    at construction); :attr:`identity` then names the firmware. The HELLO is repeated
    (every ``max(reply_timeout, 0.25)`` s, a late reply to an earlier one counting too)
    for up to ``hello_timeout`` [s], default 3: an Arduino Uno resets when the port
    opens and its bootloader ignores the host for 0.5-2 s. A reopen during a run does
    not block a control step for that long: each call sends one more HELLO (within
    ``reply_timeout``) on the open port and returns ``None`` until the board answers;
    only after ``hello_timeout`` without an answer is the port closed and reopened.

    Each :meth:`send_wheel_refs` is a ``SET_REFS`` with ``ttl = lease`` (the firmware
    cuts it to its own ``max_ttl``) answered by a ``STATE`` matched by its echoed
    sequence number; :meth:`read_state` is a ``GET_STATE``; a ``STOP`` is acknowledged
    by a ``STATE`` with ``FLAG_STOPPED``; :meth:`estop` latches the firmware's e-stop
    (``ESTOP``), :meth:`release` releases it. The STATE's flags are counted in
    :attr:`stats` (``saturated``, ``device_bad_frames``, ``watchdog_trips``,
    ``estopped``). States are stamped with the firmware's clock (``time_ms``) mapped to
    the host's; when that clock restarts (the board reset) the tacho offset is read
    again, so the angles continue from where they were (``stats.device_resets``).
    ``stop_timeout`` [s] and ``stop_attempts`` bound the confirmed STOP of :meth:`close`.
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
        self._handshaking = False  # a reopened port waits for the board's HELLO_REPLY
        self._handshake_deadline = math.inf
        self._hellos: list[int] = []  # seqs of the HELLOs of the pending handshake
        self._tacho_offset: tuple[int, int] | None = None  # [counts] at the anchor
        self._tacho_base = (0.0, 0.0)  # [rad] angles when the device last restarted
        self._angles = (0.0, 0.0)  # [rad] the last reported angles
        self._device_clock: tuple[float, float] | None = None  # (device s, host s) last STATE
        self._offsets: deque[float] = deque(maxlen=64)  # [s] host - device clock samples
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
        f = self.firmware
        if f is None:
            return ""
        return (
            f"bridge firmware, protocol v{f.version}, {f.control_rate} Hz, "
            f"{f.counts_per_rev} counts/rev, max lease {f.max_ttl} ms, "
            f"accel limit {f.accel_limit} rad/s^2"
        )

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    # ------------------------------------------------------------ handshake
    def _on_open(self) -> None:
        self._port.reset_input_buffer()
        self._decoder.reset()
        self._hellos = []
        if self.firmware is not None:
            # a reopen happens inside a control step: one HELLO now, more on later calls
            self._handshaking = True
            self._handshake_deadline = time.monotonic() + self.hello_timeout
            self._handshake()
            return
        deadline = time.monotonic() + self.hello_timeout
        reply: bp.Message | None = None
        while True:
            # repeated: a board that resets on open (Uno) loses HELLOs in its bootloader
            wait = min(max(self.reply_timeout, 0.25), deadline - time.monotonic())
            reply = self._hello(wait)
            if reply is not None or self._port is None or deadline - time.monotonic() <= 0.0:
                break
        if reply is None:
            raise LinkError(
                f"no HELLO_REPLY from {self.url!r} within {self.hello_timeout} s "
                f"({len(self._hellos)} HELLO sent); is it the bridge firmware, at "
                f"{self.baudrate} baud?"
            )
        self._check_version(reply)
        self.firmware = reply

    def _hello(self, wait: float) -> bp.HelloReply | None:
        seq = self._next_seq()
        reply = self._request(bp.Hello(seq), bp.HelloReply, wait, tuple(self._hellos))
        self._hellos = [*self._hellos, seq][-32:]
        return reply if isinstance(reply, bp.HelloReply) else None

    def _check_version(self, reply: bp.HelloReply) -> None:
        if reply.version != bp.PROTOCOL_VERSION:
            raise LinkError(
                f"{self.url!r} speaks bridge protocol v{reply.version}, "
                f"this host speaks v{bp.PROTOCOL_VERSION}: flash firmware/bridge_firmware"
            )

    def _handshake(self) -> bool:
        """One HELLO of a pending handshake; whether the board has answered."""
        reply = self._hello(self.reply_timeout)
        if reply is not None:
            self._check_version(reply)
            self.firmware = reply
            self._handshaking = False
            logger.info("link %s: board answered HELLO after the reopen", self.url)
            return True
        if time.monotonic() > self._handshake_deadline and self._port is not None:
            self._drop_port(TimeoutError(f"no HELLO_REPLY within {self.hello_timeout} s"))
        return False

    def _ready(self) -> bool:
        """Whether the port is open and the board has answered its HELLO."""
        if not self._ensure_open():
            return False
        if self._handshaking:
            try:
                return self._handshake()
            except LinkError as exc:  # another firmware answered after a reopen
                logger.error("link %s: %s", self.url, exc)
                self._drop_port(exc)
                return False
        return True

    # ------------------------------------------------------------ requests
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
        found: list[bp.Message] = []
        before = (self._decoder.crc_errors, self._decoder.framing_errors, self._decoder.malformed)

        def handle(data: bytes) -> bool:
            for m in self._decoder.feed(data):
                if isinstance(m, want) and (m.seq == msg.seq or m.seq in also_accept):
                    found.append(m)
                    return True
                self.stats.stale_replies += 1
            return False

        # a leading delimiter ends any partial frame garbage left in the firmware's buffer
        ok = self._exchange(b"\x00" + bp.encode(msg), handle, timeout)
        self._sync_decoder_stats(before)
        return found[0] if ok else None

    def _state_request(self, msg: bp.Message, timeout: float | None = None) -> bp.State | None:
        if not self._ready():
            return None
        reply = self._request(msg, bp.State, self.reply_timeout if timeout is None else timeout)
        if not isinstance(reply, bp.State):
            return None
        self._latest = self._to_state(reply)
        return reply

    def _host_time(self, device_s: float) -> float:
        """The host's monotonic time [s] of a device clock reading (see WheelState)."""
        self._offsets.append(self._received - device_s)
        return device_s + min(self._offsets)

    def _to_state(self, m: bp.State) -> WheelState:
        cpr = self.firmware.counts_per_rev if self.firmware else 360
        device_s = m.time_ms / 1000.0
        if self._device_clock is not None:
            last_dev, last_host = self._device_clock
            wrapped = last_dev - device_s > 2.0**31 / 1000.0  # millis() wraps after 49.7 days
            if not wrapped and device_s < last_dev + (self._received - last_host) - RESET_SLACK:
                # the board restarted (reset on open, watchdog, brown-out): its counters
                # began again at zero; continue the angles from where they were
                self.stats.device_resets += 1
                logger.warning("link %s: the board restarted; tacho offset read again", self.url)
                self._tacho_base = self._angles
                self._tacho_offset = None
                self._offsets.clear()
        self._device_clock = (device_s, self._received)
        if self._tacho_offset is None:
            self._tacho_offset = (m.tacho1, m.tacho2)
        if m.flags & bp.FLAG_WATCHDOG:
            self.stats.watchdog_trips += 1
        if m.flags & bp.FLAG_SATURATED:
            self.stats.saturated += 1
        if m.flags & bp.FLAG_BAD_FRAME:
            self.stats.device_bad_frames += 1
        self.stats.estopped = int(bool(m.flags & bp.FLAG_ESTOP))
        self.stats.device_crc_errors = m.crc_errors
        k = 2.0 * math.pi / cpr
        self._angles = (
            self._tacho_base[0] + (m.tacho1 - self._tacho_offset[0]) * k,
            self._tacho_base[1] + (m.tacho2 - self._tacho_offset[1]) * k,
        )
        return WheelState(
            self._host_time(device_s),
            self._angles[0],
            self._angles[1],
            m.speed1,
            m.speed2,
            self.stats.last_rtt,
            m.flags,
            self._received,
            device_s,
        )

    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        w1, w2 = self._check_speeds(w1, w2)
        with self._lock:
            msg = bp.SetRefs.from_rad_s(self._next_seq(), w1, w2, self.lease)
            return self._latest if self._state_request(msg) else None

    def read_state(self) -> WheelState | None:
        with self._lock:
            return self._latest if self._state_request(bp.GetState(self._next_seq())) else None

    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        seq = self._next_seq()
        if not self._ready():
            return seq, False
        reply = self._request(bp.Stop(seq), bp.State, timeout, earlier)
        if not isinstance(reply, bp.State):
            return seq, False
        self._latest = self._to_state(reply)
        return seq, bool(reply.flags & bp.FLAG_STOPPED)

    def estop(self) -> bool:
        """Latch the firmware's e-stop (ESTOP); whether a STATE with FLAG_ESTOP came."""
        try:
            with self._lock:
                reply = self._state_request(bp.EStop(self._next_seq()))
                return reply is not None and bool(reply.flags & bp.FLAG_ESTOP)
        except Exception:  # like stop(): never raises
            logger.exception("link %s: estop failed", self.url)
            return False

    def release(self) -> bool:
        """RELEASE the latched e-stop; whether the firmware reports it released."""
        with self._lock:
            reply = self._state_request(bp.Release(self._next_seq()))
            return reply is not None and not reply.flags & bp.FLAG_ESTOP
