"""The simulated EV3 brick and bridge firmware: protocol behaviour, watchdogs, threads."""

from __future__ import annotations

import math
import os
import random
import struct
import threading
import time

import pytest
import serial

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.testing import Faults, SimBridgeFirmware, SimEV3Brick


def _exchange(
    port: serial.SerialBase, data: bytes, want: int, timeout: float = 0.5, frame: bool = False
) -> bytes:
    """Write, then read ``want`` bytes (or up to a 0x00 delimiter if ``frame``)."""
    port.write(data)
    out = b""
    deadline = time.monotonic() + timeout
    while len(out) < want and time.monotonic() < deadline:
        out += port.read(1 if frame else want - len(out))
        if frame and out.endswith(b"\x00") and out.strip(b"\x00"):
            break  # (replies lead with a 0x00 of their own)
    return out


def test_ev3_brick_runs_a_timed_command_then_brakes() -> None:
    with SimEV3Brick() as brick:
        port = serial.serial_for_url(brick.url, timeout=0.05)
        ops = ev3.op_output_time_speed("BC", 30, 0, 200, 0, brake=True)
        # the reply comes once the brick has applied the command
        assert ev3.parse_direct_reply(_exchange(port, ev3.direct_command(ops, 1), 5)).ok
        snap = brick.drive.snapshot()
        assert snap.ref1 == pytest.approx(snap.ref2) and snap.ref1 > 5.0  # 30 % of 1050 deg/s
        # past the 200 ms run time the brick stops the motors itself, and they brake to rest
        assert brick.wait_until(lambda: len(brick.stop_events) == 1)
        assert brick.drive.snapshot().ref1 == 0.0
        assert brick.stop_events[0].stop_latency == pytest.approx(0.2, abs=0.015)  # device ticks
        assert brick.wait_until(lambda: brick.at_rest_since < math.inf)
        assert brick.at_rest_since - brick.stop_events[0].commanded_stop < 0.3
        port.close()


def test_ev3_brick_answers_tacho_reads_and_errors() -> None:
    with SimEV3Brick() as brick:
        port = serial.serial_for_url(brick.url, timeout=0.05)
        ops = ev3.op_output_get_count("B", 0) + ev3.op_input_device_ready_si(
            ev3.motor_sensor_port("C"), 4
        )
        raw = _exchange(port, ev3.direct_command(ops, 0x2F, global_bytes=8), 13)
        rep = ev3.parse_direct_reply(raw)
        assert rep.counter == 0x2F and rep.ok and rep.int32(0) == 0 and rep.float32(4) == 0.0
        bad = ev3.direct_command(b"\x01\xfe", 0x30)  # opNop then an opcode it does not know
        rep = ev3.parse_direct_reply(_exchange(port, bad, 5))
        assert rep.counter == 0x30 and not rep.ok
        port.close()


def test_bridge_firmware_watchdog_and_bad_frames() -> None:
    with SimBridgeFirmware() as fw:
        port = serial.serial_for_url(fw.url, timeout=0.05)
        wire = _exchange(port, bp.encode(bp.SetRefs.from_rad_s(3, 2.0, -2.0, 0.15)), 40, frame=True)
        state = bp.FrameDecoder().feed(wire)[0]
        assert isinstance(state, bp.State) and state.echo_seq == 3
        assert fw.wait_ticks(3)  # the references slew at 1 rad/s per tick
        assert fw.drive.snapshot().ref1 == pytest.approx(2.0)
        assert fw.wait_until(lambda: len(fw.stop_events) == 1)  # the 150 ms lease expired
        assert fw.drive.snapshot().ref1 == 0.0 and fw.core.flags & bp.FLAG_WATCHDOG
        assert fw.stop_events[0].stop_latency == pytest.approx(0.15, abs=0.015)  # device ticks
        bad = bytearray(bp.encode(bp.Stop(4)))
        bad[2] ^= 0x10
        port.write(bytes(bad))
        assert fw.wait_until(lambda: fw.core.crc_errors == 1)
        fw.wait_ticks(2)  # a reply would have been written by now
        assert port.read(1) == b""  # dropped, not answered
        port.close()


def test_faults_are_injected_and_counted() -> None:
    faults = Faults(garbage_prob=1.0, split=True)
    with SimBridgeFirmware(faults=faults, seed=1) as fw:
        port = serial.serial_for_url(fw.url, timeout=0.05)
        port.write(bp.encode(bp.Stop(9)))
        assert fw.wait_until(lambda: fw.core.stops_accepted == 1)
        # every STATE frame has the same length; the reply is complete once its last
        # bytes are one frame (no zero inside, the delimiter last): garbage comes first
        size = len(bp.encode(bp.State(9)))
        wire, deadline = b"", time.monotonic() + 5.0
        while wire[-size:].find(b"\x00") != size - 1 and time.monotonic() < deadline:
            wire += port.read(64)
        assert len(wire) > size and bp.decode(wire[-size:-1]).seq == 9  # garbage, then it
        msgs = bp.FrameDecoder().feed(wire)
        # the garbage lands in front of the reply, whose leading 0x00 ends it: kept
        assert [m.seq for m in msgs] == [9]
        assert fw.injected["garbage"] == 1 and fw.injected["split"] == 1
        faults.garbage_prob, faults.split = 0.0, False
        faults.mute_until = time.monotonic() + 60.0  # silence: the host is ignored
        stop = bp.encode(bp.Stop(10))
        port.write(stop)
        assert fw.wait_until(lambda: fw.ignored_bytes == len(stop))
        fw.wait_ticks(2)
        assert port.read(1) == b"" and fw.core.stops_accepted == 1
        port.close()


def test_threads_always_join_even_after_unplug() -> None:
    before = threading.active_count()
    for cls in (SimBridgeFirmware, SimEV3Brick):
        for transport in ("pty", "socket"):
            dev = cls(transport=transport)
            path = dev.url
            dev.unplug()
            t0 = time.monotonic()
            dev.close()
            assert time.monotonic() - t0 < 1.0
            if transport == "pty":
                assert not os.path.exists(path) or path.startswith("/dev/pts/")
    assert threading.active_count() <= before


def test_an_unplugged_pty_path_does_not_come_back() -> None:
    # The host retries the path after an unplug: a new pty (of this or any other process)
    # must not appear under it while the device lives, or the host would talk to it.
    with SimBridgeFirmware() as dev:
        dev.unplug()
        # the path goes once the device thread's pending select on the master returns
        assert dev.wait_until(lambda: not os.path.exists(dev.url))
        with SimEV3Brick() as other:
            assert other.url != dev.url
        with pytest.raises(ValueError, match="pty cannot be plugged back"):
            dev.unplug(replug=True)


def test_bad_transport_name() -> None:
    with pytest.raises(ValueError, match="transport must be 'pty' or 'socket'"):
        SimBridgeFirmware(transport="usb")


def _answers(port: serial.SerialBase, commands: list[bytes], timeout: float = 5.0) -> dict:
    """Write the commands in one go; the replies by counter, once all arrived (or timeout)."""
    want = {struct.unpack_from("<H", c, 2)[0] for c in commands}
    port.write(b"".join(commands))
    reader = ev3.ReplyReader()
    got: dict[int, ev3.DirectReply] = {}
    deadline = time.monotonic() + timeout
    while not want <= got.keys() and time.monotonic() < deadline:
        for rep in reader.feed_replies(port.read(4096)):
            got[rep.counter] = rep
    return got


@pytest.mark.parametrize(
    ("ops", "what"),
    [
        (bytes([ev3.OP_OUTPUT_STOP, 0x84, 0xFF, 0x00, 0x06, 0x01]), "LCS not ASCII"),
        (bytes([ev3.OP_OUTPUT_STOP, 0x00, 0x84, 0x41, 0x42]), "LCS without its NUL"),
        (bytes([ev3.OP_OUTPUT_GET_COUNT, 0x00, 0x61, 0x60]), "a port given as a variable"),
        (ev3.op_output_time_speed("B", 10, 0, 100, 0, True)[:4] + b"\x60" * 4, "GV timing"),
    ],
)
def test_ev3_brick_answers_a_malformed_command_with_an_error(ops: bytes, what: str) -> None:
    # A real brick answers DIRECT_REPLY_ERROR; the simulated one's thread used to die
    # (UnicodeDecodeError, ValueError, TypeError) and answer nothing ever after.
    with SimEV3Brick() as brick:
        port = serial.serial_for_url(brick.url, timeout=0.02)
        got = _answers(port, [ev3.direct_command(ops, 0x41, global_bytes=4)])
        assert 0x41 in got and not got[0x41].ok, what
        good = ev3.direct_command(ev3.op_output_get_count("B", 0), 0x42, global_bytes=4)
        got = _answers(port, [good])
        assert 0x42 in got and got[0x42].ok
        port.close()
    assert brick.errors == 1


def _valid_commands() -> list[tuple[bytes, int]]:
    """(ops, global bytes) of the commands the EV3 link sends, and a few neighbours."""
    return [
        (
            ev3.op_output_time_speed("B", 20, 0, 300, 0, True)
            + ev3.op_output_time_speed("C", -45, 0, 300, 0, True)
            + ev3.op_output_get_count("B", 0)
            + ev3.op_output_get_count("C", 4),
            8,
        ),
        (ev3.op_output_stop("B", True) + ev3.op_output_stop("C", True), 0),
        (ev3.op_output_stop("BC", brake=True), 0),
        (
            ev3.op_input_device_ready_si(ev3.motor_sensor_port("B"), 0)
            + ev3.op_input_readsi(ev3.motor_sensor_port("C"), 4),
            8,
        ),
        (
            ev3.op_output_speed("BC", 10)
            + ev3.op_output_start("BC")
            + ev3.op_output_clr_count("B")
            + ev3.op_output_stop("BC", False),
            0,
        ),
    ]


def _mutate(ops: bytes, rng: random.Random) -> bytes:
    b = bytearray(ops)
    for _ in range(rng.randrange(1, 4)):
        kind = rng.randrange(4)
        if kind == 0 and b:  # replace a byte
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif kind == 1:  # insert one
            b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
        elif kind == 2 and b:  # delete one
            del b[rng.randrange(len(b))]
        elif b:  # truncate
            del b[rng.randrange(len(b)) :]
    return bytes(b)


def test_ev3_brick_survives_fuzzed_commands_and_answers_each() -> None:
    # Seeded mutations of valid commands (ops only: the framing -- length, counter,
    # type -- stays valid, so every command must be answered, OK or error).
    rng = random.Random(20240917)
    base = _valid_commands()
    counter = 0
    with SimEV3Brick() as brick:
        port = serial.serial_for_url(brick.url, timeout=0.02)
        oks = errors = 0
        for _ in range(60):  # 60 batches of 25 commands: 1500 mutated commands
            batch = []
            for _ in range(25):
                ops, global_bytes = rng.choice(base)
                counter = (counter + 1) & 0xFFFF
                batch.append(
                    ev3.direct_command(_mutate(ops, rng), counter, global_bytes=global_bytes)
                )
            got = _answers(port, batch)
            assert len(got) == len(batch), "the brick stopped answering"
            oks += sum(r.ok for r in got.values())
            errors += sum(not r.ok for r in got.values())
        # still a working brick afterwards
        final = ev3.direct_command(ev3.op_output_get_count("B", 0), 0xFFF0, global_bytes=4)
        assert _answers(port, [final])[0xFFF0].ok
        port.close()
    assert oks > 100 and errors > 100  # both kinds were exercised
    assert brick.errors == errors
