"""The bridge microcontroller as a link: the wheel PID on the board, ``firmware/PROTOCOL.md``
on the wire."""

from __future__ import annotations

import math
import time

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.links.base import LinkError, WheelState
from vpf_gym.real.links.serial_port import SerialLink


class BridgeLink(SerialLink):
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
