"""The serial plumbing of the EV3 and bridge links: a pyserial port that survives being
unplugged (reopened on demand, faults counted) and the confirmed STOP of ``close()``."""

from __future__ import annotations

import abc
import logging
import math
import select
import threading
import time
from collections.abc import Callable
from typing import Any

from vpf_gym.real.links.base import Link, LinkError

logger = logging.getLogger(__name__)


class SerialLink(Link):
    """A pyserial port that survives being unplugged: reopen on demand, count faults.

    ``stop_timeout`` [s] and ``stop_attempts`` bound the confirmed STOP of
    :meth:`close` (see the module docstring).
    """

    def __init__(
        self,
        url: str,
        baudrate: int,
        reply_timeout: float,
        lease: float,
        reconnect_interval: float,
        open_timeout: float | None = None,
        stop_timeout: float = 1.0,
        stop_attempts: int = 3,
    ) -> None:
        super().__init__()
        if not url:
            raise LinkError("empty port URL; give e.g. /dev/rfcomm0, COM3 or socket://host:port")
        if not 0.0 < reply_timeout <= 5.0:
            raise ValueError(f"reply_timeout must be in (0, 5] s, got {reply_timeout}")
        if not 0.02 <= lease <= 10.0:
            raise ValueError(f"lease must be in [0.02, 10] s, got {lease}")
        if not 0.0 < stop_timeout <= 10.0:
            raise ValueError(f"stop_timeout must be in (0, 10] s, got {stop_timeout}")
        if isinstance(stop_attempts, bool) or not isinstance(stop_attempts, int):
            raise ValueError(f"stop_attempts must be an int in [1, 10], got {stop_attempts!r}")
        if not 1 <= stop_attempts <= 10:
            raise ValueError(f"stop_attempts must be an int in [1, 10], got {stop_attempts!r}")
        self.url = url
        self.baudrate = baudrate
        self.reply_timeout = reply_timeout
        self.lease = lease
        self.reconnect_interval = reconnect_interval
        self.stop_timeout = stop_timeout
        self.stop_attempts = stop_attempts
        self._port: Any = None
        self._sent = self._received = math.nan  # [s] the last accepted exchange
        self._last_open_attempt = -math.inf
        self._closers: list[threading.Thread] = []  # background closes of dropped ports
        if not self._open():
            raise LinkError(f"cannot open {url!r}: {self._open_error}")
        try:
            self._on_open()
        except BaseException:
            self._release()
            raise

    # ------------------------------------------------------------ port handling
    def _open(self) -> bool:
        try:
            import serial  # pyserial is an optional dependency (the "real" extra)
        except ModuleNotFoundError as exc:
            raise ModuleNotFoundError(
                f'the serial links need pyserial: pip install "vpf_gym[real]" (or '
                f'pip install ".[real]" in a checkout); link="sim" needs neither ({exc})',
                name=exc.name,
            ) from exc

        self._last_open_attempt = time.monotonic()
        try:
            port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0.0, write_timeout=self.reply_timeout
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._open_error = str(exc)
            return False
        self._port = port
        return True

    def _drop_port(self, exc: BaseException) -> None:
        logger.warning("link %s: I/O error (%s); will reopen", self.url, exc)
        self.stats.io_errors += 1
        port, self._port = self._port, None
        if port is not None:
            # Closing can block (pyserial's socket:// close sleeps 0.3 s "for quick
            # reconnects"); a control step must not, so close in the background
            # (the thread is joined by close()).
            closer = threading.Thread(
                target=_close_quietly, args=(port,), name=f"close-{self.url}", daemon=True
            )
            closer.start()
            self._closers = [t for t in self._closers if t.is_alive()] + [closer]

    def _ensure_open(self) -> bool:
        if self._port is not None:
            return True
        if self._closed:
            return False
        if time.monotonic() - self._last_open_attempt < self.reconnect_interval:
            return False
        if self._open():
            self.stats.reconnects += 1
            logger.info("link %s: reopened", self.url)
            try:
                self._on_open()
            except Exception as exc:  # a flaky device during resync
                self._drop_port(exc)
                return False
            return True
        return False

    def _on_open(self) -> None:
        """Hook run after each (re)open, e.g. to flush and handshake."""

    @property
    def connected(self) -> bool:
        return self._port is not None

    def _write(self, data: bytes) -> bool:
        import serial

        if not self._ensure_open():
            return False
        try:
            self._port.write(data)
            return True
        except serial.SerialTimeoutException:
            # the OS buffer stayed full for write_timeout (the device is not reading, or
            # this host was starved): the port itself is fine, so keep it; a partial
            # frame is ended by the next request's leading delimiter
            self.stats.write_timeouts += 1
            logger.warning("link %s: write timed out; request dropped", self.url)
            return False
        except (serial.SerialException, OSError) as exc:
            self._drop_port(exc)
            return False

    def _exchange(self, request: bytes, handle: Callable[[bytes], bool], timeout: float) -> bool:
        """Write ``request``, then feed the bytes received to ``handle`` until it accepts
        a reply (returns True) or ``timeout`` [s] passes; counts requests, replies,
        timeouts and the round-trip time in :attr:`stats`. Whether a reply was accepted.
        """
        sent_at = time.monotonic()
        self.stats.requests += 1
        if not self._write(request):
            return False
        if not self._read_until(handle, timeout):
            self.stats.timeouts += 1
            return False
        self.stats.replies += 1
        self._received = time.monotonic()
        self._sent = sent_at
        self.stats.last_rtt = self._received - sent_at
        self.rtt.add(self.stats.last_rtt)
        return True

    def _read_until(self, handle: Callable[[bytes], bool], timeout: float) -> bool:
        """Feed received bytes to ``handle`` until it returns True or ``timeout`` [s]."""
        import serial

        deadline = time.monotonic() + timeout
        while True:
            if self._port is None:
                return False
            try:
                waiting = self._port.in_waiting
                data = self._port.read(max(1, waiting)) if waiting else b""
            except (serial.SerialException, OSError) as exc:
                self._drop_port(exc)
                return False
            if data and handle(data):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            if not data:
                self._wait_readable(remaining)

    def _wait_readable(self, timeout: float) -> None:
        """Block until the port has bytes to read or ``timeout`` [s] passed.

        A port with a file descriptor (a serial device, a pty) is waited on with
        ``select``: the I/O thread sleeps until the reply's first bytes arrive, instead
        of waking every 2 ms to look (each wake-up asks a loaded machine for the CPU
        and the interpreter lock, which the control loop needs at the same moments).
        Other pyserial URLs (``socket://``, ``loop://``) have no common descriptor and
        are polled every 2 ms."""
        fileno = getattr(self._port, "fileno", None)
        if fileno is not None:
            try:
                select.select([fileno()], [], [], timeout)
                return
            except (OSError, ValueError, AttributeError):
                pass  # not a real descriptor (or gone): the next read reports it
        time.sleep(min(0.002, timeout))

    # ------------------------------------------------------------ stopping
    @abc.abstractmethod
    def _send_stop(self, timeout: float, earlier: tuple[int, ...]) -> tuple[int, bool]:
        """Send one STOP and wait up to ``timeout`` [s] for its acknowledgement.

        A reply to one of the ``earlier`` STOPs (their counters / sequence numbers)
        counts as an acknowledgement too. Returns (this STOP's counter, acknowledged).
        Called with the lock held.
        """

    def stop(self) -> bool:
        """One STOP, waiting up to ``reply_timeout`` for the device's acknowledgement.

        Never retries (control steps, signal handlers and ``atexit`` call this) and
        never raises; returns whether the device acknowledged it.
        """
        try:
            with self._lock:
                _, acked = self._send_stop(self.reply_timeout, ())
                if acked:
                    self.stats.stop_acks += 1
                return acked
        except Exception:  # stop must never raise (signal/atexit paths)
            logger.exception("link %s: stop failed", self.url)
            return False

    def _final_stop(self) -> bool:
        """The STOP of :meth:`close`: repeated until the device acknowledges it.

        At most ``stop_attempts`` STOPs within ``stop_timeout`` [s], each waiting for its
        share of the remaining time; a late reply to an earlier attempt counts. If none
        is acknowledged (device silent, cable gone) this logs a warning and counts
        ``stats.stops_unconfirmed``: the motors then stop by the device-side lease
        (EV3 run time / bridge watchdog) at most ``lease`` [s] after the last motion
        command, the same mechanism that covers a lost serial link.
        """
        deadline = time.monotonic() + self.stop_timeout
        sent: list[int] = []
        try:
            with self._lock:
                for attempt in range(self.stop_attempts):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    if attempt:
                        self.stats.stop_retries += 1
                    share = remaining / (self.stop_attempts - attempt)
                    token, acked = self._send_stop(share, tuple(sent))
                    if acked:
                        self.stats.stop_acks += 1
                        return True
                    sent.append(token)
        except Exception:  # close must not raise for a broken device
            logger.exception("link %s: stop on close failed", self.url)
        self.stats.stops_unconfirmed += 1
        logger.warning(
            "link %s: STOP on close not acknowledged (%d sent within %.2f s); the device's "
            "lease stops the motors at most %.2f s after the last command",
            self.url,
            len(sent),
            self.stop_timeout,
            self.lease,
        )
        return False

    def _release(self) -> None:
        with self._lock:
            if self._port is not None:
                try:
                    self._port.close()
                except Exception:
                    pass
                self._port = None
            closers, self._closers = self._closers, []
        for closer in closers:  # a dropped port's background close (bounded: ~0.3 s)
            closer.join(1.0)
            if closer.is_alive():
                logger.warning("link %s: closing a dropped port did not finish", self.url)


def _close_quietly(port: Any) -> None:
    try:
        port.close()
    except Exception:  # a dead port may fail to close in any way
        logger.debug("closing a dead port failed", exc_info=True)
