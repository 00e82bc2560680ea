"""SIGINT and SIGTERM as a stop request: the session finishes its stream, stops the discs and
closes the file instead of dying mid-write. A second signal interrupts at once."""
from __future__ import annotations

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Set by a signal (or by `request`); `signal_name` says which."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_number: int | None = None
        self._previous: dict = {}

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signal_number).name if self.signal_number else "request"

    def request(self, signal_number: int | None = None) -> None:
        self.signal_number = self.signal_number or signal_number
        self.event.set()

    def wait(self, timeout_s: float) -> bool:
        """True if a stop was requested within timeout_s (a backoff that a stop cuts short)."""
        return self.event.wait(timeout_s)

    def _handle(self, signum, frame) -> None:
        if self.event.is_set():
            raise KeyboardInterrupt
        self.request(signum)

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}
