"""The simulated bridge firmware: the firmware's protocol core on a simulated robot.

:class:`SimBridgeFirmware` runs :class:`~vpf_gym.real.testing.bridge_core.BridgeCore`,
the state machine of ``firmware/bridge_core.c`` with its watchdog, at the firmware's
control rate; the wheel PID is the robot's own (:class:`~vpf_gym.real.sim_robot.SimDrive`).
"""

from __future__ import annotations

import math
import time

from vpf_gym.real.testing.bridge_core import BridgeCore, Measurement
from vpf_gym.real.testing.devices import SimDevice


class SimBridgeFirmware(SimDevice):
    """The bridge firmware: :class:`BridgeCore` and its watchdog over the robot's wheel PID."""

    def __init__(
        self,
        control_rate: int = 100,
        counts_per_rev: int = 360,
        limit_mrad: int = 15000,
        **kwargs: object,
    ) -> None:
        self.core = BridgeCore(control_rate, counts_per_rev, limit_mrad)
        self.counts_per_rev = counts_per_rev
        self.tick_period = 1.0 / control_rate
        clock = kwargs.get("clock", time.monotonic)
        self._t0: float = clock()  # type: ignore[operator]
        self._accepted = 0
        self._stops = 0
        super().__init__(**kwargs)  # type: ignore[arg-type]

    def _ms(self, now: float) -> int:
        return int((now - self._t0) * 1000.0) & 0xFFFFFFFF

    def _measure(self) -> Measurement:
        s = self.drive.snapshot()
        k = self.counts_per_rev / (2.0 * math.pi)
        return Measurement(
            round(s.tacho1 * k),
            round(s.tacho2 * k),
            max(-32767, min(32767, round(s.w1 * 1000))),
            max(-32767, min(32767, round(s.w2 * 1000))),
        )

    def _apply(self) -> None:
        self.drive.set_refs(self.core.ref1_mrad / 1000.0, self.core.ref2_mrad / 1000.0)

    def _tick(self, now: float) -> None:
        if self.core.tick(self._ms(now)):
            self._apply()
            self._watchdog_stop(now)

    def _on_bytes(self, data: bytes, now: float) -> None:
        for reply in self.core.feed(data, self._ms(now), self._measure()):
            self._send(reply, now)
        if self.core.set_refs_accepted != self._accepted:
            self._accepted = self.core.set_refs_accepted
            if self.core.lease_active:
                self._motion_command(now)
        self._apply()
        if self.core.stops_accepted != self._stops:
            self.host_stops += self.core.stops_accepted - self._stops
            self._stops = self.core.stops_accepted
