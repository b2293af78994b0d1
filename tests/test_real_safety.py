"""Safety and health of the robot stack (issue 22): the sim link's lease, step before
reset, a board that resets on open, the firmware's max lease and latched e-stop, a
stalled agent, persistent overruns, fresh odometry, pty writes."""

from __future__ import annotations

import math
import os
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from vpf_gym.envs.ground import Floor
from vpf_gym.paths import make_path
from vpf_gym.real import bridge_protocol as bp
from vpf_gym.real.camera_source import SyntheticSource
from vpf_gym.real.links import BridgeLink, SimLink
from vpf_gym.real.robot_env import RealRobotEnv, RealRobotError, SimReset
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.real.testing import SimBridgeFirmware, SimDevice, SimEV3Brick
from vpf_gym.real.testing.transports import PtyEndpoint
from vpf_gym.vision.camera import Camera

CAMERA = Camera.from_config()
PATH = make_path("line")
FLOOR = Floor(PATH, 0.019, np.random.default_rng(0))
FORWARD = np.zeros(1)  # omega = 0: straight on at the task's speed


@contextmanager
def rig(backend: str = "bridge", **env_kwargs: object) -> Iterator[tuple[RealRobotEnv, SimDevice]]:
    drive = SimDrive(t0=time.monotonic())
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(drive=drive) as dev:
        src = SyntheticSource(drive, CAMERA, FLOOR, fps=30)
        kwargs: dict[str, object] = {
            "obs_type": "features",
            "dt": 0.1,
            "handle_sigint": False,
            "reset_routine": SimReset.on_path(drive, PATH, CAMERA, 0.05, 0.0),
        }
        kwargs.update(env_kwargs)
        try:
            env = RealRobotEnv(
                link=f"{backend}:{dev.url}", source=src, calibration=CAMERA, **kwargs
            )  # type: ignore[arg-type]
        except BaseException:
            src.close()
            raise
        try:
            yield env, dev
        finally:
            env.close()


# ------------------------------------------------------------------ defects
def test_step_before_reset_raises_and_does_not_drive() -> None:
    env = RealRobotEnv(link="sim", source="sim", obs_type="features", handle_sigint=False)
    try:
        drive = env.link.drive  # type: ignore[attr-defined]
        with pytest.raises(RealRobotError, match=r"call reset\(\) before step\(\)"):
            env.step(np.ones(1))
        snap = drive.snapshot()
        assert (snap.ref1, snap.ref2) == (0.0, 0.0)  # no command reached the wheels
        assert env.link.stats.requests == 0
    finally:
        env.close()


class _Grey:
    """A floor that renders a plain image (what the camera sees does not matter here)."""

    def camera_image(self, camera: Camera, pose: object) -> np.ndarray:
        return np.full((camera.height, camera.width, 3), 128, np.uint8)


def test_sim_link_lease_stops_the_robot_while_the_synthetic_camera_runs() -> None:
    # The camera advances the shared drive between commands; the lease used to live in
    # the link only, so the wheels turned on (7.7 rad/s, 0.21 m after 1 s).
    link = SimLink(lease=0.3)
    source = SyntheticSource(link.drive, CAMERA, _Grey(), fps=30)
    try:
        start = link.send_wheel_refs(7.7, 7.7)
        assert start is not None
        t0 = time.monotonic()
        while True:  # synchronised on the camera's frames, 1 s after the command
            frame = source.read(timeout=2.0)
            assert frame is not None
            if frame.t > t0 + 1.0:
                break
        snap = link.drive.snapshot()
        assert (snap.ref1, snap.ref2) == (0.0, 0.0) and snap.w1 == 0.0 and snap.w2 == 0.0
        # 0.3 s at most 7.7 rad/s, then braking: well short of the old 7.7 rad x 1 s
        assert snap.tacho1 - start.tacho1 < 7.7 * 0.45
    finally:
        source.close()
        link.close()


def test_the_sim_link_gets_the_serial_links_lease() -> None:
    env = RealRobotEnv(link="sim", source="sim", obs_type="features", handle_sigint=False, dt=0.2)
    try:
        assert env.link.lease == pytest.approx(0.3)  # type: ignore[attr-defined]
    finally:
        env.close()


@pytest.mark.parametrize("boot_time", [1.0, 2.0])
def test_bridge_reconnects_to_a_board_that_resets_on_open(boot_time: float) -> None:
    # An Uno resets whenever the port opens: its bootloader ignores the host for 1-2 s
    # and its counters restart at zero. The reopen used to wait one reply_timeout for
    # HELLO, drop the port and reopen -- resetting the board again, for good.
    with SimBridgeFirmware(transport="socket", boot_time=boot_time) as dev:
        with BridgeLink(dev.url, lease=0.3, reply_timeout=0.1, hello_timeout=3.0) as link:
            assert dev.resets == 1 and link.firmware is not None
            for _ in range(10):
                assert link.send_wheel_refs(5.0, 5.0) is not None
                assert dev.wait_ticks(2)
            assert link.send_wheel_refs(0.0, 0.0) is not None
            assert dev.wait_until(lambda: dev.at_rest_since < float("inf"))
            before = link.send_wheel_refs(0.0, 0.0)  # at rest: the angle must not change
            assert before is not None and before.tacho1 > 0.5
            dev.unplug(replug=True)  # the cable is pulled and put back
            t0 = time.monotonic()
            state = None
            while state is None and time.monotonic() - t0 < boot_time + 3.0:
                call = time.monotonic()
                state = link.send_wheel_refs(0.0, 0.0)
                assert time.monotonic() - call < 0.5  # a call never blocks for the boot
            recovered = time.monotonic() - t0
            assert state is not None, f"not recovered within {boot_time + 3.0} s"
            assert recovered < boot_time + 1.5
            assert link.stats.reconnects == 1 and dev.resets == 2  # one reopen, one reset
            assert link.stats.device_resets == 1
            # the tacho offset was read again: the angle goes on from where it was (the
            # board's counters restarted at 0: without the re-read it jumped to ~0)
            assert state.tacho1 == pytest.approx(before.tacho1, abs=1e-9)
            assert state.tacho2 == pytest.approx(before.tacho2, abs=1e-9)


def test_pty_writes_are_not_truncated() -> None:
    # os.write on a pty may take part of the data; the rest used to be dropped silently
    ep = PtyEndpoint()
    host = os.open(ep.url, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(host)
    data = bytes(range(256)) * 256  # 64 KiB, far more than a pty buffers
    received = bytearray()

    def drain() -> None:
        deadline = time.monotonic() + 10.0
        while len(received) < len(data) and time.monotonic() < deadline:
            received.extend(os.read(host, 65536))

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        ep.write(data)
        reader.join(10.0)
        assert bytes(received) == data and ep.lost_bytes == 0
    finally:
        os.close(host)
        ep.close()


# ------------------------------------------------------------------ firmware safety
def test_the_firmware_cuts_a_long_lease_to_its_own_maximum() -> None:
    with SimBridgeFirmware() as dev, BridgeLink(dev.url, lease=5.0) as link:
        assert link.firmware is not None and link.firmware.max_ttl == 500
        assert link.send_wheel_refs(3.0, 3.0) is not None  # asks for a 5 s lease
        assert dev.wait_until(lambda: len(dev.stop_events) == 1, timeout=3.0)
        assert dev.stop_events[0].stop_latency == pytest.approx(0.5, abs=0.02)  # device ticks


def test_a_latched_estop_needs_an_explicit_release() -> None:
    with SimBridgeFirmware() as dev, BridgeLink(dev.url, lease=1.0) as link:
        assert link.send_wheel_refs(4.0, 4.0) is not None
        assert dev.wait_ticks(6) and dev.drive.snapshot().ref1 == pytest.approx(4.0)
        dev.set_estop_pin(True)  # the button
        assert dev.wait_until(lambda: dev.core.estop_latched)
        assert dev.drive.snapshot().ref1 == 0.0
        dev.set_estop_pin(False)  # button up again: still latched
        assert dev.wait_ticks(2)
        state = link.send_wheel_refs(4.0, 4.0)
        assert state is not None and state.flags & bp.FLAG_ESTOP and link.stats.estopped == 1
        assert dev.wait_ticks(5) and dev.drive.snapshot().ref1 == 0.0  # refused
        assert link.release()
        assert link.send_wheel_refs(4.0, 4.0) is not None
        assert dev.wait_ticks(6) and dev.drive.snapshot().ref1 == pytest.approx(4.0)
        assert link.estop()  # by message
        assert dev.drive.snapshot().ref1 == 0.0
        state = link.send_wheel_refs(4.0, 4.0)
        assert state is not None and state.flags & bp.FLAG_ESTOP
        assert dev.wait_ticks(5) and dev.drive.snapshot().ref1 == 0.0
        dev.set_estop_pin(True)
        assert dev.wait_ticks(2)
        assert not link.release()  # refused while the button is pressed


# ------------------------------------------------------------------ comms apart from compute
@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_a_stalled_agent_gets_its_motors_stopped_within_the_lease(backend: str) -> None:
    with rig(backend) as (env, dev):
        lease = env.link.lease  # type: ignore[attr-defined]
        env.reset()
        for _ in range(5):
            t_command = time.monotonic()
            env.step(FORWARD)
        time.sleep(0.5)  # the injected fault: the agent stalls for 0.5 s

        def stops() -> list:
            return [e for e in dev.host_stop_events if e.commanded_stop > t_command]

        # synchronised on the device: the STOP may be seen late when the test is starved
        assert dev.wait_until(lambda: bool(stops()) and stops()[0].standstill < math.inf)
        stop = stops()[0]
        # the thread's STOP comes one lease after the agent's last command (measured
        # 200-214 ms for the 200 ms lease, benchmarks/real_safety.py; 0.1 s of margin
        # for a starved thread on a loaded machine)
        assert stop.commanded_stop - t_command <= lease + 0.1
        assert stop.standstill - t_command <= 0.5
        for _ in range(5):  # and resumes cleanly
            _, _, terminated, truncated, info = env.step(FORWARD)
            assert not (terminated or truncated) and info["fault"] == ""
        # at least the stall's expiry (a test thread starved longer than the lease
        # between two steps is an agent stall too, and stopped as one)
        assert info["command_expiries"] >= 1
        # the next command moved the motors again: the device got it after the STOP
        assert dev.wait_until(lambda: dev.last_motion > stop.commanded_stop)


def test_persistent_overruns_stop_the_run() -> None:
    with rig(max_overruns=3) as (env, dev):
        env.reset()
        env.step(FORWARD)
        for k in range(6):
            # an agent slower than the loop: every command goes out >= dt late (a
            # modelled compute_delay would drop frames instead, as in the simulator)
            time.sleep(0.25)
            _, _, terminated, truncated, info = env.step(FORWARD)
            if truncated:
                break
        assert truncated and info["fault"] == "overrun" and info["fault_code"] == 3
        assert k == 2 and info["overruns"] == 3  # the third overrun in a row
        assert dev.wait_until(lambda: dev.at_rest_since < float("inf"))


# ------------------------------------------------------------------ fresh odometry
@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_the_odometry_is_read_at_the_end_of_the_step(backend: str) -> None:
    # ros_control's read -> update -> write: the wheels are read after the step's
    # deadline and the frame, not at its start (then they were one period, 0.1 s, old)
    # Checked by order, not by time (a loaded machine may starve any read): a fresh
    # read is an exchange begun after the step's frame was taken, so the wheels were
    # measured after the frame (to the bridge clock's 1 ms). Reads that got no answer
    # in time are counted by the I/O thread (stale_reads) and are not fresh.
    with rig(backend) as (env, dev):
        env.reset()
        io = env.backend.io
        fresh = []
        for _ in range(12):
            stale = io.stale_reads
            _, _, _, _, info = env.step(FORWARD)
            if io.stale_reads == stale:
                fresh.append((info["odometry_age"], info["frame_age"]))
        assert fresh, "no fresh wheel read in 12 steps"
        assert all(odo <= frame + 0.002 for odo, frame in fresh), fresh


def test_the_recording_has_the_health_columns(tmp_path) -> None:
    from vpf_gym.real.recording import Recorder

    env = RealRobotEnv(link="sim", source="sim", obs_type="features", handle_sigint=False)
    rec = Recorder(env, tmp_path / "run.npz")
    try:
        rec.reset(seed=0)
        for _ in range(2):
            rec.step(np.zeros(1))
    finally:
        rec.close()
    data = np.load(tmp_path / "run.npz")
    for key in ("fault_code", "rtt", "rtt_p99", "overrun", "frame_age", "odometry_age"):
        assert key in data.files, data.files
    assert np.all(data["fault_code"][1:] == 0) and np.all(data["odometry_age"][1:] < 0.1)
