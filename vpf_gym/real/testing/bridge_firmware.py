"""The simulated bridge firmware: the firmware's protocol core on a simulated robot.

:class:`SimBridgeFirmware` runs :class:`~vpf_gym.real.testing.bridge_core.BridgeCore`,
the state machine of ``firmware/bridge_core.c`` with its lease watchdog, reference slew
limit and latched e-stop, at the firmware's control rate; the wheel PID is the robot's
own (:class:`~vpf_gym.real.sim_robot.SimDrive`).

``boot_time`` [s] > 0 makes it an Arduino Uno that resets whenever the host opens the
port (socket transport: every new connection): the core restarts from power-on, the
tacho counters restart at zero, the motors are released and the board ignores the host
for ``boot_time`` (its bootloader), as the Uno's DTR auto-reset does.
:meth:`set_estop_pin` is the e-stop button's input.
"""

from __future__ import annotations

import math
import time

from vpf_gym.real.testing.bridge_core import (
    ACCEL_LIMIT,
    CONTROL_RATE,
    COUNTS_PER_REV,
    MAX_TTL_MS,
    SPEED_LIMIT_MRAD,
    BridgeCore,
    Measurement,
)
from vpf_gym.real.testing.devices import SimDevice


class SimBridgeFirmware(SimDevice):
    """The bridge firmware: :class:`BridgeCore` and its watchdog over the robot's wheel PID."""

    def __init__(
        self,
        control_rate: int = CONTROL_RATE,
        counts_per_rev: int = COUNTS_PER_REV,
        limit_mrad: int = SPEED_LIMIT_MRAD,
        max_ttl_ms: int = MAX_TTL_MS,
        accel_limit: int = ACCEL_LIMIT,
        boot_time: float = 0.0,
        **kwargs: object,
    ) -> None:
        self._config = (control_rate, counts_per_rev, limit_mrad, max_ttl_ms, accel_limit)
        self.core = BridgeCore(*self._config)
        self.counts_per_rev = counts_per_rev
        self.tick_period = 1.0 / control_rate
        self.boot_time = boot_time  # [s] bootloader time after each reset on open
        self.resets = 0  # resets on open (boot_time > 0)
        self.estop_pin = False
        self.estop_at = math.inf  # [s] the control tick (or message) that latched the e-stop
        clock = kwargs.get("clock", time.monotonic)
        self._t0: float = clock()  # type: ignore[operator]
        self._booting_until = -math.inf
        self._tacho_base = (0.0, 0.0)  # [rad] drive angles at the last reset
        self._accepted = 0
        self._stops = 0
        super().__init__(**kwargs)  # type: ignore[arg-type]

    def set_estop_pin(self, active: bool) -> None:
        """The e-stop input's level; the core latches it at its next control tick."""
        self.estop_pin = bool(active)

    def _ms(self, now: float) -> int:
        return int((now - self._t0) * 1000.0) & 0xFFFFFFFF

    def _measure(self) -> Measurement:
        s = self.drive.snapshot()
        k = self.counts_per_rev / (2.0 * math.pi)
        return Measurement(
            round((s.tacho1 - self._tacho_base[0]) * k),
            round((s.tacho2 - self._tacho_base[1]) * k),
            max(-32767, min(32767, round(s.w1 * 1000))),
            max(-32767, min(32767, round(s.w2 * 1000))),
        )

    def _apply(self) -> None:
        self.drive.set_refs(self.core.ref1_mrad / 1000.0, self.core.ref2_mrad / 1000.0)

    def _on_connect(self, now: float) -> None:
        if self.boot_time <= 0.0:
            return
        # DTR pulled low: the board resets, its counters and millis() restart
        self.resets += 1
        self.core = BridgeCore(*self._config)
        self._accepted = self._stops = 0
        self._t0 = now
        s = self.drive.snapshot()
        self._tacho_base = (s.tacho1, s.tacho2)
        self._booting_until = now + self.boot_time
        self._apply()

    def _tick(self, now: float) -> None:
        if now < self._booting_until:
            return
        before = (self.core.ref1_mrad, self.core.ref2_mrad)
        latched = self.core.estop_latched
        expired = self.core.tick(self._ms(now), self.estop_pin)
        if self.core.estop_latched and not latched:
            self.estop_at = now
        if expired:
            self._apply()
            self._watchdog_stop(now)
        elif (self.core.ref1_mrad, self.core.ref2_mrad) != before:
            self._apply()  # slewing towards the targets, or an e-stop

    def _on_bytes(self, data: bytes, now: float) -> None:
        if now < self._booting_until:
            self.ignored_bytes += len(data)  # the bootloader does not answer the host
            return
        latched = self.core.estop_latched
        for reply in self.core.feed(data, self._ms(now), self._measure()):
            self._send(reply, now)
        if self.core.estop_latched and not latched:
            self.estop_at = now
        if self.core.set_refs_accepted != self._accepted:
            self._accepted = self.core.set_refs_accepted
            if self.core.lease_active:
                self._motion_command(now)
        self._apply()
        if self.core.stops_accepted != self._stops:
            self._host_stop(now)
            self.host_stops += self.core.stops_accepted - self._stops
            self._stops = self.core.stops_accepted
