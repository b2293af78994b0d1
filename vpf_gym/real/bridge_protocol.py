"""The bridge protocol: host <-> microcontroller running the wheel-speed PID loop.

Specified in ``firmware/PROTOCOL.md``; the C implementation is ``firmware/bridge_core.c``
and both sides are checked against the shared vectors ``firmware/test_vectors.json``.
This module is the host's side: frames, messages and a stream decoder. The firmware's
state machine, in Python for the simulated firmware, is
:mod:`vpf_gym.real.testing.bridge_core`.

Wire format of one frame::

    COBS( payload || crc16_le(payload) ) || 0x00

* COBS (Cheshire & Baker consistent-overhead byte stuffing) removes every zero byte, so
  0x00 only ever appears as the frame delimiter and a receiver resynchronises at the
  next zero after any corruption.
* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor; check
  value 0x29B1 for ``b"123456789"``), appended little-endian.
* ``payload = type (u8) || seq (u8) || body``; all integers little-endian.

Messages (body layout; units in brackets)::

    0x01 HELLO        host->fw  version u8
    0x81 HELLO_REPLY  fw->host  version u8, control_rate u16 [Hz], counts_per_rev u16,
                                max_ttl u16 [ms], accel_limit u16 [rad/s^2]
    0x02 SET_REFS     host->fw  w1 i16 [mrad/s], w2 i16 [mrad/s], ttl u16 [ms]
    0x03 STOP         host->fw  (empty)
    0x04 GET_STATE    host->fw  (empty): read the state, change nothing
    0x05 ESTOP        host->fw  (empty): latch the emergency stop
    0x06 RELEASE      host->fw  (empty): release it (not while the e-stop pin is active)
    0x83 STATE        fw->host  tacho1 i32 [counts], tacho2 i32 [counts],
                                speed1 i16 [mrad/s], speed2 i16 [mrad/s], flags u8,
                                echo_seq u8, time u32 [ms], crc_errors u16

Wheel 1 is the right wheel, wheel 2 the left one (the paper's eqs 2-3 and 42). The
firmware answers HELLO with HELLO_REPLY and every other request with a STATE whose
``echo_seq`` is the request's seq, each reply preceded by a 0x00 so that the host's
decoder drops any garbage before it; if no valid SET_REFS arrives within its ``ttl``
(cut to the firmware's ``max_ttl``) the firmware's watchdog zeroes the references and
sets ``FLAG_WATCHDOG``, which the next STATE (whichever request it answers) reports
once. The references follow a SET_REFS at most ``accel_limit`` fast; STOP, the lease
watchdog and the e-stop zero them at once. An e-stop (the pin or ESTOP) is latched:
SET_REFS are refused (``FLAG_ESTOP``) until a RELEASE.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

PROTOCOL_VERSION = 2
MAX_PAYLOAD = 32  # [bytes] longest payload either side accepts
MAX_FRAME = MAX_PAYLOAD + 2 + 2  # [bytes] COBS-encoded payload + CRC, without the delimiter

# STATE flag bits
FLAG_WATCHDOG = 0x01  # a SET_REFS lease expired (refs zeroed) since the last STATE
FLAG_STOPPED = 0x02  # refs and targets are zero (boot, STOP, watchdog, e-stop)
FLAG_SATURATED = 0x04  # a reference was clipped to the firmware's wheel-speed limit
FLAG_BAD_FRAME = 0x08  # a frame with a bad CRC or layout arrived since the last STATE
FLAG_ESTOP = 0x10  # the emergency stop is latched (pin or ESTOP), until a RELEASE
FLAG_REBOOTED = 0x20  # the board booted after a hardware watchdog reset (until a HELLO)


class BridgeProtocolError(ValueError):
    """A frame or message that cannot be decoded, or a value that cannot be encoded.

    ``code`` names the defect as the C core does (``long``, ``cobs``, ``short``, ``crc``,
    ``type``, ``length``; ``value`` for encoding errors).
    """

    def __init__(self, message: str, code: str = "value") -> None:
        super().__init__(message)
        self.code = code


# ---------------------------------------------------------------- CRC and COBS
def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, MSB first, no xorout)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``; the result contains no zero byte (delimiter not added).

    A run of 254 non-zero bytes closes its block with code 0xFF; when that happens on
    the last input byte no empty block follows (as in Cheshire & Baker's reference
    encoder), so 254 non-zero bytes encode to 255 bytes.
    """
    out = bytearray([0])
    code_at, code = 0, 1
    for i, byte in enumerate(data):
        if byte:
            out.append(byte)
            code += 1
        if not byte or code == 0xFF:
            out[code_at] = code
            code = 1
            if not byte or i < len(data) - 1:
                code_at = len(out)
                out.append(0)
            else:
                return bytes(out)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS block sequence (no delimiter); raise on a zero or truncated code."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise BridgeProtocolError("COBS data contains a zero byte", "cobs")
        end = i + code
        if end > n:
            raise BridgeProtocolError("COBS block runs past the end of the frame", "cobs")
        chunk = data[i + 1 : end]
        if 0 in chunk:
            raise BridgeProtocolError("COBS data contains a zero byte", "cobs")
        out.extend(chunk)
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """Frame a payload: COBS(payload + CRC16 LE) + 0x00 delimiter."""
    if not 2 <= len(payload) <= MAX_PAYLOAD:
        raise BridgeProtocolError(
            f"payload length must be in [2, {MAX_PAYLOAD}], got {len(payload)}"
        )
    crc = crc16_ccitt_false(payload)
    return cobs_encode(payload + struct.pack("<H", crc)) + b"\x00"


class CRCError(BridgeProtocolError):
    """A frame whose CRC does not match its payload."""


def decode_frame(frame: bytes) -> bytes:
    """Payload of one frame given without its 0x00 delimiter; raises on any defect."""
    if len(frame) > MAX_FRAME:
        raise BridgeProtocolError(f"frame of {len(frame)} bytes exceeds {MAX_FRAME}", "long")
    raw = cobs_decode(frame)
    if len(raw) < 4:
        raise BridgeProtocolError(f"frame too short ({len(raw)} decoded bytes, need >= 4)", "short")
    payload, (crc,) = raw[:-2], struct.unpack("<H", raw[-2:])
    if crc16_ccitt_false(payload) != crc:
        raise CRCError(
            f"CRC mismatch: got 0x{crc:04X}, computed 0x{crc16_ccitt_false(payload):04X}", "crc"
        )
    return payload


# ---------------------------------------------------------------- messages
def _rad_to_mrad(value: float, name: str) -> int:
    if value != value or value in (float("inf"), float("-inf")):
        raise BridgeProtocolError(f"{name} must be finite, got {value}")
    milli = round(value * 1000.0)
    if not -32767 <= milli <= 32767:
        raise BridgeProtocolError(f"{name} must be in [-32.767, 32.767] rad/s, got {value}")
    return int(milli)


@dataclass(frozen=True)
class Message:
    """Base of the eight message kinds; ``seq`` is a wrapping 8-bit sequence number."""

    seq: int
    TYPE: ClassVar[int] = 0
    NAME: ClassVar[str] = ""
    FORMAT: ClassVar[str] = ""
    FIELDS: ClassVar[tuple[str, ...]] = ()

    def values(self) -> tuple[int, ...]:
        return tuple(getattr(self, f) for f in self.FIELDS)

    def to_text(self) -> str:
        """Canonical text form shared with the C test harness, e.g. ``STOP seq=3``."""
        return " ".join(
            [self.NAME, f"seq={self.seq}"] + [f"{f}={getattr(self, f)}" for f in self.FIELDS]
        )


@dataclass(frozen=True)
class Hello(Message):
    """Host asks which firmware it talks to."""

    version: int = PROTOCOL_VERSION
    TYPE: ClassVar[int] = 0x01
    NAME: ClassVar[str] = "HELLO"
    FORMAT: ClassVar[str] = "<B"
    FIELDS: ClassVar[tuple[str, ...]] = ("version",)


@dataclass(frozen=True)
class HelloReply(Message):
    """Firmware identifies itself: protocol version, PID rate [Hz], encoder counts/rev,
    the longest lease it grants [ms] and the slew limit of its references [rad/s^2]."""

    version: int = PROTOCOL_VERSION
    control_rate: int = 100  # [Hz]
    counts_per_rev: int = 360  # [counts]
    max_ttl: int = 500  # [ms]
    accel_limit: int = 100  # [rad/s^2]
    TYPE: ClassVar[int] = 0x81
    NAME: ClassVar[str] = "HELLO_REPLY"
    FORMAT: ClassVar[str] = "<BHHHH"
    FIELDS: ClassVar[tuple[str, ...]] = (
        "version",
        "control_rate",
        "counts_per_rev",
        "max_ttl",
        "accel_limit",
    )


@dataclass(frozen=True)
class SetRefs(Message):
    """Wheel speed references [mrad/s] valid for ``ttl`` [ms]; wheel 1 right, 2 left."""

    w1_mrad: int = 0  # [mrad/s]
    w2_mrad: int = 0  # [mrad/s]
    ttl: int = 0  # [ms]
    TYPE: ClassVar[int] = 0x02
    NAME: ClassVar[str] = "SET_REFS"
    FORMAT: ClassVar[str] = "<hhH"
    FIELDS: ClassVar[tuple[str, ...]] = ("w1_mrad", "w2_mrad", "ttl")

    @classmethod
    def from_rad_s(cls, seq: int, w1: float, w2: float, ttl_s: float) -> SetRefs:
        """Build from wheel speeds [rad/s] and a lease time [s]."""
        ttl = round(ttl_s * 1000.0)
        if not 0 < ttl <= 0xFFFF:
            raise BridgeProtocolError(f"ttl must be in (0, 65.535] s, got {ttl_s}")
        return cls(seq, _rad_to_mrad(w1, "w1"), _rad_to_mrad(w2, "w2"), int(ttl))

    @property
    def w1(self) -> float:
        """Right wheel reference [rad/s]."""
        return self.w1_mrad / 1000.0

    @property
    def w2(self) -> float:
        """Left wheel reference [rad/s]."""
        return self.w2_mrad / 1000.0


@dataclass(frozen=True)
class Stop(Message):
    """Zero both references now."""

    TYPE: ClassVar[int] = 0x03
    NAME: ClassVar[str] = "STOP"
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class GetState(Message):
    """Read the firmware's state (answered by a STATE); changes nothing."""

    TYPE: ClassVar[int] = 0x04
    NAME: ClassVar[str] = "GET_STATE"
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class EStop(Message):
    """Latch the emergency stop: refs zero, SET_REFS refused until a :class:`Release`."""

    TYPE: ClassVar[int] = 0x05
    NAME: ClassVar[str] = "ESTOP"
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class Release(Message):
    """Release a latched emergency stop (refused while the e-stop pin is active)."""

    TYPE: ClassVar[int] = 0x06
    NAME: ClassVar[str] = "RELEASE"
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class State(Message):
    """Firmware state: tachos [counts], measured speeds [mrad/s], flags, echoed seq."""

    tacho1: int = 0  # [counts] right wheel encoder
    tacho2: int = 0  # [counts] left wheel encoder
    speed1_mrad: int = 0  # [mrad/s] measured right wheel speed
    speed2_mrad: int = 0  # [mrad/s] measured left wheel speed
    flags: int = 0  # FLAG_* bits
    echo_seq: int = 0  # seq of the request this STATE answers
    time_ms: int = 0  # [ms] firmware clock, wraps at 2^32
    crc_errors: int = 0  # frames dropped by the firmware for a bad CRC, wraps at 2^16
    TYPE: ClassVar[int] = 0x83
    NAME: ClassVar[str] = "STATE"
    FORMAT: ClassVar[str] = "<iihhBBIH"
    FIELDS: ClassVar[tuple[str, ...]] = (
        "tacho1",
        "tacho2",
        "speed1_mrad",
        "speed2_mrad",
        "flags",
        "echo_seq",
        "time_ms",
        "crc_errors",
    )

    @property
    def speed1(self) -> float:
        """Measured right wheel speed [rad/s]."""
        return self.speed1_mrad / 1000.0

    @property
    def speed2(self) -> float:
        """Measured left wheel speed [rad/s]."""
        return self.speed2_mrad / 1000.0


MESSAGE_TYPES: dict[int, type[Message]] = {
    cls.TYPE: cls for cls in (Hello, HelloReply, SetRefs, Stop, GetState, EStop, Release, State)
}
_BY_NAME: dict[str, type[Message]] = {cls.NAME: cls for cls in MESSAGE_TYPES.values()}


def encode_message(msg: Message) -> bytes:
    """The payload (type, seq, body) of a message."""
    if not 0 <= msg.seq <= 255:
        raise BridgeProtocolError(f"seq must be in [0, 255], got {msg.seq}")
    try:
        body = struct.pack(msg.FORMAT, *msg.values())
    except struct.error as exc:
        raise BridgeProtocolError(f"{msg.NAME}: a field is out of range ({exc})") from exc
    return bytes([msg.TYPE, msg.seq]) + body


def parse_message(payload: bytes) -> Message:
    """Decode a payload; unknown types and wrong lengths raise :class:`BridgeProtocolError`."""
    if len(payload) < 2:
        raise BridgeProtocolError("payload shorter than its two header bytes", "short")
    cls = MESSAGE_TYPES.get(payload[0])
    if cls is None:
        raise BridgeProtocolError(f"unknown message type 0x{payload[0]:02X}", "type")
    size = struct.calcsize(cls.FORMAT)
    if len(payload) != 2 + size:
        raise BridgeProtocolError(
            f"{cls.NAME} body must be {size} bytes, got {len(payload) - 2}", "length"
        )
    values = struct.unpack(cls.FORMAT, payload[2:])
    return cls(payload[1], *values)


def message_from_text(text: str) -> Message:
    """Inverse of :meth:`Message.to_text`."""
    name, *pairs = text.split()
    cls = _BY_NAME.get(name)
    if cls is None:
        raise BridgeProtocolError(f"unknown message name {name!r}; allowed: {sorted(_BY_NAME)}")
    kv = dict(pair.split("=", 1) for pair in pairs)
    return cls(**{k: int(v) for k, v in kv.items()})


def decode(frame: bytes) -> Message:
    """The message in one frame given without its delimiter (raises on any defect)."""
    return parse_message(decode_frame(frame))


def encode(msg: Message) -> bytes:
    """A message as a complete frame, delimiter included."""
    return encode_frame(encode_message(msg))


class FrameDecoder:
    """Stream decoder: bytes in, messages out, every defect counted, never raising.

    Counters: ``crc_errors`` (CRC mismatch), ``framing_errors`` (bad COBS, too long,
    too short), ``malformed`` (valid frame, unknown type or wrong body length),
    ``frames`` (messages returned).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.frames = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.malformed = 0

    @property
    def errors(self) -> int:
        """All rejected frames."""
        return self.crc_errors + self.framing_errors + self.malformed

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        for byte in data:
            if byte != 0:
                if len(self._buf) >= MAX_FRAME:
                    self._overflow = True  # keep dropping until the next delimiter
                else:
                    self._buf.append(byte)
                continue
            frame, overflow = bytes(self._buf), self._overflow
            self._buf.clear()
            self._overflow = False
            if not frame and not overflow:
                continue  # back-to-back delimiters are legal padding
            if overflow:
                self.framing_errors += 1
                continue
            try:
                payload = decode_frame(frame)
            except CRCError:
                self.crc_errors += 1
                continue
            except BridgeProtocolError:
                self.framing_errors += 1
                continue
            try:
                out.append(parse_message(payload))
            except BridgeProtocolError:
                self.malformed += 1
                continue
            self.frames += 1
        return out

    def reset(self) -> None:
        """Drop a partial frame (e.g. after the port was reopened)."""
        self._buf.clear()
        self._overflow = False
