"""A simulated EV3 brick: LEGO direct commands on two large motors of a simulated robot.

:class:`SimEV3Brick` interprets the direct commands the EV3 link sends (see
:mod:`vpf_gym.real.ev3_protocol`) plus a few neighbours, with the time limit of
``opOUTPUT_TIME_SPEED``: a motor whose run time is over brakes by itself. A command it
cannot execute is answered with DIRECT_REPLY_ERROR, as the brick does. The motors' speed
regulator is the robot's wheel PID (:class:`~vpf_gym.real.sim_robot.SimDrive`).
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass

from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.testing.devices import SimDevice

logger = logging.getLogger(__name__)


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
        name: str = "EV3",
        **kwargs: object,
    ) -> None:
        self.name = name  # what opCOM_GET GET_BRICKNAME answers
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
                    self._host_stop(now)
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
            elif op == ev3.OP_COM_GET:
                sub, i = self._param(ops, i)
                if sub != ev3.COM_GET_BRICKNAME:
                    raise ev3.EV3ProtocolError(f"opCOM_GET sub-code {sub} not simulated")
                (length, ref), i = self._params(ops, i, 2)
                if not (isinstance(ref, tuple) and ref[0] == "GV"):
                    raise ev3.EV3ProtocolError("result must go to a global variable")
                raw = self.name.encode("ascii")[: int(length) - 1] + b"\x00"  # type: ignore[call-overload]
                start = int(ref[1])  # type: ignore[call-overload]
                if start + len(raw) > len(memory):
                    raise ev3.EV3ProtocolError("the name does not fit the global memory")
                memory[start : start + len(raw)] = raw
            elif op == ev3.OP_INPUT_READSI:
                (_, no, _type, _mode, ref), i = self._params(ops, i, 5)
                self._store(memory, ref, "<f", self._sensor(int(no)))  # type: ignore[call-overload]
            else:
                raise ev3.EV3ProtocolError(f"opcode 0x{op:02X} not simulated")

    def _sensor(self, no: int) -> float:
        if 16 <= no <= 19:
            return float(round(self._degrees("ABCD"[no - 16])))
        return 0.0  # nothing plugged into the sensor ports
