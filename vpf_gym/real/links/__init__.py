"""Links to the robot's wheels: one interface, three backends.

* :class:`EV3DirectLink` -- the EV3 brick's stock firmware over LEGO direct commands
  (:mod:`vpf_gym.real.ev3_protocol`) via Bluetooth SPP, e.g. ``"ev3:/dev/rfcomm0"``
  (the EV3's USB port is a HID device, not a serial port).
* :class:`BridgeLink` -- a microcontroller running the wheel PID loop and the bridge
  protocol (:mod:`vpf_gym.real.bridge_protocol`), e.g. ``"bridge:/dev/ttyACM0"``.
* :class:`SimLink` -- the same interface over the simulator's pymunk robot in-process,
  ``"sim"``.

The serial backends accept any pyserial URL through ``serial.serial_for_url``: a tty
(``/dev/ttyUSB0``, ``/dev/rfcomm0``), a Windows ``COM3``, ``socket://host:port``,
``loop://``. Use :func:`open_link` to build one from a spec string.

Wheel 1 is the right wheel, wheel 2 the left one (eq 42 of the paper). Speeds [rad/s],
positive forward.

Safety model (the whole of it: ``docs/real_robot.md``, "Safety"): every motion command is
a lease. The EV3 gets ``opOUTPUT_TIME_SPEED``
with a run time of ``lease`` [s]; the bridge gets ``SET_REFS`` with ``ttl = lease``.
If the host stops talking -- crash, hang, unplugged cable -- the motors stop on their
own after ``lease``. ``stop()``, ``close()`` and the context-manager exit additionally
send an explicit stop (best effort, never raising):

* :meth:`Link.stop` sends one STOP and waits up to ``reply_timeout`` for the device's
  acknowledgement (the EV3 direct-command reply, the bridge's ``STATE`` with
  ``FLAG_STOPPED``); it returns whether the acknowledgement came. It is called from
  control steps, signal handlers and ``atexit``, so it never retries.
* :meth:`Link.close` (and the context-manager exit) must leave the wheels stopped, so
  it repeats the STOP until the device acknowledges it: at most ``stop_attempts``
  STOPs within ``stop_timeout`` [s], a late reply to an earlier attempt counting too.
  A STOP never acknowledged is logged as a warning and counted in
  :attr:`LinkStats.stops_unconfirmed`; the motors then still stop, by the device-side
  lease (the EV3's ``opOUTPUT_TIME_SPEED`` run time, the bridge firmware's watchdog)
  at most ``lease`` after the last motion command -- which is also what stops them
  when the serial link itself is lost. The bridge firmware grants at most its own
  ``max_ttl`` (500 ms) whatever ``lease`` asks for, slews its references, and latches
  an e-stop (pin or :meth:`Link.estop`) that only :meth:`Link.release` clears.

:class:`~vpf_gym.real.links.worker.LinkWorker` runs a link's exchanges in a thread of
their own (``RealRobotEnv`` does): the control loop never waits on the device to send a
command, the lease is refreshed while the agent computes, and an agent that gives no new
command within the lease gets an explicit STOP. :meth:`Link.read_state` measures the
wheels without a command (the fresh read at the end of a step).

Errors: transient I/O faults never raise from :meth:`Link.send_wheel_refs`; they are
counted in :attr:`Link.stats` and the call returns ``None`` (no fresh state). The port
is reopened automatically (at most every ``reconnect_interval`` [s]). Only
construction raises :class:`LinkError` (bad spec, port cannot be opened), and
:class:`ValueError` for a non-finite wheel speed.
"""

from __future__ import annotations

from typing import Any

from vpf_gym.real.links.base import Link, LinkError, LinkStats, WheelState
from vpf_gym.real.links.bridge import BridgeLink
from vpf_gym.real.links.ev3 import TIMESTAMP_JITTER, EV3DirectLink
from vpf_gym.real.links.serial_port import SerialLink
from vpf_gym.real.links.sim import SimLink

__all__ = [
    "TIMESTAMP_JITTER",
    "BridgeLink",
    "EV3DirectLink",
    "Link",
    "LinkError",
    "LinkStats",
    "SerialLink",
    "SimLink",
    "WheelState",
    "open_link",
    "parse_link_spec",
]

_SCHEMES = ("sim", "ev3", "bridge")


def parse_link_spec(spec: str) -> tuple[str, str]:
    """Split ``"ev3:/dev/rfcomm0"`` into ``("ev3", "/dev/rfcomm0")``; ``"sim"`` -> ``("sim", "")``.

    The URL part is everything after the first colon, so ``bridge:socket://h:5000`` and
    ``ev3:COM4`` work. Raises :class:`LinkError` naming the allowed forms.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise LinkError(
            f"link spec must be a non-empty string like 'ev3:/dev/rfcomm0', "
            f"'bridge:socket://localhost:5000' or 'sim', got {spec!r}"
        )
    scheme, sep, url = spec.strip().partition(":")
    scheme = scheme.lower()
    if scheme not in _SCHEMES:
        raise LinkError(
            f"unknown link type {scheme!r} in {spec!r}; allowed: "
            "'ev3:<port or URL>', 'bridge:<port or URL>', 'sim'"
        )
    if scheme == "sim":
        if url:
            raise LinkError(f"'sim' takes no port, got {spec!r}")
        return scheme, ""
    if not sep or not url:
        raise LinkError(
            f"{scheme!r} needs a port, e.g. '{scheme}:/dev/rfcomm0', "
            f"'{scheme}:COM3' or '{scheme}:socket://localhost:5000'; got {spec!r}"
        )
    return scheme, url


def open_link(spec: str | Link, **options: Any) -> Link:
    """Build a link from a spec string (``"ev3:..."``, ``"bridge:..."``, ``"sim"``) or
    return a :class:`Link` instance unchanged. Options go to the backend's constructor."""
    if isinstance(spec, Link):
        if options:
            raise TypeError("options cannot be applied to an already built Link")
        return spec
    scheme, url = parse_link_spec(spec)
    if scheme == "sim":
        return SimLink(**options)
    if scheme == "ev3":
        return EV3DirectLink(url, **options)
    return BridgeLink(url, **options)
