"""The firmware's safety in the C core (max lease, the hardware watchdog's path, the
slew limit, the latched e-stop), its constants against RobotConfig, and its ATmega328P
build (flash under 80 %): that test skips without gcc-avr, avr-libc and
arduino-core-avr, except with ``VPF_REQUIRE_AVR=1`` (CI, ``.ci/run``, installs them)."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from bridge_host import FIRMWARE, Harness, build

from vpf_gym.config import RobotConfig
from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.testing import bridge_core

SKETCH = FIRMWARE / "bridge_firmware" / "bridge_firmware.ino"


class Core(Harness):
    """A fresh compiled C core (bridge_host), one line in, its reply lines out."""

    def send(self, msg: bp.Message, ms: int) -> bp.State:
        out = self.ask(f"feed {ms} {bp.encode(msg).hex()}", until="END")
        assert len(out) == 2 and out[0].startswith("OUT 00"), out  # leading delimiter
        (state,) = bp.FrameDecoder().feed(bytes.fromhex(out[0][4:]))
        assert isinstance(state, bp.State)
        return state

    def tick(self, ms: int, pin: int = 0) -> tuple[int, int, int, int]:
        words = self.ask(f"tick {ms} {pin}")[0].split()
        assert words[0] == "REFS"
        r1, r2, flags, expired = map(int, words[1:])
        return r1, r2, flags, expired


@pytest.fixture(scope="module")
def bridge_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(tmp_path_factory.mktemp("firmware"))


@pytest.fixture
def core(bridge_host: Path):
    c = Core(bridge_host)
    yield c
    c.close()


def test_c_core_cuts_the_lease_to_its_maximum(core: Core) -> None:
    core.send(bp.SetRefs(1, 2000, 2000, 65535), 0)  # a host asking for 65.5 s
    assert core.tick(500)[3] == 0
    r1, r2, flags, expired = core.tick(501)
    assert (r1, r2, expired) == (0, 0, 1) and flags & bp.FLAG_WATCHDOG


def test_c_core_slews_the_references_but_stops_at_once(core: Core) -> None:
    core.send(bp.SetRefs(1, 3500, -3500, 300), 0)
    assert [core.tick(ms)[:2] for ms in (10, 20, 30, 40)] == [
        (1000, -1000),
        (2000, -2000),
        (3000, -3000),
        (3500, -3500),
    ]
    core.send(bp.SetRefs(2, -3500, 3500, 300), 50)  # a reversal is slewed too
    assert core.tick(60)[:2] == (2500, -2500)
    state = core.send(bp.Stop(3), 70)  # a STOP is not
    assert state.flags & bp.FLAG_STOPPED and core.tick(80)[:2] == (0, 0)


def test_c_core_estop_latches_until_release(core: Core) -> None:
    core.send(bp.SetRefs(1, 1000, 1000, 300), 0)
    core.tick(10)
    r1, _, flags, _ = core.tick(20, pin=1)
    assert r1 == 0 and flags & bp.FLAG_ESTOP
    core.tick(30, pin=0)
    state = core.send(bp.SetRefs(2, 1000, 1000, 300), 40)
    assert state.flags & bp.FLAG_ESTOP and core.tick(50)[0] == 0  # no SET_REFS undoes it
    core.tick(60, pin=1)
    assert core.send(bp.Release(3), 70).flags & bp.FLAG_ESTOP  # not while pressed
    core.tick(80, pin=0)
    assert not core.send(bp.Release(4), 90).flags & bp.FLAG_ESTOP
    core.send(bp.SetRefs(5, 1000, 1000, 300), 100)
    assert core.tick(110)[0] == 1000
    assert core.send(bp.EStop(6), 120).flags & bp.FLAG_ESTOP  # by message
    assert core.tick(130)[0] == 0


def test_c_core_watchdog_path(core: Core) -> None:
    # the sketch feeds the AVR watchdog only while the control tick runs
    core.tick(100)
    assert core.ask("wdt 150") == ["WDT 1"]
    assert core.ask("wdt 151") == ["WDT 0"]  # the loop stalled: the AVR will reset
    # after that reset the board reports it until the host says HELLO
    assert core.ask("boot_wdt") == ["OK"]
    assert core.send(bp.GetState(1), 160).flags & bp.FLAG_REBOOTED
    out = core.ask(f"feed 170 {bp.encode(bp.Hello(2)).hex()}", until="END")
    (hello,) = bp.FrameDecoder().feed(bytes.fromhex(out[0][4:]))
    assert isinstance(hello, bp.HelloReply) and hello.max_ttl == 500
    assert not core.send(bp.GetState(3), 180).flags & bp.FLAG_REBOOTED


def _defines(text: str) -> dict[str, float]:
    return {
        m[1]: float(m[2].rstrip("fF"))
        for m in re.finditer(r"^#define (\w+)\s+(-?[\d.]+[fF]?)\b", text, re.MULTILINE)
    }


def test_the_sketch_constants_match_robot_config() -> None:
    sketch = _defines(SKETCH.read_text(encoding="utf-8"))
    robot = RobotConfig()
    assert sketch["CONTROL_RATE"] == robot.control_rate
    assert sketch["COUNTS_PER_REV"] == round(2 * math.pi / robot.encoder_resolution)
    assert sketch["SPEED_LIMIT_MRAD"] == robot.wheel_speed_limit * 1000
    assert (sketch["PID_KP"], sketch["PID_KI"], sketch["PID_KD"]) == (
        robot.pid_kp,
        robot.pid_ki,
        robot.pid_kd,
    )
    # the simulated firmware and the C test harness run the sketch's numbers too
    assert sketch["MAX_TTL_MS"] == bridge_core.MAX_TTL_MS
    assert sketch["ACCEL_LIMIT"] == bridge_core.ACCEL_LIMIT
    assert sketch["CONTROL_RATE"] == bridge_core.CONTROL_RATE
    assert sketch["COUNTS_PER_REV"] == bridge_core.COUNTS_PER_REV
    assert sketch["SPEED_LIMIT_MRAD"] == bridge_core.SPEED_LIMIT_MRAD
    harness = (FIRMWARE / "bridge_host.c").read_text(encoding="utf-8")
    numbers = re.search(r"const bc_config config = \{([^}]*)\}", harness)
    assert numbers is not None
    assert [float(x) for x in numbers[1].split(",")] == [
        sketch[k]
        for k in ("CONTROL_RATE", "COUNTS_PER_REV", "SPEED_LIMIT_MRAD", "MAX_TTL_MS", "ACCEL_LIMIT")
    ]


@pytest.mark.slow
def test_the_sketch_builds_for_the_atmega328p_under_80_percent_flash(tmp_path: Path) -> None:
    core = Path("/usr/share/arduino/hardware/arduino/avr")
    if shutil.which("avr-gcc") is None or not core.is_dir():
        why = "needs gcc-avr, avr-libc and arduino-core-avr (apt-get install ...)"
        if os.environ.get("VPF_REQUIRE_AVR") == "1":
            pytest.fail(f"VPF_REQUIRE_AVR=1 but the AVR toolchain is missing: {why}")
        pytest.skip(why)
    result = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), "avr", f"AVR_BUILD={tmp_path / 'avr'}"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stderr.lower(), result.stderr
    used = re.search(r"Program:\s+(\d+) bytes \(([\d.]+)% Full\)", result.stdout)
    assert used is not None, result.stdout
    assert float(used[2]) < 80.0
