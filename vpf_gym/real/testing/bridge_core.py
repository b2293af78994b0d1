"""The bridge firmware's protocol state machine in Python, for the simulated firmware.

:class:`BridgeCore` is ``firmware/bridge_core.c``'s ``bc_core`` line for line: frame
reassembly, HELLO / SET_REFS / STOP handling, the lease watchdog and the STATE flags. The
wire format it speaks is :mod:`vpf_gym.real.bridge_protocol`'s; both are checked against
the compiled C core with the shared session in ``firmware/test_vectors.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

from vpf_gym.real.bridge_protocol import (
    FLAG_BAD_FRAME,
    FLAG_SATURATED,
    FLAG_STOPPED,
    FLAG_WATCHDOG,
    MAX_FRAME,
    PROTOCOL_VERSION,
    BridgeProtocolError,
    Hello,
    HelloReply,
    Message,
    SetRefs,
    State,
    Stop,
    decode,
    encode,
)

_REPORTED_ONCE = FLAG_WATCHDOG | FLAG_BAD_FRAME  # events: cleared once a STATE carried them


@dataclass
class Measurement:
    """What the firmware measured: tachos [counts] and wheel speeds [mrad/s]."""

    tacho1: int = 0
    tacho2: int = 0
    speed1_mrad: int = 0
    speed2_mrad: int = 0


class BridgeCore:
    """The firmware's protocol state machine, line for line the C ``bc_core``.

    Used by the simulated firmware (:mod:`vpf_gym.real.testing.bridge_firmware`) and checked against
    the compiled C core with a shared session in ``firmware/test_vectors.json``.
    Times are the firmware clock [ms], wrapping at 2^32 like Arduino's ``millis()``.
    """

    def __init__(
        self, control_rate: int = 100, counts_per_rev: int = 360, limit_mrad: int = 15000
    ) -> None:
        self.control_rate = control_rate
        self.counts_per_rev = counts_per_rev
        self.limit_mrad = limit_mrad
        self.ref1_mrad = 0  # [mrad/s]
        self.ref2_mrad = 0  # [mrad/s]
        self.lease_start_ms = 0
        self.lease_ttl_ms = 0
        self.lease_active = False
        self.flags = FLAG_STOPPED
        self.crc_errors = 0
        self.set_refs_accepted = 0  # Python-only counter for the simulators' bookkeeping
        self.stops_accepted = 0  # Python-only, likewise
        self._rx = bytearray()
        self._overflow = False

    def _clip(self, value: int) -> int:
        if value > self.limit_mrad:
            self.flags |= FLAG_SATURATED
            return self.limit_mrad
        if value < -self.limit_mrad:
            self.flags |= FLAG_SATURATED
            return -self.limit_mrad
        return value

    def _state(self, seq: int, now_ms: int, m: Measurement) -> bytes:
        reply = State(
            seq,
            m.tacho1,
            m.tacho2,
            m.speed1_mrad,
            m.speed2_mrad,
            self.flags,
            seq,
            now_ms & 0xFFFFFFFF,
            self.crc_errors & 0xFFFF,
        )
        # events are reported once: a watchdog trip must survive until a STATE carries
        # it to the host (clearing it on the next SET_REFS, before the reply, lost it)
        self.flags &= ~_REPORTED_ONCE
        return encode(reply)

    def _handle(self, msg: Message, now_ms: int, m: Measurement) -> bytes:
        if isinstance(msg, Hello):
            return encode(
                HelloReply(msg.seq, PROTOCOL_VERSION, self.control_rate, self.counts_per_rev)
            )
        if isinstance(msg, SetRefs):
            self.set_refs_accepted += 1
            self.flags &= ~FLAG_SATURATED
            self.ref1_mrad = self._clip(msg.w1_mrad)
            self.ref2_mrad = self._clip(msg.w2_mrad)
            self.lease_start_ms = now_ms & 0xFFFFFFFF
            self.lease_ttl_ms = msg.ttl
            self.lease_active = msg.ttl > 0
            if not self.lease_active:
                self.ref1_mrad = self.ref2_mrad = 0
            if self.ref1_mrad or self.ref2_mrad:
                self.flags &= ~FLAG_STOPPED
            else:
                self.flags |= FLAG_STOPPED
            return self._state(msg.seq, now_ms, m)
        if isinstance(msg, Stop):
            self.stops_accepted += 1
            self.ref1_mrad = self.ref2_mrad = 0
            self.lease_active = False
            self.flags |= FLAG_STOPPED
            return self._state(msg.seq, now_ms, m)
        return b""

    def feed(self, data: bytes, now_ms: int, m: Measurement) -> list[bytes]:
        """Feed received bytes; return the reply frames (delimiters included)."""
        out = []
        for byte in data:
            if byte:
                if len(self._rx) < MAX_FRAME:
                    self._rx.append(byte)
                else:
                    self._overflow = True
                continue
            if not self._rx and not self._overflow:
                continue
            frame, overflow = bytes(self._rx), self._overflow
            self._rx.clear()
            self._overflow = False
            try:
                if overflow:
                    raise BridgeProtocolError("frame too long", "long")
                msg = decode(frame)
            except BridgeProtocolError as exc:
                if exc.code == "crc":
                    self.crc_errors = (self.crc_errors + 1) & 0xFFFF
                self.flags |= FLAG_BAD_FRAME
                continue
            reply = self._handle(msg, now_ms, m)
            if reply:
                out.append(reply)
        return out

    def tick(self, now_ms: int) -> bool:
        """Watchdog; True on the call that expired the lease (refs are then zero)."""
        if self.lease_active and ((now_ms - self.lease_start_ms) & 0xFFFFFFFF) > self.lease_ttl_ms:
            self.ref1_mrad = self.ref2_mrad = 0
            self.lease_active = False
            self.flags |= FLAG_WATCHDOG | FLAG_STOPPED
            return True
        return False
