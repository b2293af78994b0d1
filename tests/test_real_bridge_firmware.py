"""The C protocol core (firmware/bridge_core.c), compiled on the host with gcc, against
the same vectors as the Python side, and against the Python decoder on random input."""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
from bridge_host import FIRMWARE, Harness, build

from vpf_gym.real import bridge_protocol as bp

VECTORS = json.loads((FIRMWARE / "test_vectors.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def bridge_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The compiled harness (built once per module)."""
    return build(tmp_path_factory.mktemp("firmware"))


@pytest.fixture(scope="module")
def harness(bridge_host: Path) -> Iterator[Harness]:
    h = Harness(bridge_host)
    yield h
    h.close()


def test_c_crc_and_cobs_match_vectors(harness: Harness) -> None:
    for v in VECTORS["crc"]:
        assert harness.ask(f"crc {v['data']}") == [v["crc"]]
    for v in VECTORS["cobs"]:
        assert harness.ask(f"cobs {v['raw']}") == [v["encoded"]]
        assert harness.ask(f"uncobs {v['encoded']}") == [v["raw"]]


def test_c_messages_match_vectors(harness: Harness) -> None:
    for v in VECTORS["messages"]:
        assert harness.ask(f"encode {v['text']}") == [v["wire"]]
        assert harness.ask(f"decode {v['wire'][:-2]}") == [v["text"]]
    for v in VECTORS["bad_frames"]:
        assert harness.ask(f"decode {v['frame']}") == [f"ERR {v['error']}"]


def test_c_core_session_matches_python(harness: Harness) -> None:
    for step in VECTORS["core_session"]:
        until = "END" if step["cmd"].startswith("feed") else None
        assert harness.ask(step["cmd"], until) == step["out"], step["cmd"]


def test_c_and_python_agree_on_random_frames(harness: Harness) -> None:
    rng = random.Random(5)
    good = [bp.encode(bp.SetRefs(i, rng.randrange(-999, 999), 7, 100))[:-1] for i in range(30)]
    frames = []
    for g in good:  # mutate valid frames (more interesting than pure noise) plus noise
        b = bytearray(g)
        for _ in range(rng.randrange(0, 3)):
            b[rng.randrange(len(b))] = rng.randrange(1, 256)
        frames.append(bytes(b))
        frames.append(bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 45))))
    for f in frames:
        try:
            expected = bp.decode(f).to_text()
        except bp.BridgeProtocolError as exc:
            expected = f"ERR {exc.code}"
        assert harness.ask(f"decode {f.hex()}") == [expected], f.hex()


def test_c_core_reports_a_watchdog_trip_once(bridge_host: Path) -> None:
    # a fresh core: FLAG_WATCHDOG reaches the host in the next STATE, then is cleared
    h = Harness(bridge_host)
    try:

        def flags(msg: bp.Message, ms: int) -> int:
            out = h.ask(f"feed {ms} {bp.encode(msg).hex()}", until="END")
            assert len(out) == 2 and out[0].startswith("OUT "), out
            (state,) = bp.FrameDecoder().feed(bytes.fromhex(out[0][4:]))
            assert isinstance(state, bp.State) and state.echo_seq == msg.seq
            return state.flags

        assert not flags(bp.SetRefs(1, 100, 100, 50), 0) & bp.FLAG_WATCHDOG
        assert h.ask("tick 51")[0].endswith(" 1")  # the lease expired
        assert flags(bp.SetRefs(2, 100, 100, 50), 60) & bp.FLAG_WATCHDOG
        assert not flags(bp.SetRefs(3, 100, 100, 50), 70) & bp.FLAG_WATCHDOG
        assert h.ask("tick 121")[0].endswith(" 1")
        assert flags(bp.Stop(4), 130) & bp.FLAG_WATCHDOG
        assert not flags(bp.Stop(5), 140) & bp.FLAG_WATCHDOG
    finally:
        h.close()
