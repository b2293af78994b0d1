"""The link interface: what every backend does (send wheel refs, read back, stop), its
errors, the wheel state it returns and the counters it keeps."""

from __future__ import annotations

import abc
import math
import threading
from dataclasses import dataclass

from vpf_gym.real.health import RttStats


class LinkError(RuntimeError):
    """A link that cannot be built or opened (bad spec, missing port, wrong device)."""


@dataclass(frozen=True)
class WheelState:
    """One measurement of the wheels, as received by the host.

    ``t`` is when the device measured, on the host's monotonic clock: from the device's
    own clock where it has one (the bridge's ``time_ms``, mapped to the host clock by the
    smallest offset seen over recent exchanges), else the middle of the exchange (EV3),
    or the simulation time (``SimLink``).
    """

    t: float  # [s] host monotonic time of the measurement (see above)
    tacho1: float  # [rad] right wheel angle since the link opened
    tacho2: float  # [rad] left wheel angle
    speed1: float  # [rad/s] measured right wheel speed
    speed2: float  # [rad/s] measured left wheel speed
    rtt: float  # [s] request -> reply round-trip time
    flags: int = 0  # backend flags (bridge: bridge_protocol.FLAG_*)
    received: float = math.nan  # [s] host monotonic time when the reply arrived
    # [s] the device's own clock at the measurement (bridge: time_ms / 1000); NaN where
    # it has none. Intervals between two states are exact on it, whatever the host's
    # mapping of it (``t``) did in between.
    device_t: float = math.nan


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
    write_timeouts: int = 0  # writes the OS did not take within the timeout (port kept)
    reconnects: int = 0  # successful reopenings of the port
    watchdog_trips: int = 0  # device-reported lease expiries (bridge)
    stop_acks: int = 0  # STOPs the device acknowledged
    stop_retries: int = 0  # STOPs repeated by close() because no acknowledgement came
    stops_unconfirmed: int = 0  # close()s whose STOP was never acknowledged (lease stops)
    saturated: int = 0  # device STATEs saying a reference was clipped (bridge)
    device_bad_frames: int = 0  # device STATEs saying it dropped a bad frame (bridge)
    device_resets: int = 0  # the device restarted (its clock went back), tachos re-anchored
    estopped: int = 0  # 1 while the device reports a latched e-stop (bridge), else 0
    last_rtt: float = math.nan  # [s]

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


class Link(abc.ABC):
    """Send wheel speed references, read the wheels back, stop safely."""

    identity = ""  # what the device said it is at open (firmware, brick name)

    def __init__(self) -> None:
        self.stats = LinkStats()
        self.rtt = RttStats()  # the round-trip time distribution
        self._latest: WheelState | None = None
        self._closed = False
        # every exchange holds it; re-entrant, as stop() may come from a signal handler
        self._lock = threading.RLock()

    def exclusive(self) -> threading.RLock:
        """The lock every exchange of this link holds (re-entrant): a caller holding it
        knows no other request goes out until it lets go (the I/O thread checks, under
        it, that its command is still current before sending it)."""
        return self._lock

    @abc.abstractmethod
    def send_wheel_refs(self, w1: float, w2: float) -> WheelState | None:
        """Command wheel speeds [rad/s] (1 = right, 2 = left) for one lease.

        Returns the state that came back with the reply, or ``None`` when no valid reply
        arrived in time (the fault is counted in :attr:`stats`).
        """

    def latest_state(self) -> WheelState | None:
        """The newest state received so far (may be old: compare ``state.t``)."""
        return self._latest

    def read_state(self) -> WheelState | None:
        """Measure the wheels now, changing no command (bounded by the reply timeout).

        The fresh read at the end of a control step (ros_control's read). Returns None
        when no valid reply came; the default returns :meth:`latest_state`.
        """
        return self.latest_state()

    def estop(self) -> bool:
        """Latch the device's emergency stop where it has one (the bridge's ESTOP: no
        later SET_REFS moves the motors until :meth:`release`), else one :meth:`stop`.
        Never raises; whether the device acknowledged it."""
        return self.stop()

    def release(self) -> bool:
        """Release a latched e-stop (the bridge refuses while its e-stop pin is active);
        whether the device reports it released. Links without one: True."""
        return True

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
