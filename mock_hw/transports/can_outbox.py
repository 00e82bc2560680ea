"""Frames waiting for the CAN bus. Commands, replies and status (ids below the sample rows')
go before queued rows, as on a bus where the lower id wins arbitration: a reply is not stuck
behind a second of sample rows."""
from __future__ import annotations

from collections import deque

import can

from wire import CanId

FRAMES_LOW_WATER = 256
"""A CAN link takes more rows from the emulator only while fewer frames than this wait."""


class CanOutbox:
    """Two FIFOs: control frames first, then row frames (each class keeps its order)."""

    def __init__(self) -> None:
        self._control: deque[can.Message] = deque()
        self._rows: deque[can.Message] = deque()

    def extend(self, frames: list[can.Message]) -> None:
        for f in frames:
            (self._rows if f.arbitration_id >= CanId.ROW_TIME else self._control).append(f)

    def popleft(self) -> can.Message:
        return self._control.popleft() if self._control else self._rows.popleft()

    def __len__(self) -> int:
        return len(self._control) + len(self._rows)

    def has_room(self) -> bool:
        return len(self._rows) < FRAMES_LOW_WATER

    def clear(self) -> None:
        self._control.clear()
        self._rows.clear()
