"""SIGINT and SIGTERM as a stop request: the session finishes its stream, stops the discs and
closes the file instead of dying mid-write. A second signal makes the stop urgent (what the
session waits for is cut short, the session record is still written); a third ends the
process at once (KeyboardInterrupt: the rows flushed so far are kept, as after a kill)."""
from __future__ import annotations

import os
import signal
import threading
from typing import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
ABORT_AFTER_SIGNALS = 3
"""The signal that ends the process at once, counting the one that requested the stop."""


class StopRequest:
    """Set by a signal (or by `request`); `signal_name` says which. `urgent` is set by a second
    signal (or `make_urgent`), which also calls the `on_urgent` callbacks.

    The handlers only count the signal and write its number to a pipe: a watcher thread does
    the rest, so that no lock the interrupted main thread may hold is ever taken in a handler."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.urgent = threading.Event()
        self.signal_number: int | None = None
        self._callbacks: list[Callable[[], None]] = []
        self._callbacks_lock = threading.Lock()
        self._signals = 0
        self._previous: dict = {}
        self._pipe: tuple[int, int] | None = None
        self._watcher: threading.Thread | None = None

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signal_number).name if self.signal_number else "request"

    def request(self, signal_number: int | None = None) -> None:
        self.signal_number = self.signal_number or signal_number
        self.event.set()

    def make_urgent(self) -> None:
        """Stop now: every `on_urgent` callback is called (once each, on this thread)."""
        self.urgent.set()
        with self._callbacks_lock:
            callbacks = list(self._callbacks)
        for callback in callbacks:
            callback()

    def on_urgent(self, callback: Callable[[], None]) -> None:
        """Call `callback` when the stop becomes urgent (at once if it is already)."""
        with self._callbacks_lock:
            self._callbacks.append(callback)
        if self.urgent.is_set():
            callback()

    def wait(self, timeout_s: float) -> bool:
        """True if a stop was requested within timeout_s (a backoff that a stop cuts short)."""
        return self.event.wait(timeout_s)

    def _handle(self, signum, frame) -> None:
        self._signals += 1
        if self._signals >= ABORT_AFTER_SIGNALS:
            raise KeyboardInterrupt
        os.write(self._pipe[1], bytes([signum]))

    def _watch(self, read_fd: int) -> None:
        while data := os.read(read_fd, 1):
            if not self.requested:
                self.request(data[0])
            else:
                self.make_urgent()
        os.close(read_fd)

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            self._pipe = os.pipe()
            self._watcher = threading.Thread(target=self._watch, args=(self._pipe[0],), name="stop-signals",
                                             daemon=True)
            self._watcher.start()
            self._previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}
        if self._pipe is not None:
            os.close(self._pipe[1])  # the watcher reads the end of the pipe and closes its end
            self._watcher.join()
            self._pipe = self._watcher = None
