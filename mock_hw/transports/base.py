"""What the emulator's loop needs from a link to one host, whatever carries it: queue units to
send (bytes for byte-stream links, `can.Message` for CAN links), drain them without blocking,
receive what the host sent, and wait for either. A transport hands out one link per client."""
from __future__ import annotations

import os
import selectors
from abc import ABC, abstractmethod
from typing import Callable

BYTES_LOW_WATER = 64 * 1024
"""A byte link takes more data from the emulator only while less than this is queued: the model
clock then runs no faster than the link carries the data."""

READ_CHUNK = 64 * 1024


class LinkClosed(Exception):
    """The host closed the link, or it was lost."""


class Link(ABC):
    """One connected host. Never blocks except in `wait`."""

    @abstractmethod
    def wait(self, timeout_s: float) -> None:
        """Return when something may be read, when queued output can drain, or after timeout_s."""

    @abstractmethod
    def receive(self) -> list:
        """Everything the host sent since the last call (non-blocking); raises LinkClosed."""

    @abstractmethod
    def send(self, units: list) -> None:
        """Queue units for sending and write what the link takes now; raises LinkClosed."""

    @abstractmethod
    def has_room(self) -> bool:
        """True while little enough is queued that the emulator may produce more."""

    @abstractmethod
    def discard_output(self) -> None:
        """Forget everything queued but not yet written (the host is gone or the rig rebooted)."""

    @abstractmethod
    def close(self) -> None:
        """Close this link (the host sees the connection end)."""


class Transport(ABC):
    """Where hosts connect: hands out one `Link` at a time."""

    url: str
    """What a client opens (a pty path or a socket:// URL); may change after `reopen`."""

    @abstractmethod
    def accept(self, timeout_s: float) -> Link | None:
        """The next connected host, or None if none connected within timeout_s."""

    def reopen(self, on_new_url: Callable[[str], None]) -> None:
        """After the emulator closed a link on purpose: be ready for the next host (a pty makes a
        new terminal and reports its path through on_new_url; a listening socket needs nothing)."""

    @abstractmethod
    def close(self) -> None:
        """Stop listening and release everything."""


class FdByteLink(Link):
    """A byte-stream link on a non-blocking file descriptor (pty master or connected socket)."""

    def __init__(self, fd: int, read: Callable[[int], bytes], write: Callable[[memoryview], int],
                 on_close: Callable[[], None]) -> None:
        self._fd = fd
        self._read = read
        self._write = write
        self._on_close = on_close
        self._out = bytearray()
        self._closed = False
        self._sel = selectors.DefaultSelector()
        self._sel.register(fd, selectors.EVENT_READ)
        self._watching_write = False

    def wait(self, timeout_s: float) -> None:
        want_write = bool(self._out)
        if want_write != self._watching_write:
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if want_write else 0)
            self._sel.modify(self._fd, events)
            self._watching_write = want_write
        self._sel.select(max(timeout_s, 0.0))
        if want_write:
            self._flush()

    def receive(self) -> list:
        chunks: list[bytes] = []
        while True:
            try:
                data = self._read(READ_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # EIO from a pty master whose slave was closed, ECONNRESET
                if chunks:
                    break  # what the host sent last still counts; the next call reports the end
                raise LinkClosed(str(exc)) from exc
            if not data:
                if chunks:
                    break
                raise LinkClosed("end of stream")
            chunks.append(data)
            if len(data) < READ_CHUNK:
                break
        return chunks

    def send(self, units: list) -> None:
        for u in units:
            self._out += u
        self._flush()

    def _flush(self) -> None:
        view = memoryview(self._out)
        sent = 0
        try:
            while sent < len(view):
                n = self._write(view[sent:sent + READ_CHUNK])
                if not n:
                    break
                sent += n
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            raise LinkClosed(str(exc)) from exc
        finally:
            view.release()
            del self._out[:sent]

    def has_room(self) -> bool:
        return len(self._out) < BYTES_LOW_WATER

    def queued_bytes(self) -> int:
        return len(self._out)

    def discard_output(self) -> None:
        self._out.clear()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sel.close()
            self._on_close()


def os_fd_io(fd: int) -> tuple[Callable[[int], bytes], Callable[[memoryview], int]]:
    """read/write callables for a raw file descriptor."""
    return (lambda n: os.read(fd, n)), (lambda b: os.write(fd, b))
