"""The simulated EV3 brick and bridge firmware: protocol behaviour, watchdogs, threads."""

from __future__ import annotations

import os
import threading
import time

import pytest
import serial

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real import ev3_protocol as ev3
from vpf_gym.real.devices import Faults, SimBridgeFirmware, SimEV3Brick


def _exchange(
    port: serial.SerialBase, data: bytes, want: int, timeout: float = 0.5, frame: bool = False
) -> bytes:
    """Write, then read ``want`` bytes (or up to a 0x00 delimiter if ``frame``)."""
    port.write(data)
    out = b""
    deadline = time.monotonic() + timeout
    while len(out) < want and time.monotonic() < deadline:
        out += port.read(1 if frame else want - len(out))
        if frame and out.endswith(b"\x00"):
            break
    return out


def test_ev3_brick_runs_a_timed_command_then_brakes() -> None:
    with SimEV3Brick() as brick:
        port = serial.serial_for_url(brick.url, timeout=0.05)
        ops = ev3.op_output_time_speed("BC", 30, 0, 200, 0, brake=True)
        port.write(ev3.direct_command(ops, 1, reply=False))
        time.sleep(0.1)
        snap = brick.drive.snapshot()
        assert snap.ref1 == pytest.approx(snap.ref2) and snap.ref1 > 5.0  # 30 % of 1050 deg/s
        time.sleep(0.25)  # past the 200 ms run time: the brick stopped the motors itself
        assert brick.drive.snapshot().ref1 == 0.0
        assert len(brick.stop_events) == 1
        assert brick.stop_events[0].stop_latency == pytest.approx(0.2, abs=0.05)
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
        assert fw.drive.snapshot().ref1 == pytest.approx(2.0)
        time.sleep(0.25)
        assert fw.drive.snapshot().ref1 == 0.0 and fw.core.flags & bp.FLAG_WATCHDOG
        assert fw.stop_events[0].stop_latency == pytest.approx(0.15, abs=0.05)
        bad = bytearray(bp.encode(bp.Stop(4)))
        bad[2] ^= 0x10
        assert _exchange(port, bytes(bad), 1, timeout=0.1) == b""  # dropped, not answered
        assert fw.core.crc_errors == 1
        port.close()


def test_faults_are_injected_and_counted() -> None:
    faults = Faults(garbage_prob=1.0, split=True)
    with SimBridgeFirmware(faults=faults, seed=1) as fw:
        port = serial.serial_for_url(fw.url, timeout=0.05)
        wire = _exchange(port, bp.encode(bp.Stop(9)), 40, timeout=0.3)
        dec = bp.FrameDecoder()
        msgs = dec.feed(wire)
        # the garbage lands in front of the frame (no delimiter between): the frame is lost
        assert msgs == [] or msgs[0].seq == 9
        assert fw.injected["garbage"] == 1 and fw.injected["split"] == 1
        faults.garbage_prob, faults.split = 0.0, False
        faults.mute_until = time.monotonic() + 0.2
        assert _exchange(port, bp.encode(bp.Stop(10)), 1, timeout=0.1) == b""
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


def test_bad_transport_name() -> None:
    with pytest.raises(ValueError, match="transport must be 'pty' or 'socket'"):
        SimBridgeFirmware(transport="usb")
