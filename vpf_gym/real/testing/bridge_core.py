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
    FLAG_ESTOP,
    FLAG_REBOOTED,
    FLAG_SATURATED,
    FLAG_STOPPED,
    FLAG_WATCHDOG,
    MAX_FRAME,
    PROTOCOL_VERSION,
    BridgeProtocolError,
    EStop,
    GetState,
    Hello,
    HelloReply,
    Message,
    Release,
    SetRefs,
    State,
    Stop,
    decode,
    encode,
)

_REPORTED_ONCE = FLAG_WATCHDOG | FLAG_BAD_FRAME  # events: cleared once a STATE carried them
WDT_TICK_MS = 50  # [ms] the sketch feeds the hardware watchdog only if a tick ran this recently

# The sketch's constants (firmware/bridge_firmware/bridge_firmware.ino), checked against
# RobotConfig by tests/test_real_firmware_constants.py
CONTROL_RATE = 100  # [Hz]
COUNTS_PER_REV = 360  # [counts]
SPEED_LIMIT_MRAD = 15000  # [mrad/s]
MAX_TTL_MS = 500  # [ms] longest lease the firmware grants
ACCEL_LIMIT = 100  # [rad/s^2] slew limit of the references


@dataclass
class Measurement:
    """What the firmware measured: tachos [counts] and wheel speeds [mrad/s]."""

    tacho1: int = 0
    tacho2: int = 0
    speed1_mrad: int = 0
    speed2_mrad: int = 0


class BridgeCore:
    """The firmware's protocol state machine, line for line the C ``bc_core``.

    Used by the simulated firmware (:mod:`vpf_gym.real.testing.bridge_firmware`) and
    checked against the compiled C core with a shared session in
    ``firmware/test_vectors.json``. Times are the firmware clock [ms], wrapping at 2^32
    like Arduino's ``millis()``. ``ref1_mrad``/``ref2_mrad`` [mrad/s] are the references
    the wheel PID gets (slewed at ``accel_limit`` [rad/s^2] per :meth:`tick` towards
    ``target1_mrad``/``target2_mrad``, the last SET_REFS's); ``max_ttl_ms`` [ms] bounds
    every lease; an e-stop (pin level at :meth:`tick`, or ESTOP) latches until RELEASE.
    """

    def __init__(
        self,
        control_rate: int = CONTROL_RATE,
        counts_per_rev: int = COUNTS_PER_REV,
        limit_mrad: int = SPEED_LIMIT_MRAD,
        max_ttl_ms: int = MAX_TTL_MS,
        accel_limit: int = ACCEL_LIMIT,
    ) -> None:
        self.control_rate = control_rate
        self.counts_per_rev = counts_per_rev
        self.limit_mrad = limit_mrad
        self.max_ttl_ms = max_ttl_ms
        self.accel_limit = accel_limit
        step = accel_limit * 1000 // control_rate if control_rate else 0
        if accel_limit == 0 or step > 32767:
            step = 32767
        self.step_mrad = max(1, step)  # [mrad/s per tick]
        self.ref1_mrad = 0  # [mrad/s] applied (slewed)
        self.ref2_mrad = 0  # [mrad/s]
        self.target1_mrad = 0  # [mrad/s] of the last SET_REFS
        self.target2_mrad = 0  # [mrad/s]
        self.lease_start_ms = 0
        self.lease_ttl_ms = 0
        self.lease_active = False
        self.estop_latched = False
        self.estop_pin = False
        self.ticked = False
        self.last_tick_ms = 0
        self.flags = FLAG_STOPPED
        self.crc_errors = 0
        self.set_refs_accepted = 0  # Python-only counter for the simulators' bookkeeping
        self.stops_accepted = 0  # Python-only, likewise (STOP and ESTOP)
        self._rx = bytearray()
        self._overflow = False

    def note_watchdog_reset(self) -> None:
        """The board booted after a hardware watchdog reset: FLAG_REBOOTED until a HELLO."""
        self.flags |= FLAG_REBOOTED

    def _clip(self, value: int) -> int:
        if value > self.limit_mrad:
            self.flags |= FLAG_SATURATED
            return self.limit_mrad
        if value < -self.limit_mrad:
            self.flags |= FLAG_SATURATED
            return -self.limit_mrad
        return value

    def _halt(self) -> None:
        self.ref1_mrad = self.ref2_mrad = 0
        self.target1_mrad = self.target2_mrad = 0
        self.lease_active = False
        self.flags |= FLAG_STOPPED

    def _update_stopped(self) -> None:
        if self.ref1_mrad or self.ref2_mrad or self.target1_mrad or self.target2_mrad:
            self.flags &= ~FLAG_STOPPED
        else:
            self.flags |= FLAG_STOPPED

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
        return b"\x00" + encode(reply)  # the leading 0x00 ends garbage before the reply

    def _handle(self, msg: Message, now_ms: int, m: Measurement) -> bytes:
        if isinstance(msg, Hello):
            self.flags &= ~FLAG_REBOOTED
            hello = HelloReply(
                msg.seq,
                PROTOCOL_VERSION,
                self.control_rate,
                self.counts_per_rev,
                self.max_ttl_ms,
                self.accel_limit,
            )
            return b"\x00" + encode(hello)
        if isinstance(msg, SetRefs):
            self.flags &= ~FLAG_SATURATED
            if self.estop_latched:
                return self._state(msg.seq, now_ms, m)  # refused: stays stopped
            self.set_refs_accepted += 1
            self.target1_mrad = self._clip(msg.w1_mrad)
            self.target2_mrad = self._clip(msg.w2_mrad)
            self.lease_start_ms = now_ms & 0xFFFFFFFF
            self.lease_ttl_ms = min(msg.ttl, self.max_ttl_ms)
            self.lease_active = self.lease_ttl_ms > 0
            if not self.lease_active:
                self._halt()
            self._update_stopped()
            return self._state(msg.seq, now_ms, m)
        if isinstance(msg, Stop):
            self.stops_accepted += 1
            self._halt()
            return self._state(msg.seq, now_ms, m)
        if isinstance(msg, GetState):
            return self._state(msg.seq, now_ms, m)
        if isinstance(msg, EStop):
            self.stops_accepted += 1
            self.estop_latched = True
            self.flags |= FLAG_ESTOP
            self._halt()
            return self._state(msg.seq, now_ms, m)
        if isinstance(msg, Release):
            if not self.estop_pin:
                self.estop_latched = False
                self.flags &= ~FLAG_ESTOP
            return self._state(msg.seq, now_ms, m)
        return b""

    def feed(self, data: bytes, now_ms: int, m: Measurement) -> list[bytes]:
        """Feed received bytes; return the replies (leading and trailing 0x00 included)."""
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

    def tick(self, now_ms: int, estop_pin: bool = False) -> bool:
        """Control tick: e-stop pin level, lease watchdog, slew of the references.

        True on the call that expired the lease (the refs are then zero).
        """
        expired = False
        now_ms &= 0xFFFFFFFF
        self.ticked, self.last_tick_ms = True, now_ms
        self.estop_pin = bool(estop_pin)
        if self.estop_pin and not self.estop_latched:
            self.estop_latched = True
            self.flags |= FLAG_ESTOP
            self._halt()
        if self.lease_active and ((now_ms - self.lease_start_ms) & 0xFFFFFFFF) > self.lease_ttl_ms:
            self._halt()
            self.flags |= FLAG_WATCHDOG
            expired = True
        self.ref1_mrad = _slew(self.ref1_mrad, self.target1_mrad, self.step_mrad)
        self.ref2_mrad = _slew(self.ref2_mrad, self.target2_mrad, self.step_mrad)
        self._update_stopped()
        return expired

    def watchdog_ok(self, now_ms: int) -> bool:
        """Whether the sketch may feed the hardware watchdog: a tick ran within 50 ms."""
        return self.ticked and ((now_ms - self.last_tick_ms) & 0xFFFFFFFF) <= WDT_TICK_MS


def _slew(ref: int, target: int, step: int) -> int:
    return ref + max(-step, min(step, target - ref))
