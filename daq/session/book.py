"""Bookkeeping of the rows a session records: segments (a reboot restarts the rig's sequence and
clock; a reconnect starts a new stream), gaps in the sequence (within a stream, as the driver
reports them, and across a reconnection to the same boot, which no driver sees), when every
disc is at speed, and how much device time has been recorded at speed. Pure: rows and the
driver's events in, findings out."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.events import EventKind, RigEvent, SeqJump

AT_SPEED_MIN_RAD_S = 1.0
"""The at-speed tolerance is never tighter than this (a disc's rate ripples)."""


@dataclass(frozen=True)
class Finding:
    """Something the rows show: `kind` is 'reboot', 'gap' or 'at_speed'; `t_s` the device time
    of the row concerned; `detail` JSON-able facts."""

    kind: str
    t_s: float
    detail: dict


def at_speed_index(disc_rates_rad_s: np.ndarray, target_rates_rad_s, tolerance: float) -> int | None:
    """First row at which every disc is within tolerance of its signed target, or None."""
    target = np.asarray(target_rates_rad_s, dtype=np.float64)
    tol = np.maximum(tolerance * np.abs(target), AT_SPEED_MIN_RAD_S)
    ok = np.all(np.abs(disc_rates_rad_s - target) <= tol, axis=1)
    hits = np.flatnonzero(ok)
    return int(hits[0]) if len(hits) else None


class StreamBook:
    """Follows the recorded rows batch by batch (call `observe` before writing a batch)."""

    def __init__(self, tolerance: float) -> None:
        self.tolerance = tolerance
        self.segment = 0
        self.gaps = 0
        self.lost_rows = 0
        """Rows missing from the rig's sequence: in gaps, and across reconnections."""
        self.reconnect_gaps = 0
        self.reconnect_lost_rows = 0
        """The part of `gaps` and `lost_rows` across reconnections."""
        self.rows = 0
        self.at_speed = False
        self._last_seq: int | None = None
        self._last_t_s: float | None = None
        self._spin_start_t_s: float | None = None
        self._recorded_before_s = 0.0
        """Recorded time of earlier segments (or of this one before it fell out of speed)."""
        self._record_start_t_s: float | None = None
        self._before_link_loss: tuple[int, float] | None = None
        """(last seq, last device time) of the stream before a reconnect, until its next row."""

    # -- what happened -----------------------------------------------------------------------
    @property
    def recorded_s(self) -> float:
        """Device time recorded at speed, over every segment."""
        if self._record_start_t_s is None or self._last_t_s is None:
            return self._recorded_before_s
        return self._recorded_before_s + (self._last_t_s - self._record_start_t_s)

    @property
    def spin_up_s(self) -> float:
        """Device time since this segment's spin-up began (0 before its first row)."""
        if self._spin_start_t_s is None or self._last_t_s is None:
            return 0.0
        return self._last_t_s - self._spin_start_t_s

    @property
    def last_t_s(self) -> float:
        return math.nan if self._last_t_s is None else self._last_t_s

    # -- transitions --------------------------------------------------------------------------
    def new_stream(self) -> None:
        """A new stream after a reconnect: a new segment that spins up again. If its first row
        shows the rig's counters went back meanwhile, that is a 'reboot' finding too (with
        `during_link_loss`: the segment is new already); if they went on past the next row, the
        rows between are a 'gap' finding (`across_reconnect`)."""
        if self._last_seq is not None and self._last_t_s is not None:
            self._before_link_loss = (self._last_seq, self._last_t_s)
        self._close_segment()
        self.segment += 1

    def _close_segment(self) -> None:
        self._recorded_before_s = self.recorded_s
        self._record_start_t_s = None
        self._spin_start_t_s = None
        self._last_seq = None
        self._last_t_s = None
        self.at_speed = False

    def observe(self, batch: SampleBatch, target_rates_rad_s, driver_events: Sequence[RigEvent] = ()) -> list[Finding]:
        """What `batch` shows (in row order), given the driver's events up to it (its gap or reboot
        comes just before it). A 'reboot' finding means the batch starts a new segment (the caller
        starts one in the log before writing it)."""
        out: list[Finding] = []
        n = len(batch)
        if not n:
            return out
        first_seq, first_t = int(batch.seq[0]), float(batch.t_s[0])
        if self._before_link_loss is not None:
            last_seq, last_t = self._before_link_loss
            self._before_link_loss = None
            jump = SeqJump(last_seq, last_t, first_seq, first_t)
            if first_seq <= last_seq or first_t < last_t:
                out.append(self._reboot(jump, during_link_loss=True))
            elif jump.missing > 0:
                self.reconnect_gaps += 1
                self.reconnect_lost_rows += jump.missing
                out.append(self._gap(jump, across_reconnect=True))
        for e in driver_events:
            if e.jump is None:
                continue
            if e.kind == EventKind.REBOOT:
                self._close_segment()
                self.segment += 1
                out.append(self._reboot(e.jump))
            elif e.kind == EventKind.GAP:
                out.append(self._gap(e.jump))
        if self._spin_start_t_s is None:
            self._spin_start_t_s = first_t
        if not self.at_speed:
            i = at_speed_index(batch.disc_rate_rad_s, target_rates_rad_s, self.tolerance)
            if i is not None:
                self.at_speed = True
                self._record_start_t_s = float(batch.t_s[i])
                out.append(Finding("at_speed", self._record_start_t_s, {
                    "disc_rate_rad_s": [float(r) for r in batch.disc_rate_rad_s[i]],
                    "spin_up_s": self._record_start_t_s - self._spin_start_t_s, "segment": self.segment}))
        self._last_seq = int(batch.seq[-1])
        self._last_t_s = float(batch.t_s[-1])
        self.rows += n
        return out

    def _gap(self, jump: SeqJump, **flags: bool) -> Finding:
        self.gaps += 1
        self.lost_rows += jump.missing
        return Finding("gap", jump.first_t_s, {"from_seq": jump.last_seq + 1, "missing": jump.missing,
                                               "after_t_s": jump.last_t_s, "segment": self.segment, **flags})

    def _reboot(self, jump: SeqJump, **flags: bool) -> Finding:
        return Finding("reboot", jump.first_t_s, {"segment": self.segment, "last_seq": jump.last_seq,
                                                  "first_seq": jump.first_seq, **flags})
