"""Regenerate firmware/test_vectors.json from the Python protocol implementation.

Run only when the protocol changes on purpose (``python3 firmware/make_test_vectors.py``);
the tests then hold both the Python side and the C core to the file. Seeded: the file
is the same on every run.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.testing.bridge_core import BridgeCore, Measurement


def main() -> None:
    rng = random.Random(20240601)
    crc = [
        {"data": d.hex(), "crc": f"{bp.crc16_ccitt_false(d):04x}"}
        for d in [b"", b"123456789", b"\x00", b"\xff", bytes(range(32))]
        + [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))) for _ in range(6)]
    ]
    raws = [
        b"\x00",
        b"\x00\x00",
        bytes.fromhex("11220033"),
        bytes.fromhex("11223344"),
        bytes.fromhex("11000000"),
        bytes(range(1, 255)),
        bytes(range(0, 255)),
        bytes(range(1, 256)),
        bytes(range(2, 256)) + b"\x00",
        b"\x01" * 300,
    ]
    raws += [
        bytes(rng.choice([0, rng.randrange(256)]) for _ in range(rng.randrange(1, 60)))
        for _ in range(6)
    ]
    cobs = [{"raw": r.hex(), "encoded": bp.cobs_encode(r).hex()} for r in raws]
    msgs: list[bp.Message] = [
        bp.Hello(0),
        bp.Hello(255, 7),
        bp.HelloReply(1, 2, 100, 360, 500, 100),
        bp.GetState(3),
        bp.EStop(4),
        bp.Release(250),
        bp.SetRefs(5, 1500, -1500, 300),
        bp.SetRefs(6, 32767, -32768, 65535),
        bp.SetRefs(0, 0, 0, 0),
        bp.SetRefs.from_rad_s(7, 3.5714, 3.5714, 0.3),
        bp.Stop(9),
        bp.State(
            9,
            -123456,
            2**31 - 1,
            -32768,
            32767,
            bp.FLAG_WATCHDOG | bp.FLAG_STOPPED,
            9,
            2**32 - 1,
            65535,
        ),
        bp.State(0, 0, 0, 0, 0, 0, 0, 0, 0),
    ]
    messages = [
        {"text": m.to_text(), "payload": bp.encode_message(m).hex(), "wire": bp.encode(m).hex()}
        for m in msgs
    ]
    good = bp.encode(bp.SetRefs(5, 1500, -1500, 300))[:-1]
    flipped = bytearray(good)
    flipped[3] ^= 0x01
    bad = [
        (bytes(flipped), "crc"),
        (good[:-2], "cobs"),  # the last COBS block now runs past the end
        (b"\x05\x11\x00\x33\x44", "cobs"),
        (b"\x09\x01\x02", "cobs"),
        (b"\x02\x01", "short"),
        (b"\x01" * (bp.MAX_FRAME + 1), "long"),
        (bp.encode_frame(b"\x42\x00\x00\x00")[:-1], "type"),
        (bp.encode_frame(b"\x02\x01\x00\x00")[:-1], "length"),
    ]
    bad_frames = [{"frame": f.hex(), "error": e} for f, e in bad]
    # a firmware session: each step is a command and the lines the core must print
    core = BridgeCore()  # the sketch's constants, as bridge_host.c
    meas = Measurement()
    session: list[dict[str, object]] = []

    def feed(ms: int, data: bytes) -> None:
        outs = core.feed(data, ms, meas)
        session.append(
            {"cmd": f"feed {ms} {data.hex()}", "out": [f"OUT {o.hex()}" for o in outs] + ["END"]}
        )

    def tick(ms: int, pin: int = 0) -> None:
        expired = core.tick(ms, bool(pin))
        session.append(
            {
                "cmd": f"tick {ms} {pin}",
                "out": [f"REFS {core.ref1_mrad} {core.ref2_mrad} {core.flags} {int(expired)}"],
            }
        )

    def measure(t1: int, t2: int, s1: int, s2: int) -> None:
        meas.tacho1, meas.tacho2, meas.speed1_mrad, meas.speed2_mrad = t1, t2, s1, s2
        session.append({"cmd": f"measure {t1} {t2} {s1} {s2}", "out": ["OK"]})

    def wdt(ms: int) -> None:
        session.append({"cmd": f"wdt {ms}", "out": [f"WDT {int(core.watchdog_ok(ms))}"]})

    def boot_wdt() -> None:
        core.note_watchdog_reset()
        session.append({"cmd": "boot_wdt", "out": ["OK"]})

    feed(0, bp.encode(bp.Hello(1)))
    tick(5)
    measure(10, -10, 1200, -1100)
    feed(10, bp.encode(bp.SetRefs(2, 1500, -1500, 300)))
    tick(200)
    tick(310)
    tick(311)
    feed(400, bp.encode(bp.SetRefs(3, 20000, -20000, 100)))  # saturates
    feed(410, bytes(flipped) + b"\x00")  # CRC error, no reply
    feed(420, b"\x00\x00" + bp.encode(bp.SetRefs(4, 100, 100, 100))[:5])  # split frame ...
    feed(425, bp.encode(bp.SetRefs(4, 100, 100, 100))[5:] + bp.encode(bp.Stop(5)))  # ... merged
    feed(430, b"\x01" * 50 + b"\x00" + bp.encode(bp.SetRefs(6, 1, 2, 50)))  # overflow, resync
    tick(481)
    measure(-7, 7, 0, 0)
    feed(2**32 - 20, bp.encode(bp.SetRefs(7, 500, 500, 40)))  # lease across the ms wrap
    tick(10)
    tick(21)
    # protocol v2: the firmware's own lease bound, the slew limit, the latched e-stop
    feed(1000, bp.encode(bp.SetRefs(8, 2500, -2500, 65535)))  # ttl cut to max_ttl (500 ms)
    for ms in (1010, 1020, 1030, 1040):  # slewed: 1000 mrad/s per tick
        tick(ms)
    feed(1050, bp.encode(bp.GetState(9)))  # reads, changes nothing
    tick(1500)
    tick(1501)  # the 500 ms lease expired, not the 65.5 s asked for
    feed(1510, bp.encode(bp.SetRefs(10, 3000, 3000, 300)))
    tick(1520)
    feed(1525, bp.encode(bp.EStop(11)))  # latched: refs zero at once
    feed(1530, bp.encode(bp.SetRefs(12, 3000, 3000, 300)))  # refused
    tick(1540)
    feed(1545, bp.encode(bp.Release(13)))
    feed(1550, bp.encode(bp.SetRefs(14, 800, 800, 300)))  # accepted again
    tick(1560)
    tick(1570, 1)  # the e-stop pin: latched at the tick
    tick(1580, 0)  # pin released: still latched
    feed(1585, bp.encode(bp.SetRefs(15, 800, 800, 300)))  # refused
    tick(1590, 1)
    feed(1595, bp.encode(bp.Release(16)))  # refused while the pin is active
    tick(1600, 0)
    feed(1605, bp.encode(bp.Release(17)))
    feed(1610, bp.encode(bp.SetRefs(18, -5000, 5000, 300)))
    tick(1620)
    feed(1625, bp.encode(bp.Stop(19)))  # STOP brakes at once, no slew
    tick(1630)
    feed(1640, bp.encode(bp.SetRefs(20, 2000, 2000, 300)))
    tick(1650)
    feed(1660, bp.encode(bp.SetRefs(21, 0, 0, 300)))  # zero refs: slewed down
    tick(1670)
    tick(1680)
    wdt(1680)
    wdt(1730)
    wdt(1731)  # no tick for more than 50 ms: the hardware watchdog is not fed
    boot_wdt()
    feed(1740, bp.encode(bp.GetState(22)))  # FLAG_REBOOTED until a HELLO
    feed(1750, bp.encode(bp.Hello(23)))
    feed(1760, bp.encode(bp.GetState(24)))
    vectors = {
        "description": __doc__.splitlines()[0],
        "crc": crc,
        "cobs": cobs,
        "messages": messages,
        "bad_frames": bad_frames,
        "core_session": session,
    }
    path = Path(__file__).with_name("test_vectors.json")
    path.write_text(json.dumps(vectors, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
