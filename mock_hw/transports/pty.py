"""A pseudo-terminal: the emulator holds the master, a client opens the slave path with pyserial.
The pty lives as long as the emulator; a client may close it and another open it again."""
from __future__ import annotations

import os
import select
import time
import tty
from typing import Callable

from .base import FdByteLink, Link, Transport, os_fd_io

NO_CLIENT_POLL_S = 0.01
"""While no client has the slave open the master reports hang-up continuously, so whether one
has opened it is polled at this interval."""


class PtyTransport(Transport):
    """`--pty`: raw pseudo-terminal; `url` is the slave path (e.g. /dev/pts/3)."""

    def __init__(self) -> None:
        self._open_pty()

    def _open_pty(self) -> None:
        self._master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, no CR/NL translation: bytes pass unchanged
        self.url = os.ttyname(slave)
        os.close(slave)  # the emulator keeps no slave open, so a client closing it is seen as hang-up
        os.set_blocking(self._master, False)
        self._link: FdByteLink | None = None

    def _client_present(self) -> bool:
        p = select.poll()
        p.register(self._master, select.POLLIN | select.POLLHUP)
        return not any(ev & select.POLLHUP for _, ev in p.poll(0))

    def accept(self, timeout_s: float) -> Link | None:
        deadline = time.monotonic() + timeout_s
        while not self._client_present():
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            time.sleep(min(left, NO_CLIENT_POLL_S))
        read, write = os_fd_io(self._master)
        self._link = FdByteLink(self._master, read, write, on_close=lambda: None)
        return self._link

    def reopen(self, on_new_url: Callable[[str], None]) -> None:
        """Closing a pty master is the only way to make its reader see the link end; the next host
        gets a new pty, announced before the old one closes (so it has another number)."""
        old_master, old_link = self._master, self._link
        self._open_pty()
        on_new_url(self.url)
        if old_link is not None:
            old_link.close()
        os.close(old_master)

    def close(self) -> None:
        if self._master >= 0:
            if self._link is not None:
                self._link.close()
            os.close(self._master)
            self._master = -1
