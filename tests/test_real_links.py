"""Links against the simulated devices over pty and socket, and the spec parser."""

from __future__ import annotations

import math
import time

import pytest

from vpf_gym.real.links import (
    BridgeLink,
    EV3DirectLink,
    LinkError,
    SimLink,
    open_link,
    parse_link_spec,
)
from vpf_gym.real.sim_robot import DriveSnapshot
from vpf_gym.real.testing import Faults, SimBridgeFirmware, SimEV3Brick


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("sim", ("sim", "")),
        ("ev3:/dev/rfcomm0", ("ev3", "/dev/rfcomm0")),
        ("EV3:COM4", ("ev3", "COM4")),
        ("bridge:socket://localhost:5000", ("bridge", "socket://localhost:5000")),
        ("bridge:loop://", ("bridge", "loop://")),
    ],
)
def test_parse_link_spec(spec: str, expected: tuple[str, str]) -> None:
    assert parse_link_spec(spec) == expected


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("", "non-empty string"),
        ("wifi:1.2.3.4", "unknown link type 'wifi'"),
        ("ev3", "'ev3' needs a port"),
        ("bridge:", "'bridge' needs a port"),
        ("sim:/dev/tty0", "'sim' takes no port"),
    ],
)
def test_parse_link_spec_errors(spec: str, message: str) -> None:
    with pytest.raises(LinkError, match=message):
        parse_link_spec(spec)


def test_missing_port_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="cannot open '/dev/does-not-exist'"):
        open_link("ev3:/dev/does-not-exist")


def test_bridge_on_a_loopback_gets_no_hello_reply() -> None:
    # loop:// echoes our HELLO back: a request, not a reply, so the handshake must fail
    with pytest.raises(LinkError, match="no HELLO_REPLY"):
        BridgeLink("loop://", hello_timeout=0.1)


def test_ev3_without_a_brick_is_a_link_error_at_open() -> None:
    # loop:// echoes the request for the brick's name: no brick answers. This used to
    # open fine and end the run after one step with "see the CSV".
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=r"no EV3 brick answers on 'loop://' within 0\.3 s"):
        EV3DirectLink("loop://", reply_timeout=0.05, hello_timeout=0.3)
    assert time.monotonic() - t0 < 1.0


def test_ev3_link_names_the_brick() -> None:
    with SimEV3Brick(name="vpf-robot") as brick, EV3DirectLink(brick.url) as link:
        assert link.identity == "EV3 brick 'vpf-robot'"


def test_ev3_that_goes_silent_times_out_cleanly(caplog: pytest.LogCaptureFixture) -> None:
    with SimEV3Brick() as brick:
        with EV3DirectLink(brick.url, reply_timeout=0.05, stop_timeout=0.15) as link:
            brick.faults.mute_until = math.inf
            t0 = time.monotonic()
            assert link.send_wheel_refs(1.0, 1.0) is None
            assert time.monotonic() - t0 < 0.5
            assert link.stats.timeouts == 1
            t0 = time.monotonic()
        # no reply to the STOP: close() retried within stop_timeout, then gave up loudly
        assert time.monotonic() - t0 < 0.5
        assert link.stats.stop_acks == 0 and link.stats.stops_unconfirmed == 1
        assert 0 <= link.stats.stop_retries < link.stop_attempts
        assert "STOP on close not acknowledged" in caplog.text


def test_sim_link_lease_and_stop() -> None:
    now = [0.0]
    link = SimLink(lease=0.25, clock=lambda: now[0])
    link.send_wheel_refs(5.0, 5.0)
    now[0] = 0.1
    early = link.latest_state()
    now[0] = 0.2
    st = link.latest_state()
    # the PID tracks 5 rad/s on average; the true speed dithers around it (1-count encoders)
    assert (st.tacho1 - early.tacho1) / 0.1 == pytest.approx(5.0, rel=0.05)
    assert st.speed1 == pytest.approx(5.0, abs=1.0)
    now[0] = 1.0  # no command for 1 s: the lease expired at 0.25 s and the wheels braked
    st = link.latest_state()
    assert st.speed1 == 0.0 and st.speed2 == 0.0
    now[0] = 3.0  # and they stay at rest
    held = link.latest_state()
    assert (held.tacho1, held.tacho2, held.speed1) == (st.tacho1, st.tacho2, 0.0)
    link.send_wheel_refs(2.0, 2.0)
    link.stop()
    assert link.drive.snapshot().ref1 == 0.0
    with pytest.raises(ValueError, match="finite"):
        link.send_wheel_refs(math.nan, 0.0)


def _at_rest(snap: DriveSnapshot) -> bool:
    return snap.w1 == 0.0 and snap.w2 == 0.0  # a stop brakes the wheels to rest


@pytest.mark.parametrize("transport", ["pty", "socket"])
@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_wheel_one_is_the_right_wheel(backend: str, transport: str) -> None:
    # Synchronised on the device, never on sleeps: each send_wheel_refs returns after the
    # device's reply, which it sends once the command is applied; dev.wait_ticks lets it
    # simulate some motion. The long lease and reply timeout keep a loaded machine from
    # turning a scheduling hiccup into a lease expiry or a timeout (timing has own tests).
    device_cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with device_cls(transport=transport) as dev:
        options = {"lease": 2.0, "reply_timeout": 1.0, "stop_timeout": 3.0}
        with open_link(f"{backend}:{dev.url}", **options) as link:
            for _ in range(8):
                moving = link.send_wheel_refs(4.0, 2.0)
                assert moving is not None
                # 50 ms of motion under this command; the bridge firmware slews its
                # references at 1 rad/s per tick, so they have arrived by then
                assert dev.wait_ticks(5)
                snap = dev.drive.snapshot()
                assert snap.ref1 == pytest.approx(4.0, rel=0.06)
                assert snap.ref2 == pytest.approx(2.0, rel=0.06)
            # right faster than left: a left (counter-clockwise) turn, psi grows
            assert dev.drive.snapshot().theta > 0.0
            assert moving.speed1 > moving.speed2 > 0.0
            assert 0.0 < moving.rtt < link.reply_timeout
            # brake, and let the wheels come to rest: then the odometry the link reports
            # must be the simulated encoders' counts
            assert link.send_wheel_refs(0.0, 0.0) is not None
            assert dev.wait_until(lambda: _at_rest(dev.drive.snapshot()))
            rest = link.send_wheel_refs(0.0, 0.0)
            assert rest is not None
            snap = dev.drive.snapshot()
            assert rest.tacho1 > rest.tacho2 > 0.0
            assert rest.tacho1 == pytest.approx(snap.tacho1, abs=1e-9)
            assert rest.tacho2 == pytest.approx(snap.tacho2, abs=1e-9)
            assert link.stats.timeouts == 0 and link.stats.crc_errors == 0
            stops_before = dev.host_stops
        # leaving the with-block sent STOP and returned once the device acknowledged it;
        # the device applies a command before it replies, so the wheels are at zero now
        assert link.stats.stop_acks == 1 and link.stats.stops_unconfirmed == 0
        assert dev.host_stops >= stops_before + 1
        snap = dev.drive.snapshot()
        assert snap.ref1 == 0.0 and snap.ref2 == 0.0


@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_close_retries_stop_and_accepts_a_late_acknowledgement(backend: str) -> None:
    # every reply comes 0.2 s late, each STOP attempt waits 0.15 s: the first attempt
    # always times out, and its reply, arriving during the second, confirms the stop
    device_cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with device_cls(faults=Faults(delay=0.2)) as dev:
        link = open_link(f"{backend}:{dev.url}", stop_timeout=1.5, stop_attempts=10)
        stops_before = dev.host_stops
        link.close()
        assert link.stats.stop_retries >= 1
        assert link.stats.stop_acks == 1 and link.stats.stops_unconfirmed == 0
        assert dev.host_stops > stops_before and dev.drive.snapshot().ref1 == 0.0


def test_bridge_reports_saturation_flag() -> None:
    from vpf_gym.real import bridge_protocol as bp

    with SimBridgeFirmware(limit_mrad=5000) as dev, BridgeLink(dev.url) as link:
        state = link.send_wheel_refs(9.0, 1.0)
        assert state is not None and state.flags & bp.FLAG_SATURATED
        assert dev.core.target1_mrad == 5000  # the applied ref slews towards it


def test_sim_link_drives_the_simulators_robot() -> None:
    from vpf_gym.envs.world import DiffDriveRobot

    now = [0.0]
    link = SimLink(lease=0.5, clock=lambda: now[0])
    robot = DiffDriveRobot()  # what VisualPathFollow-v1 simulates
    for k in range(1, 6):
        link.send_wheel_refs(4.0, 2.0)
        robot.set_wheel_refs(4.0, 2.0)
        now[0] = 0.1 * k
        robot.advance(0.1)
    st = link.latest_state()
    snap = link.drive.snapshot()
    assert (snap.x, snap.y, snap.theta) == robot.pose  # one robot model, tick for tick
    assert (st.tacho1, st.tacho2) == robot.measured_angles
    assert snap.theta > 0.0  # right wheel faster: a left turn
    assert st.speed1 == pytest.approx(4.0, abs=1.0) and st.speed2 == pytest.approx(2.0, abs=1.0)
    assert st.tacho1 > st.tacho2 > 0.0


class _CorruptTachoBrick(SimEV3Brick):
    """A brick whose ``corrupt_at``-th tacho reply (0 = the first) has one bit of the
    right wheel's count flipped: the EV3 protocol has no checksum to catch it."""

    def __init__(self, bit: int, corrupt_at: int = 0, **kwargs: object) -> None:
        self.bit, self.corrupt_at, self.tacho_replies = bit, corrupt_at, 0
        super().__init__(**kwargs)

    def _send(self, reply: bytes, now: float) -> None:
        if len(reply) == 5 + 8:  # a reply carrying both tachos (global bytes 0-7)
            if self.tacho_replies == self.corrupt_at:
                b = bytearray(reply)
                b[5 + self.bit // 8] ^= 1 << (self.bit % 8)
                reply = bytes(b)
            self.tacho_replies += 1
        super()._send(reply, now)


@pytest.mark.parametrize("bit", [17, 30])
def test_ev3_recovers_from_a_corrupted_first_reply(bit: int) -> None:
    # The first reply after the port opens is the tacho-jump check's only anchor: with
    # bit 17 flipped every correct reply looked impossible for ~57 s, with bit 30 for days.
    # Slow wheels, 50 ms apart: the tacho-jump check compares tacho differences with the
    # host's receive times, and a host stalled for ~2 s would make this motion implausible.
    options = {"lease": 2.0, "reply_timeout": 1.0, "stop_timeout": 3.0}
    with _CorruptTachoBrick(bit) as dev, EV3DirectLink(dev.url, **options) as link:
        states = []
        for _ in range(8):
            states.append(link.send_wheel_refs(1.0, 1.0))
            assert dev.wait_ticks(5)
        assert dev.tacho_replies == 8 and link.stats.timeouts == 0
        # a few replies are lost while the link re-anchors, then every one is accepted
        rejected = [k for k, s in enumerate(states) if s is None]
        assert all(s is not None for s in states[4:]), rejected
        assert rejected and max(rejected) < link.reanchor_after, rejected
        assert link.implausible == len(rejected) and link.reanchors == 1
        link.send_wheel_refs(0.0, 0.0)
        assert dev.wait_until(lambda: _at_rest(dev.drive.snapshot()))
        rest = link.send_wheel_refs(0.0, 0.0)
        assert rest is not None
        assert rest.tacho1 == pytest.approx(dev.drive.snapshot().tacho1, abs=1e-9)
        # the corrupted count did not stick: a flipped bit 17 alone is 2^17 deg = 2288 rad,
        # while the wheel turned a few rad (more when a loaded machine slows the host)
        assert 0.0 < rest.tacho1 < 100.0


def test_ev3_drops_a_single_corrupted_reply_mid_stream() -> None:
    options = {"lease": 2.0, "reply_timeout": 1.0, "stop_timeout": 3.0}
    with _CorruptTachoBrick(30, corrupt_at=3) as dev, EV3DirectLink(dev.url, **options) as link:
        states = []
        for _ in range(8):
            states.append(link.send_wheel_refs(1.0, 1.0))
            assert dev.wait_ticks(5)
        assert [k for k, s in enumerate(states) if s is None] == [3]
        assert link.implausible == 1 and link.reanchors == 0
        assert all(abs(s.speed1) < 5.0 for s in states if s is not None)


def test_ev3_reanchor_after_is_checked() -> None:
    for bad in (1, 21, 2.5, True):
        with pytest.raises(ValueError, match="reanchor_after"):
            EV3DirectLink("loop://", reanchor_after=bad)  # type: ignore[arg-type]


def test_bridge_reports_each_watchdog_trip() -> None:
    from vpf_gym.real import bridge_protocol as bp

    # The firmware used to clear FLAG_WATCHDOG while handling the next SET_REFS, before
    # building its reply, so the host never saw it and watchdog_trips stayed 0.
    with SimBridgeFirmware() as dev, BridgeLink(dev.url, lease=0.05, reply_timeout=1.0) as link:
        assert link.send_wheel_refs(1.0, 1.0) is not None
        assert dev.wait_until(lambda: len(dev.stop_events) >= 1)  # the lease expired
        state = link.send_wheel_refs(1.0, 1.0)
        assert state is not None and state.flags & bp.FLAG_WATCHDOG
        assert link.stats.watchdog_trips == 1
        assert link.stop()  # no lease after this: no trip can happen any more
        # each trip is reported in exactly one STATE (a second trip, should the 50 ms
        # lease have expired before the STOP arrived, is reported in the STOP's reply)
        assert link.stats.watchdog_trips == len(dev.stop_events)
        assert link.send_wheel_refs(0.0, 0.0) is not None
        assert not link.latest_state().flags & bp.FLAG_WATCHDOG


def test_bridge_hello_is_retried_while_the_board_boots() -> None:
    # An Arduino Uno resets when the port opens and sits in its bootloader for 0.5-2 s:
    # the simulated bridge ignores its input for the first second, like that bootloader.
    with SimBridgeFirmware(faults=Faults(mute_until=time.monotonic() + 1.0)) as dev:
        with BridgeLink(dev.url) as link:
            assert link.hello_timeout == 3.0
            assert link.firmware is not None and link.firmware.counts_per_rev == 360
            assert dev.ignored_bytes > 0  # a HELLO was lost in the "bootloader"
            assert link.stats.timeouts >= 1
            assert link.send_wheel_refs(0.0, 0.0) is not None


def test_bridge_hello_timeout_is_checked() -> None:
    for bad in (0.0, -1.0, 61.0):
        with pytest.raises(ValueError, match="hello_timeout"):
            BridgeLink("loop://", hello_timeout=bad)


def test_ev3_link_does_not_promise_usb_serial() -> None:
    import vpf_gym.real.links as links

    # the EV3's USB port is a HID device, not a serial port (docs/real_robot.md)
    for doc in (links.__doc__, EV3DirectLink.__doc__):
        assert doc is not None and "USB serial" not in doc
    assert "HID" in (EV3DirectLink.__doc__ or "")


def test_odometry_intervals_are_on_the_device_clock() -> None:
    from vpf_gym.real import bridge_protocol as bp
    from vpf_gym.real.backend import odometry_interval

    # The bridge maps its firmware clock to the host's by the smallest host - device
    # offset seen so far. A first reply that waited 60 ms for the loaded host, then a
    # prompt one, move that offset by 58 ms between two states 200 ms apart on the
    # firmware: intervals taken on the mapped time were 29 % short, so the odometry's
    # speed 40 % high (v = 0.122 m/s at a commanded 0.1 was seen under load).
    with SimBridgeFirmware() as dev, BridgeLink(dev.url) as link:
        states = []
        for device_ms, delay in ((10_000, 0.060), (10_200, 0.002)):
            link._received = 100.0 + device_ms / 1000.0 + delay
            states.append(link._to_state(bp.State(seq=0, time_ms=device_ms)))
        first, second = states
        assert second.t - first.t == pytest.approx(0.2 - 0.058)  # the mapping moved
        assert (first.device_t, second.device_t) == (10.0, 10.2)
        assert odometry_interval(first, second, 0.2) == pytest.approx(0.2, abs=1e-9)
        assert odometry_interval(None, second, 0.2) == 0.2  # the first state of an episode
        assert odometry_interval(second, second, 0.2) == 0.2  # no newer state
    # links without a device clock (EV3, sim) keep the host's time
    from vpf_gym.real.links import WheelState

    a, b = (WheelState(t, 0.0, 0.0, 0.0, 0.0, 0.0) for t in (5.0, 5.25))
    assert odometry_interval(a, b, 0.2) == 0.25
