"""python-can's `slcan` interface with a receive path that takes every byte waiting at once.

Upstream `slcanBus._read` (python-can 4.6.1, the latest release) reads one byte per
`serial.read(1)` call until a line ends: about 12 500 frames/s at best on this machine, and
rows are lost as soon as another process competes for the cores. python-can's issue 2027 /
pull request 2028 reads everything waiting instead; until a release has it, `SlcanBus` does
the same and nothing else: the ASCII protocol, the commands and the frame parsing stay
upstream's. It also takes `data_bitrate` (2 or 5 Mbit/s, the `Y2`/`Y5` of the CANable 2.0
firmware's CAN FD dialect, which upstream reaches only through a `can.BitTimingFd`).
"""
from __future__ import annotations

import re
from collections import deque

import serial
from can import CanProtocol
from can.exceptions import error_check
from can.interfaces.slcan import slcanBus

_LINE = re.compile(rb"[^\r\a]*[\r\a]")
"""One reply or frame line with its terminator (CR, or BEL for an error), as upstream splits."""


class SlcanBus(slcanBus):
    """`slcanBus` reading `in_waiting` bytes per call; complete lines are kept in arrival order."""

    def __init__(self, channel: str, *, data_bitrate: int | None = None, **kwargs) -> None:
        self._lines: deque[str] = deque()
        super().__init__(channel, **kwargs)
        if data_bitrate:
            self.set_bitrate(kwargs.get("bitrate") or 1_000_000, data_bitrate)
            self._can_protocol = CanProtocol.CAN_FD

    def _read(self, timeout: float | None) -> str | None:
        """The next line, as upstream's `_read` returns it (terminator included), or None when
        none is complete within `timeout`."""
        if self._lines:  # most calls: a line read before is waiting
            return self._lines.popleft()
        deadline = serial.Timeout(timeout)
        port = self.serialPortOrig
        with error_check("Could not read from serial device"):
            while not self._lines:
                waiting = port.in_waiting
                if waiting:
                    self._split(port.read(waiting))
                elif timeout != 0:
                    self._split(port.read(1))  # blocks for the port's timeout at most
                if self._lines or deadline.expired():
                    break
        return self._lines.popleft() if self._lines else None

    def _split(self, data: bytes) -> None:
        if not data:
            return
        self._buffer += data
        end = 0
        for m in _LINE.finditer(self._buffer):
            self._lines.append(m.group().decode())
            end = m.end()
        del self._buffer[:end]

    def flush(self) -> None:
        self._lines.clear()
        super().flush()
