"""STOP on the way out: at interpreter exit and on SIGINT, SIGTERM and SIGHUP.

:class:`StopGuard` calls ``stop()`` (the link's STOP) when the process exits or one of
those signals arrives, then chains to the handler that was there before: a Python
callable is called; ``SIG_DFL`` does the default (SIGINT: ``KeyboardInterrupt``;
SIGTERM/SIGHUP: the process dies by the signal); ``SIG_IGN`` stays ignored after the
STOP. A handler installed outside Python (``getsignal`` is None) can neither be chained
to nor restored: that signal is left alone. Signal handlers can only be installed from
the main thread; elsewhere only the exit hook is.
"""

from __future__ import annotations

import atexit
import signal
import threading
from collections.abc import Callable
from typing import Any

SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")  # SIGHUP does not exist on Windows


class StopGuard:
    """Run ``stop`` at exit and on SIGINT/SIGTERM/SIGHUP until :meth:`release`.

    ``stop`` should be cheap and must not raise; ``signals`` False installs the exit
    hook only (e.g. when the caller manages signals itself).
    """

    def __init__(self, stop: Callable[[], None], signals: bool = True) -> None:
        self._stop = stop
        self._active = True
        atexit.register(self._at_exit)
        # signum -> (previous handler, ours), for release() to restore
        self.handlers: dict[int, tuple[Any, Any]] = {}
        if signals and threading.current_thread() is threading.main_thread():
            for signum in [getattr(signal, n) for n in SIGNALS if hasattr(signal, n)]:
                self._install(signum)

    def _at_exit(self) -> None:
        if self._active:
            self._stop()

    def _install(self, signum: int) -> None:
        previous = signal.getsignal(signum)
        if previous is None:
            return

        def on_signal(signum: int, frame: Any) -> None:
            if self._active:
                self._stop()
            if callable(previous):
                previous(signum, frame)
            elif previous == signal.SIG_DFL:
                if signum == signal.SIGINT:
                    raise KeyboardInterrupt
                signal.signal(signum, signal.SIG_DFL)
                signal.raise_signal(signum)  # terminates, as without the guard

        self.handlers[signum] = (previous, on_signal)
        signal.signal(signum, on_signal)

    def release(self) -> None:
        """Stop guarding; give back the handlers that are still ours. Idempotent."""
        self._active = False
        atexit.unregister(self._at_exit)
        if threading.current_thread() is threading.main_thread():
            for signum, (previous, ours) in self.handlers.items():
                # only if still ours: a handler installed after the guard's stays
                if signal.getsignal(signum) is ours:
                    signal.signal(signum, previous)
        self.handlers = {}
