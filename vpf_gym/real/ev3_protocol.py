"""LEGO EV3 direct commands, byte-exact, for the brick's stock firmware.

A direct command is a little-endian framed message (LEGO *EV3 Communication Developer
Kit*, section 4; the *EV3 Firmware Developer Kit* documents the operations)::

    bytes 0-1  length of the rest of the message (uint16 LE)
    bytes 2-3  message counter (uint16 LE), echoed by the reply
    byte  4    command type: DIRECT_COMMAND_REPLY 0x00 or DIRECT_COMMAND_NO_REPLY 0x80
    bytes 5-6  memory header (uint16 LE): global bytes in bits 0-9, local bytes in bits 10-15
    bytes 7-   operations: an opcode byte followed by its encoded parameters

A reply is ``length, counter, type, global memory``, type DIRECT_REPLY 0x02 or
DIRECT_REPLY_ERROR 0x04. Parameters are encoded as

* LC0(v): one byte, constant -32..31 in the low six bits (``0x3F & v``);
* LC1/LC2/LC4(v): 0x81/0x82/0x83 followed by a signed 1/2/4-byte LE integer;
* LCS(s): 0x84, the ASCII string, a terminating zero;
* GV0(i): one byte ``0x60 | i``, a reference to global variable byte offset i < 32
  (GV1: 0xE1 followed by one byte, for offsets up to 255).

The tests check these encodings against command logs published with the ev3_dc
project (ChristophGaukel/ev3-python3, ``docs/source/examples_motor.rst`` and
``examples_ev3.rst``), byte for byte.

Everything here is pure (no I/O): :class:`ReplyReader` turns a byte stream into
:class:`DirectReply` objects by the length prefix, so it works over any transport.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

# ---------------------------------------------------------------- command / reply types
DIRECT_COMMAND_REPLY = 0x00
DIRECT_COMMAND_NO_REPLY = 0x80
DIRECT_REPLY = 0x02
DIRECT_REPLY_ERROR = 0x04

# ---------------------------------------------------------------- opcodes
OP_NOP = 0x01
OP_INPUT_DEVICE = 0x99
OP_INPUT_READ = 0x9A
OP_INPUT_READSI = 0x9D
OP_OUTPUT_RESET = 0xA2
OP_OUTPUT_STOP = 0xA3
OP_OUTPUT_POWER = 0xA4
OP_OUTPUT_SPEED = 0xA5
OP_OUTPUT_START = 0xA6
OP_OUTPUT_POLARITY = 0xA7
OP_OUTPUT_TIME_SPEED = 0xAF
OP_OUTPUT_CLR_COUNT = 0xB2
OP_OUTPUT_GET_COUNT = 0xB3
OP_COM_GET = 0xD3
COM_GET_BRICKNAME = 0x0D  # opCOM_GET sub-code: the brick's name (zero-terminated string)
BRICKNAME_LENGTH = 13  # [bytes] the longest name (12 characters) plus its NUL

# opINPUT_DEVICE sub-codes
INPUT_DEVICE_GET_TYPEMODE = 0x05
INPUT_DEVICE_READY_RAW = 0x1C
INPUT_DEVICE_READY_SI = 0x1D

# Output ports: NOS bit fields for motor operations, NO numbers for GET_COUNT
PORT_BITS = {"A": 0x01, "B": 0x02, "C": 0x04, "D": 0x08}
PORT_NUMBERS = {"A": 0, "B": 1, "C": 2, "D": 3}
MOTOR_AS_SENSOR_OFFSET = 0x10  # opINPUT_* address a motor port X as sensor 16 + NO(X)

EV3_LARGE_MOTOR = 7  # device type of the large tacho motor
MAX_MESSAGE = 1024  # [bytes] the brick's direct command buffer
MAX_GLOBAL = 1019  # [bytes] largest global memory a reply may carry
MAX_LOCAL = 63  # [bytes] largest local memory


class EV3ProtocolError(ValueError):
    """A malformed EV3 message, or a value that cannot be encoded."""


# ---------------------------------------------------------------- parameter encodings
def LC0(value: int) -> bytes:
    """Short constant -32..31 in one byte."""
    _check_int("LC0", value, -32, 31)
    return bytes([value & 0x3F])


def LC1(value: int) -> bytes:
    """Long constant, one signed byte: 0x81 + int8."""
    _check_int("LC1", value, -128, 127)
    return b"\x81" + struct.pack("<b", value)


def LC2(value: int) -> bytes:
    """Long constant, two signed bytes: 0x82 + int16 LE."""
    _check_int("LC2", value, -32768, 32767)
    return b"\x82" + struct.pack("<h", value)


def LC4(value: int) -> bytes:
    """Long constant, four signed bytes: 0x83 + int32 LE."""
    _check_int("LC4", value, -(2**31), 2**31 - 1)
    return b"\x83" + struct.pack("<i", value)


def LCX(value: int) -> bytes:
    """The shortest of LC0/LC1/LC2/LC4 that holds ``value``."""
    if -32 <= value <= 31:
        return LC0(value)
    if -128 <= value <= 127:
        return LC1(value)
    if -32768 <= value <= 32767:
        return LC2(value)
    return LC4(value)


def LCS(text: str) -> bytes:
    """Zero-terminated ASCII string constant: 0x84 + bytes + 0x00."""
    raw = text.encode("ascii")
    if b"\x00" in raw:
        raise EV3ProtocolError("LCS strings cannot contain a NUL character")
    return b"\x84" + raw + b"\x00"


def GV0(index: int) -> bytes:
    """Reference to global-memory byte offset ``index`` (0..31), one byte ``0x60 | index``."""
    _check_int("GV0", index, 0, 31)
    return bytes([0x60 | index])


def GVX(index: int) -> bytes:
    """GV0 for offsets below 32, else GV1 (0xE1 + one byte) for offsets below 256."""
    if index < 32:
        return GV0(index)
    _check_int("GV1", index, 0, 255)
    return bytes([0xE1, index])


def _check_int(name: str, value: int, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise EV3ProtocolError(f"{name} needs an int, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise EV3ProtocolError(f"{name} value must be in [{lo}, {hi}], got {value}")


def ports_mask(ports: str) -> int:
    """NOS bit field of output ports given as letters, e.g. ``"BC"`` -> 0x06."""
    if not ports:
        raise EV3ProtocolError("at least one output port (A-D) is needed")
    mask = 0
    for letter in ports.upper():
        if letter not in PORT_BITS:
            raise EV3ProtocolError(f"unknown EV3 output port {letter!r}; allowed: A, B, C, D")
        mask |= PORT_BITS[letter]
    return mask


def port_number(port: str) -> int:
    """NO number (0..3) of one output port letter."""
    key = port.upper()
    if key not in PORT_NUMBERS:
        raise EV3ProtocolError(f"unknown EV3 output port {port!r}; allowed: A, B, C, D")
    return PORT_NUMBERS[key]


# ---------------------------------------------------------------- operations
def op_output_time_speed(
    ports: str,
    speed: int,
    ramp_up_ms: int,
    run_ms: int,
    ramp_down_ms: int,
    brake: bool,
    layer: int = 0,
) -> bytes:
    """opOUTPUT_TIME_SPEED: regulated speed [-100..100 %] for a time, then stop.

    The brick stops the motors by itself after ``ramp_up + run + ramp_down`` [ms], which
    is what makes a silent host safe: every command is a lease with a time-to-live.
    """
    _check_int("speed", speed, -100, 100)
    for name, value in (
        ("ramp_up_ms", ramp_up_ms),
        ("run_ms", run_ms),
        ("ramp_down_ms", ramp_down_ms),
    ):
        _check_int(name, value, 0, 2**31 - 1)
    return (
        bytes([OP_OUTPUT_TIME_SPEED])
        + LCX(layer)
        + LCX(ports_mask(ports))
        + LCX(speed)
        + LCX(ramp_up_ms)
        + LCX(run_ms)
        + LCX(ramp_down_ms)
        + LCX(int(bool(brake)))
    )


def op_output_speed(ports: str, speed: int, layer: int = 0) -> bytes:
    """opOUTPUT_SPEED: set the regulated speed [-100..100 %] without starting."""
    _check_int("speed", speed, -100, 100)
    return bytes([OP_OUTPUT_SPEED]) + LCX(layer) + LCX(ports_mask(ports)) + LCX(speed)


def op_output_start(ports: str, layer: int = 0) -> bytes:
    """opOUTPUT_START: start the outputs from their present settings."""
    return bytes([OP_OUTPUT_START]) + LCX(layer) + LCX(ports_mask(ports))


def op_output_stop(ports: str, brake: bool, layer: int = 0) -> bytes:
    """opOUTPUT_STOP: stop the outputs, braking (True) or coasting (False)."""
    return bytes([OP_OUTPUT_STOP]) + LCX(layer) + LCX(ports_mask(ports)) + LCX(int(bool(brake)))


def op_output_clr_count(ports: str, layer: int = 0) -> bytes:
    """opOUTPUT_CLR_COUNT: zero the tacho counts used in sensor mode."""
    return bytes([OP_OUTPUT_CLR_COUNT]) + LCX(layer) + LCX(ports_mask(ports))


def op_output_get_count(port: str, global_offset: int, layer: int = 0) -> bytes:
    """opOUTPUT_GET_COUNT: tacho count [deg] of one port (by NO, not bit field) as int32."""
    return bytes([OP_OUTPUT_GET_COUNT]) + LCX(layer) + LCX(port_number(port)) + GVX(global_offset)


def op_com_get_brickname(global_offset: int, length: int = BRICKNAME_LENGTH) -> bytes:
    """opCOM_GET GET_BRICKNAME: the brick's name, zero-terminated, into global memory."""
    return bytes([OP_COM_GET]) + LCX(COM_GET_BRICKNAME) + LCX(length) + GVX(global_offset)


def op_input_device_ready_si(
    sensor_port: int,
    global_offset: int,
    device_type: int = 0,
    mode: int = 0,
    layer: int = 0,
) -> bytes:
    """opINPUT_DEVICE READY_SI: one SI value (float32) of a sensor port.

    A motor port X is read as sensor ``16 + NO(X)``; mode 0 of a tacho motor is degrees.
    ``device_type`` 0 keeps the present type.
    """
    return (
        bytes([OP_INPUT_DEVICE])
        + LCX(INPUT_DEVICE_READY_SI)
        + LCX(layer)
        + LCX(sensor_port)
        + LCX(device_type)
        + LCX(mode)
        + LCX(1)
        + GVX(global_offset)
    )


def op_input_readsi(
    sensor_port: int, global_offset: int, device_type: int = 0, mode: int = 0, layer: int = 0
) -> bytes:
    """opINPUT_READSI: the SI value (float32) of a sensor port, without waiting for ready."""
    return (
        bytes([OP_INPUT_READSI])
        + LCX(layer)
        + LCX(sensor_port)
        + LCX(device_type)
        + LCX(mode)
        + GVX(global_offset)
    )


def motor_sensor_port(port: str) -> int:
    """Sensor number of an output port used as a sensor (A -> 16, ..., D -> 19)."""
    return MOTOR_AS_SENSOR_OFFSET + port_number(port)


# ---------------------------------------------------------------- messages
def memory_header(global_bytes: int, local_bytes: int) -> bytes:
    """The two-byte allocation header: global in bits 0-9, local in bits 10-15 (LE)."""
    _check_int("global_bytes", global_bytes, 0, MAX_GLOBAL)
    _check_int("local_bytes", local_bytes, 0, MAX_LOCAL)
    return struct.pack("<H", global_bytes | (local_bytes << 10))


def direct_command(
    ops: bytes,
    counter: int,
    reply: bool = True,
    global_bytes: int = 0,
    local_bytes: int = 0,
) -> bytes:
    """A complete direct command message (length prefix included)."""
    _check_int("counter", counter, 0, 0xFFFF)
    body = (
        struct.pack("<H", counter)
        + bytes([DIRECT_COMMAND_REPLY if reply else DIRECT_COMMAND_NO_REPLY])
        + memory_header(global_bytes, local_bytes)
        + bytes(ops)
    )
    if len(body) + 2 > MAX_MESSAGE:
        raise EV3ProtocolError(f"direct command of {len(body) + 2} bytes exceeds {MAX_MESSAGE}")
    return struct.pack("<H", len(body)) + body


@dataclass(frozen=True)
class DirectCommand:
    """A parsed direct command (what the brick, or the simulated brick, receives)."""

    counter: int
    reply: bool
    global_bytes: int
    local_bytes: int
    ops: bytes


def parse_direct_command(message: bytes) -> DirectCommand:
    """Parse one complete direct command message (length prefix included)."""
    if len(message) < 7:
        raise EV3ProtocolError(f"direct command too short ({len(message)} bytes, need >= 7)")
    (length,) = struct.unpack_from("<H", message, 0)
    if length != len(message) - 2:
        raise EV3ProtocolError(f"length field {length} does not match {len(message) - 2} bytes")
    counter, ctype, header = struct.unpack_from("<HBH", message, 2)
    if ctype not in (DIRECT_COMMAND_REPLY, DIRECT_COMMAND_NO_REPLY):
        raise EV3ProtocolError(f"not a direct command: type 0x{ctype:02X}")
    return DirectCommand(
        counter, ctype == DIRECT_COMMAND_REPLY, header & 0x3FF, header >> 10, bytes(message[7:])
    )


@dataclass(frozen=True)
class DirectReply:
    """A reply: its counter, whether the brick reported an error, the global memory."""

    counter: int
    ok: bool
    data: bytes = field(default=b"")

    def int32(self, offset: int) -> int:
        """Signed 32-bit LE integer at a global-memory byte offset."""
        return int(struct.unpack_from("<i", self.data, offset)[0])

    def float32(self, offset: int) -> float:
        """32-bit LE float at a global-memory byte offset."""
        return float(struct.unpack_from("<f", self.data, offset)[0])

    def string(self, offset: int, length: int) -> str:
        """The zero-terminated string of at most ``length`` bytes at an offset."""
        raw = self.data[offset : offset + length].split(b"\x00", 1)[0]
        return raw.decode("ascii", errors="replace")


def direct_reply(counter: int, data: bytes = b"", ok: bool = True) -> bytes:
    """Encode a reply (as the brick sends it)."""
    body = struct.pack("<HB", counter, DIRECT_REPLY if ok else DIRECT_REPLY_ERROR) + bytes(data)
    return struct.pack("<H", len(body)) + body


def parse_direct_reply(message: bytes) -> DirectReply:
    """Parse one complete reply message (length prefix included)."""
    if len(message) < 5:
        raise EV3ProtocolError(f"reply too short ({len(message)} bytes, need >= 5)")
    (length,) = struct.unpack_from("<H", message, 0)
    if length != len(message) - 2:
        raise EV3ProtocolError(f"length field {length} does not match {len(message) - 2} bytes")
    counter, rtype = struct.unpack_from("<HB", message, 2)
    if rtype not in (DIRECT_REPLY, DIRECT_REPLY_ERROR):
        raise EV3ProtocolError(f"not a direct reply: type 0x{rtype:02X}")
    return DirectReply(counter, rtype == DIRECT_REPLY, bytes(message[5:]))


class MessageReader:
    """Split a byte stream into length-prefixed EV3 messages.

    The stream has no delimiter and no checksum (the transport is trusted), so a
    length field that cannot be right (< 3 or above the brick's buffer) means the
    reader lost sync; it then drops one byte and tries again, counting the bytes
    discarded in :attr:`discarded`.
    """

    def __init__(self, min_length: int = 3, max_length: int = MAX_MESSAGE) -> None:
        self._buf = bytearray()
        self._min = min_length
        self._max = max_length
        self.discarded = 0  # [bytes] thrown away while resynchronising

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete messages (length prefix included)."""
        self._buf.extend(data)
        out: list[bytes] = []
        while len(self._buf) >= 2:
            (length,) = struct.unpack_from("<H", self._buf, 0)
            if not self._min <= length <= self._max:
                del self._buf[0]
                self.discarded += 1
                continue
            if len(self._buf) < 2 + length:
                break
            out.append(bytes(self._buf[: 2 + length]))
            del self._buf[: 2 + length]
        return out

    def clear(self) -> None:
        """Forget any partial message (after a timeout, the rest is stale)."""
        self.discarded += len(self._buf)
        self._buf.clear()


class ReplyReader(MessageReader):
    """:class:`MessageReader` that parses replies, dropping messages that are not replies."""

    def __init__(self) -> None:
        super().__init__(min_length=3, max_length=MAX_GLOBAL + 3)
        self.malformed = 0  # replies dropped because their type byte is wrong

    def feed_replies(self, data: bytes) -> list[DirectReply]:
        replies = []
        for message in self.feed(data):
            try:
                replies.append(parse_direct_reply(message))
            except EV3ProtocolError:
                self.malformed += 1
        return replies


def speed_percent(wheel_speed: float, deg_per_s_at_full: float) -> int:
    """Convert a wheel speed [rad/s] to the brick's regulated speed [-100..100 %].

    ``deg_per_s_at_full`` [deg/s] is the tacho speed the regulator aims for at 100 %
    (about 1050 deg/s for the large motor; check yours with a calibration run).
    """
    deg_s = wheel_speed * 180.0 / 3.141592653589793
    return int(max(-100, min(100, round(100.0 * deg_s / deg_per_s_at_full))))
