"""The Python side of the bridge protocol against the shared vectors, plus fuzzing."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.testing.bridge_core import BridgeCore, Measurement

VECTORS = json.loads(
    (Path(__file__).parents[1] / "firmware" / "test_vectors.json").read_text(encoding="utf-8")
)


def test_crc_standard_check_value() -> None:
    # the catalogued check value of CRC-16/CCITT-FALSE
    assert bp.crc16_ccitt_false(b"123456789") == 0x29B1
    for v in VECTORS["crc"]:
        assert f"{bp.crc16_ccitt_false(bytes.fromhex(v['data'])):04x}" == v["crc"]


@pytest.mark.parametrize(
    ("raw", "encoded"),
    [
        # Cheshire & Baker examples as tabulated on Wikipedia's COBS page (delimiter dropped)
        ("00", "0101"),
        ("0000", "010101"),
        ("11220033", "0311220233"),
        ("11223344", "0511223344"),
        ("11000000", "0211010101"),
    ],
)
def test_cobs_published_examples(raw: str, encoded: str) -> None:
    assert bp.cobs_encode(bytes.fromhex(raw)).hex() == encoded
    assert bp.cobs_decode(bytes.fromhex(encoded)).hex() == raw


def test_cobs_long_blocks() -> None:
    run = bytes(range(1, 255))  # 254 non-zero bytes: one full block, no empty block after
    assert bp.cobs_encode(run) == b"\xff" + run
    assert bp.cobs_encode(bytes(range(1, 256))) == b"\xff" + run + b"\x02\xff"
    for v in VECTORS["cobs"]:
        raw = bytes.fromhex(v["raw"])
        assert bp.cobs_encode(raw).hex() == v["encoded"]
        assert bp.cobs_decode(bytes.fromhex(v["encoded"])) == raw


def test_messages_match_vectors_and_round_trip() -> None:
    for v in VECTORS["messages"]:
        msg = bp.message_from_text(v["text"])
        assert msg.to_text() == v["text"]
        assert bp.encode_message(msg).hex() == v["payload"]
        wire = bp.encode(msg)
        assert wire.hex() == v["wire"]
        assert wire.count(0) == 1 and wire[-1] == 0
        assert bp.decode(wire[:-1]) == msg


def test_bad_frames_are_classified() -> None:
    for v in VECTORS["bad_frames"]:
        with pytest.raises(bp.BridgeProtocolError) as info:
            bp.decode(bytes.fromhex(v["frame"]))
        assert info.value.code == v["error"], v


def test_set_refs_units_and_limits() -> None:
    msg = bp.SetRefs.from_rad_s(1, 3.5714, -2.0, 0.3)
    assert (msg.w1_mrad, msg.w2_mrad, msg.ttl) == (3571, -2000, 300)
    assert msg.w1 == pytest.approx(3.571)
    with pytest.raises(bp.BridgeProtocolError, match="w1 must be in"):
        bp.SetRefs.from_rad_s(1, 40.0, 0.0, 0.3)
    with pytest.raises(bp.BridgeProtocolError, match="w2 must be finite"):
        bp.SetRefs.from_rad_s(1, 0.0, float("nan"), 0.3)
    with pytest.raises(bp.BridgeProtocolError, match="ttl"):
        bp.SetRefs.from_rad_s(1, 0.0, 0.0, 0.0)
    with pytest.raises(bp.BridgeProtocolError, match="seq"):
        bp.encode(bp.Stop(256))


def test_stream_decoder_split_merged_and_garbage() -> None:
    msgs = [bp.SetRefs(i, 10 * i, -10 * i, 100) for i in range(20)]
    stream = b"".join(bp.encode(m) for m in msgs)
    rng = random.Random(3)
    dec = bp.FrameDecoder()
    got: list[bp.Message] = []
    i = 0
    while i < len(stream):  # random split points, frames merged across chunks
        n = rng.randrange(1, 9)
        got += dec.feed(stream[i : i + n])
        i += n
    assert got == msgs and dec.errors == 0
    # garbage between frames costs at most the frame it lands in
    dec = bp.FrameDecoder()
    noisy = bp.encode(msgs[1]) + b"\x13\x37\xff" + bp.encode(msgs[2]) + bp.encode(msgs[3])
    assert dec.feed(noisy) == [msgs[1], msgs[3]]
    assert dec.errors == 1


def test_decoder_fuzz_never_raises_and_counts() -> None:
    rng = random.Random(11)
    dec = bp.FrameDecoder()
    for _ in range(2000):
        dec.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(60))))
    dec.feed(b"\x00")
    # truncations of a valid frame are all rejected, never mis-decoded
    wire = bp.encode(bp.State(1, 5, 6, 7, 8, 0, 1, 9, 0))
    for cut in range(1, len(wire) - 1):
        dec2 = bp.FrameDecoder()
        assert dec2.feed(wire[:cut] + b"\x00") == []
        assert dec2.errors == 1
    # every single-bit flip of this frame is rejected (by COBS or the CRC)
    for pos in range(len(wire) - 1):
        for bit in range(8):
            bad = bytearray(wire)
            bad[pos] ^= 1 << bit
            assert bp.FrameDecoder().feed(bytes(bad)) == [], (pos, bit)
    assert dec.feed(wire) == [bp.decode(wire[:-1])]


def test_core_session_python() -> None:
    core = BridgeCore()  # the sketch's constants, as bridge_host.c
    meas = Measurement()
    for step in VECTORS["core_session"]:
        words = step["cmd"].split()
        if words[0] == "feed":
            outs = core.feed(bytes.fromhex(words[2]), int(words[1]), meas)
            lines = [f"OUT {o.hex()}" for o in outs] + ["END"]
        elif words[0] == "tick":
            expired = core.tick(int(words[1]), words[2:] == ["1"])
            lines = [f"REFS {core.ref1_mrad} {core.ref2_mrad} {core.flags} {int(expired)}"]
        elif words[0] == "wdt":
            lines = [f"WDT {int(core.watchdog_ok(int(words[1])))}"]
        elif words[0] == "boot_wdt":
            core.note_watchdog_reset()
            lines = ["OK"]
        else:
            meas = Measurement(*map(int, words[1:]))
            lines = ["OK"]
        assert lines == step["out"], step["cmd"]


def test_core_reports_a_watchdog_trip_once() -> None:
    # FLAG_WATCHDOG must reach the host: it is reported in the next STATE (whichever
    # request that answers) and then cleared, so each trip shows up exactly once.
    core = BridgeCore(100, 360, 15000)
    meas = Measurement()
    dec = bp.FrameDecoder()

    def flags(msg: bp.Message, ms: int) -> int:
        (state,) = dec.feed(b"".join(core.feed(bp.encode(msg), ms, meas)))
        assert isinstance(state, bp.State) and state.echo_seq == msg.seq
        return state.flags

    assert not flags(bp.SetRefs(1, 100, 100, 50), 0) & bp.FLAG_WATCHDOG
    assert core.tick(51)  # the lease expired
    assert flags(bp.SetRefs(2, 100, 100, 50), 60) & bp.FLAG_WATCHDOG
    assert not flags(bp.SetRefs(3, 100, 100, 50), 70) & bp.FLAG_WATCHDOG
    assert core.tick(121)
    assert flags(bp.Stop(4), 130) & bp.FLAG_WATCHDOG  # a STOP's reply reports it too
    assert not flags(bp.Stop(5), 140) & bp.FLAG_WATCHDOG
    assert not flags(bp.SetRefs(6, 100, 100, 50), 150) & bp.FLAG_WATCHDOG


def test_vectors_cover_the_watchdog_report() -> None:
    # the shared session holds a STATE that reports a trip (so the C core is held to it)
    reported = []
    for step in VECTORS["core_session"]:
        for line in step["out"]:
            if line.startswith("OUT "):
                (msg,) = bp.FrameDecoder().feed(bytes.fromhex(line[4:]))
                if isinstance(msg, bp.State) and msg.flags & bp.FLAG_WATCHDOG:
                    reported.append(msg.echo_seq)
    assert reported


def test_replies_survive_garbage_before_them() -> None:
    # The firmware's replies lead with a 0x00: garbage bytes the line adds before a
    # reply end there as one bad frame, the reply itself decodes. Without it, the garbage
    # and the reply were one frame, lost (19,928 of 20,000 in the run).
    rng = random.Random(22)
    core, meas = BridgeCore(), Measurement(5, -5, 100, -100)
    decoder = bp.FrameDecoder()
    got = 0
    for i in range(2000):
        (reply,) = core.feed(bp.encode(bp.GetState(i & 0xFF)), i, meas)
        garbage = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9)))
        msgs = decoder.feed(garbage + reply)
        got += sum(isinstance(m, bp.State) and m.echo_seq == i & 0xFF for m in msgs)
    assert got == 2000
