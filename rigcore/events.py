"""What a driver reports beside the rows: one typed event per happening, which a session logs as
it is (docs/acquisition.md, "Events"); nobody reads an event's text to learn what it was."""
from __future__ import annotations

import enum
from dataclasses import dataclass


class EventKind(enum.StrEnum):
    """The kinds of driver event (their values are the `kind` of the log's `/events` rows)."""

    GAP = "gap"
    """The rig's sequence jumped forward: rows lost (`jump` says which)."""
    DUPLICATE = "duplicate"
    """Rows repeating ones already delivered were dropped."""
    REBOOT = "reboot"
    """The rig's sequence or clock restarted (`jump`: from where to where)."""
    FAULT = "fault"
    """A STATUS raised fault flags (`faults`) other than the watchdog's."""
    WATCHDOG = "watchdog"
    """A STATUS raised the WATCHDOG flag: the rig stopped, no host frame came for 500 ms."""
    LATCHED_FAULT = "latched_fault"
    """Fault flags the rig reported before answering this link's first HELLO (left from before)."""
    DECODER_ERROR = "decoder_error"
    RETRY = "retry"
    CLOSE_FAILED = "close_failed"


@dataclass(frozen=True)
class SeqJump:
    """Where the rig's row numbering broke: its last row before and its first row after (sequence
    numbers unwrapped, device times in seconds, as in the batches)."""

    last_seq: int
    last_t_s: float
    first_seq: int
    first_t_s: float

    @property
    def missing(self) -> int:
        """Rows skipped (in a gap)."""
        return self.first_seq - self.last_seq - 1


@dataclass(frozen=True)
class RigEvent:
    """One thing a driver saw: `detail` is the one-line message for people; what code needs is
    in the typed fields."""

    host_time_s: float
    kind: EventKind
    detail: str
    jump: SeqJump | None = None
    """For GAP and REBOOT: the rows either side (the batch after the event starts with the first)."""
    faults: frozenset[str] = frozenset()
    """For FAULT, WATCHDOG and LATCHED_FAULT: the names of the flags new in that STATUS."""
