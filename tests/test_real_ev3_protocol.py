"""Byte-exact EV3 direct commands against published logs.

Reference logs: ChristophGaukel/ev3-python3 (the ev3_dc project),
``docs/source/examples_motor.rst`` ("Unlimited Motor Movements", "task_move_steady")
and ``docs/source/examples_ev3.rst`` ("The art of doing nothing", touch sensor).
"""

from __future__ import annotations

import random

import pytest

from vpf_gym.real import ev3_protocol as ev3


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace("|", "").replace(":", ""))


def test_time_speed_and_start_match_ev3_dc_log() -> None:
    # examples_motor.rst, "Unlimited Motor Movements", first command:
    # 0x|15:00|2C:00|80|00:00|AF:00:02:0A:81:64:83:FF:FF:FF:7F:00:00:A6:00:02|
    ops = ev3.op_output_time_speed("B", 10, 100, 2**31 - 1, 0, brake=False) + ev3.op_output_start(
        "B"
    )
    msg = ev3.direct_command(ops, counter=0x2C, reply=False)
    assert msg == hx("15:00|2C:00|80|00:00|AF:00:02:0A:81:64:83:FF:FF:FF:7F:00:00:A6:00:02")


def test_negative_short_constant_matches_log() -> None:
    # examples_motor.rst: ...|2D:00|80|00:00|AF:00:02:36:81:64:... (speed -10 as LC0 0x36)
    ops = ev3.op_output_time_speed("B", -10, 100, 2**31 - 1, 0, brake=False) + ev3.op_output_start(
        "B"
    )
    assert ev3.direct_command(ops, 0x2D, reply=False) == hx(
        "15:00|2D:00|80|00:00|AF:00:02:36:81:64:83:FF:FF:FF:7F:00:00:A6:00:02"
    )


def test_stop_matches_log() -> None:
    # examples_motor.rst: Sent 0x|09:00|2E:00|80|00:00|A3:00:02:00|
    assert ev3.direct_command(ev3.op_output_stop("B", brake=False), 0x2E, reply=False) == hx(
        "09:00|2E:00|80|00:00|A3:00:02:00"
    )
    # with reply requested: Sent 0x|09:00|39:00|00|00:00|A3:00:02:00|, Recv 0x|03:00|39:00|02|
    assert ev3.direct_command(ev3.op_output_stop("B", brake=False), 0x39) == hx(
        "09:00|39:00|00|00:00|A3:00:02:00"
    )
    rep = ev3.parse_direct_reply(hx("03:00|39:00|02"))
    assert rep == ev3.DirectReply(0x39, True, b"")


def test_tacho_read_as_sensor_matches_log() -> None:
    # examples_motor.rst: Sent 0x|0D:00|2F:00|00|04:00|99:1D:00:11:08:00:01:60|
    #                     Recv 0x|07:00|2F:00|02|00:00:60:41|  -> 14 degrees
    ops = ev3.op_input_device_ready_si(ev3.motor_sensor_port("B"), 0, device_type=8, mode=0)
    assert ev3.direct_command(ops, 0x2F, global_bytes=4) == hx(
        "0D:00|2F:00|00|04:00|99:1D:00:11:08:00:01:60"
    )
    rep = ev3.parse_direct_reply(hx("07:00|2F:00|02|00:00:60:41"))
    assert rep.counter == 0x2F and rep.ok
    assert rep.float32(0) == 14.0


def test_nop_and_memory_header_with_locals() -> None:
    # examples_ev3.rst: Sent 0x|06:00|2A:00|00|00:00|01|, Recv 0x|03:00|2A:00|02|
    assert ev3.direct_command(bytes([ev3.OP_NOP]), 0x2A) == hx("06:00|2A:00|00|00:00|01")
    # examples_motor.rst header 0x|01:04| = 1 global byte, 1 local byte
    assert ev3.memory_header(1, 1) == hx("01:04")
    cmd = ev3.parse_direct_command(
        hx("18:00|2A:00|00|01:04|99:05:00:11:60:40:A2:00:02:B2:00:02:A5:00:02:0A:A6:00:02")
    )
    assert (cmd.counter, cmd.reply, cmd.global_bytes, cmd.local_bytes) == (0x2A, True, 1, 1)
    assert cmd.ops.endswith(
        ev3.op_output_clr_count("B") + ev3.op_output_speed("B", 10) + ev3.op_output_start("B")
    )


def test_two_values_reply_parses_int_and_float() -> None:
    # Gaukel's lesson (ports A and D): Recv 0x|0B:00|2A:00|02|00:80:6C:C4:54:04:00:00|
    rep = ev3.parse_direct_reply(hx("0B:00|2A:00|02|00:80:6C:C4:54:04:00:00"))
    assert rep.float32(0) == -946.0 and rep.int32(4) == 1108


def test_lcs_and_get_count() -> None:
    # Lesson 2 (brick name "myEV3"): ...|D4|08|84:6D:79:45:56:33:00|
    assert ev3.LCS("myEV3") == hx("84:6D:79:45:56:33:00")
    # opOUTPUT_GET_COUNT LAYER NO *STEPS: the port is a number (C -> 2), not a bit field
    assert ev3.op_output_get_count("C", 4) == hx("B3:00:02:64")


@pytest.mark.parametrize(
    ("value", "encoded"),
    [
        (0, "00"),
        (31, "1F"),
        (-1, "3F"),
        (-32, "20"),
        (32, "81:20"),
        (-33, "81:DF"),
        (127, "81:7F"),
        (128, "82:80:00"),
        (-32768, "82:00:80"),
        (40000, "83:40:9C:00:00"),
    ],
)
def test_lcx_boundaries(value: int, encoded: str) -> None:
    assert ev3.LCX(value) == hx(encoded)


def test_bad_values_name_the_problem() -> None:
    with pytest.raises(ev3.EV3ProtocolError, match="LC0 value must be in"):
        ev3.LC0(32)
    with pytest.raises(ev3.EV3ProtocolError, match="unknown EV3 output port 'E'"):
        ev3.ports_mask("E")
    with pytest.raises(ev3.EV3ProtocolError, match="speed"):
        ev3.op_output_time_speed("B", 101, 0, 100, 0, True)
    with pytest.raises(ev3.EV3ProtocolError, match="length field"):
        ev3.parse_direct_reply(hx("05:00|2A:00|02"))


def test_reader_splits_merged_and_split_replies() -> None:
    a = ev3.direct_reply(1, b"\x01\x02\x03\x04")
    b = ev3.direct_reply(2, b"")
    stream = a + b
    reader = ev3.ReplyReader()
    got = []
    for i in range(len(stream)):  # byte by byte
        got += reader.feed_replies(stream[i : i + 1])
    assert [r.counter for r in got] == [1, 2]
    assert [r.counter for r in ev3.ReplyReader().feed_replies(stream)] == [1, 2]


def test_reader_fuzz_never_raises_and_resyncs() -> None:
    rng = random.Random(7)
    reader = ev3.ReplyReader()
    for _ in range(300):
        reader.feed_replies(bytes(rng.randrange(256) for _ in range(rng.randrange(40))))
    reader.clear()
    good = ev3.direct_reply(0x1234, b"\x00\x00\x60\x41")
    assert reader.feed_replies(good)[0].counter == 0x1234


def test_speed_percent_saturates_and_rounds() -> None:
    assert ev3.speed_percent(0.0, 1050.0) == 0
    assert ev3.speed_percent(100.0, 1050.0) == 100
    assert ev3.speed_percent(-100.0, 1050.0) == -100
    # 1050 deg/s * 0.1 = 105 deg/s = 1.8326 rad/s -> 10 %
    assert ev3.speed_percent(1.8326, 1050.0) == 10
