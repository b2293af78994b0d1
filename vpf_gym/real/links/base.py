"""The link interface: what every backend does (send wheel refs, read back, stop), its
errors, the wheel state it returns and the counters it keeps."""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass


class LinkError(RuntimeError):
    """A link that cannot be built or opened (bad spec, missing port, wrong device)."""


@dataclass(frozen=True)
class WheelState:
    """One measurement of the wheels, as received by the host."""

    t: float  # [s] host monotonic time when the reply arrived
    tacho1: float  # [rad] right wheel angle since the link opened
    tacho2: float  # [rad] left wheel angle
    speed1: float  # [rad/s] measured right wheel speed
    speed2: float  # [rad/s] measured left wheel speed
    rtt: float  # [s] request -> reply round-trip time
    flags: int = 0  # backend flags (bridge: bridge_protocol.FLAG_*)


@dataclass
class LinkStats:
    """Counters of a link's life; all monotonically increasing."""

    requests: int = 0  # motion/stop commands written
    replies: int = 0  # matching replies received
    timeouts: int = 0  # requests whose reply did not arrive within reply_timeout
    stale_replies: int = 0  # replies to an earlier request (arrived late), dropped
    crc_errors: int = 0  # frames with a bad CRC (bridge) dropped by the host
    framing_errors: int = 0  # undecodable frames / bytes discarded while resyncing
    device_crc_errors: int = 0  # CRC errors the device reports (bridge STATE)
    io_errors: int = 0  # OS-level read/write failures (cable pulled, port gone)
    reconnects: int = 0  # successful reopenings of the port
    watchdog_trips: int = 0  # device-reported lease expiries (bridge)
    stop_acks: int = 0  # STOPs the device acknowledged
    stop_retries: int = 0  # STOPs repeated by close() because no acknowledgement came
    stops_unconfirmed: int = 0  # close()s whose STOP was never acknowledged (lease stops)
    last_rtt: float = math.nan  # [s]

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


class Link(abc.ABC):
    """Send wheel speed references, read the wheels back, stop safely."""

    def __init__(self) -> None:
        self.stats = LinkStats()
        self._latest: WheelState | None = None
        self._closed = False

    @abc.abstractmethod
    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        """Command wheel speeds [rad/s] (1 = right, 2 = left) for one lease.

        Returns the state that came back with the reply, or ``None`` when no valid reply
        arrived in time (the fault is counted in :attr:`stats`).
        """

    def latest_state(self) -> WheelState | None:
        """The newest state received so far (may be old: compare ``state.t``)."""
        return self._latest

    @abc.abstractmethod
    def stop(self) -> bool:
        """Stop both wheels now: one STOP, waiting (bounded) for its acknowledgement.

        Best effort: never raises. Returns whether the device acknowledged the STOP.
        """

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """Whether the transport is currently open."""

    def close(self) -> None:
        """Stop the wheels (confirmed, see :meth:`_final_stop`), release the transport.

        Idempotent; never raises for a device that does not answer.
        """
        if self._closed:
            return
        try:
            self._final_stop()
        finally:
            self._closed = True
            self._release()

    def _final_stop(self) -> bool:
        """The STOP of :meth:`close`; backends with a transport retry until acknowledged."""
        return self.stop()

    def _release(self) -> None:  # noqa: B027 - optional hook, not abstract on purpose
        """Backend-specific cleanup after the final stop."""

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _check_speeds(w1: float, w2: float) -> tuple[float, float]:
        w1, w2 = float(w1), float(w2)
        if not (math.isfinite(w1) and math.isfinite(w2)):
            raise ValueError(f"wheel speeds must be finite, got w1={w1}, w2={w2}")
        return w1, w2
