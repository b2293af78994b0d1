"""The OS transports a simulated device listens on: a pseudo-terminal or a TCP socket.

The device holds one end and the host opens :attr:`Endpoint.url` exactly as it opens a
real port: a ``/dev/pts/N`` path (like ``/dev/rfcomm0``) or ``socket://127.0.0.1:PORT``.
Reads poll with a timeout, writes never block (bytes nobody reads are lost, as on a
UART), and :meth:`Endpoint.unplug` pulls the cable.
"""

from __future__ import annotations

import os
import select
import socket
import time
import tty

WRITE_PATIENCE = 0.2  # [s] how long a pty write waits for the host to drain its buffer


class Endpoint:
    """The device's end of a transport; the host opens :attr:`url`."""

    url: str
    connections = 0  # how often a host connected (socket only; a pty cannot tell)

    def read(self, timeout: float) -> bytes:
        """Bytes from the host, waiting at most ``timeout`` [s] (b"" when none came)."""
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        """Bytes to the host; lost (as on a UART) when nobody is connected."""
        raise NotImplementedError

    def unplug(self, replug: bool = False) -> None:
        """Pull the cable; with ``replug`` the host may connect again (socket only)."""
        raise NotImplementedError

    def close(self) -> None:
        self.unplug()


class PtyEndpoint(Endpoint):
    """The device holds the master side; the host opens the slave path."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line discipline before the host configures it
        os.set_blocking(self._master, False)
        self.url = os.ttyname(self._slave)
        self.plugged = True
        self.lost_bytes = 0  # bytes dropped because the host did not read them in time

    def read(self, timeout: float) -> bytes:
        if not self.plugged:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select([self._master], [], [], timeout)
            return os.read(self._master, 4096) if ready else b""
        except (OSError, ValueError):
            return b""

    def write(self, data: bytes) -> None:
        """Write all of ``data``: ``os.write`` on a pty may take only part of it (the
        line discipline's buffer is full while the host is busy); the rest is written as
        the host drains it, for at most ``WRITE_PATIENCE`` [s], and only then dropped
        (counted in :attr:`lost_bytes`), as a UART loses what nobody reads."""
        if not self.plugged:
            return
        view = memoryview(data)
        deadline = time.monotonic() + WRITE_PATIENCE
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
                continue
            except BlockingIOError:
                pass
            except OSError:  # the host closed its end: nobody reads
                self.lost_bytes += len(view)
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                self.lost_bytes += len(view)
                return
            try:
                select.select([], [self._master], [], min(remaining, 0.01))
            except (OSError, ValueError):
                self.lost_bytes += len(view)
                return

    def unplug(self, replug: bool = False) -> None:
        # Closing the master removes the slave's path; the host sees EIO. The device
        # keeps its slave fd until close(), which keeps the pty's number taken: another
        # process's new pty cannot reappear under this path while the host retries.
        if replug:
            raise ValueError("a pty cannot be plugged back in: its path is gone for good")
        if self.plugged:
            self.plugged = False
            _close_fd(self._master)

    def close(self) -> None:
        self.unplug()
        if self._slave >= 0:
            _close_fd(self._slave)
            self._slave = -1  # the number may be reused: never close it twice


def _close_fd(fd: int) -> None:
    try:
        os.close(fd)
    except OSError:
        pass


class SocketEndpoint(Endpoint):
    """A TCP server on localhost accepting one host at a time (reconnects allowed)."""

    def __init__(self) -> None:
        self._server: socket.socket | None = socket.create_server(("127.0.0.1", 0))
        self._server.setblocking(False)
        self.url = f"socket://127.0.0.1:{self._server.getsockname()[1]}"
        self._conn: socket.socket | None = None

    def read(self, timeout: float) -> bytes:
        socks = [s for s in (self._conn, self._server) if s is not None]
        if not socks:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):
            return b""
        if self._server is not None and self._server in ready:
            try:
                conn, _ = self._server.accept()
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if self._conn is not None:
                    self._conn.close()
                self._conn = conn
                self.connections += 1
            except OSError:
                pass
        if self._conn is not None and self._conn in ready:
            try:
                data = self._conn.recv(4096)
            except OSError:
                data = b""
            if not data:
                self._conn.close()
                self._conn = None
            return data
        return b""

    def write(self, data: bytes) -> None:
        if self._conn is not None:
            try:
                self._conn.sendall(data)
            except OSError:
                pass

    def unplug(self, replug: bool = False) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if not replug and self._server is not None:
            self._server.close()
            self._server = None
