"""How many rows a session lost and why, against the share `--max-loss` allows: the numbers of
its `stop` event and the last line of `rig acquire` when the share is exceeded."""
from __future__ import annotations

from dataclasses import dataclass, field

NOT_LOSSES = ("frames_ok", "bytes_in", "duplicate_frames")
"""Decoder counters that do not count dropped frames."""


@dataclass(frozen=True)
class Loss:
    """Rows missing from what the rig sampled, by where they went missing."""

    stored_rows: int
    gaps: int
    """Jumps of the sequence within a stream."""
    gap_rows: int
    reconnect_gaps: int
    """Jumps of the sequence across a reconnection to the same boot of the rig."""
    reconnect_rows: int
    not_written_rows: int = 0
    """Rows taken from the driver that found no room in the log (disk full)."""
    decoder_drops: dict[str, int] = field(default_factory=dict)
    """Frames the driver's decoder dropped, by counter (crc_errors, incomplete_rows, ...)."""
    overrun_reported: bool = False
    """The rig flagged TX_OVERRUN: its link could not carry every row."""

    @property
    def lost_rows(self) -> int:
        return self.gap_rows + self.reconnect_rows + self.not_written_rows

    @property
    def fraction(self) -> float:
        """Lost rows over the rows the rig sampled while streaming (stored + lost)."""
        total = self.stored_rows + self.lost_rows
        return self.lost_rows / total if total else 0.0

    def exceeds(self, max_loss: float) -> bool:
        return self.lost_rows > 0 and self.fraction > max_loss

    def causes(self) -> list[str]:
        """Where the rows went, one phrase per way, each with the evidence the session has."""
        out = []
        if self.gap_rows:
            why = []
            if self.overrun_reported:
                why.append("the rig reported TX_OVERRUN: the link did not carry its rows")
            dropped = {k: v for k, v in sorted(self.decoder_drops.items()) if v}
            if dropped:
                why.append(f"the decoder dropped {sum(dropped.values())} frames: "
                           f"{', '.join(f'{k} {v}' for k, v in dropped.items())}")
            out.append(f"{self.gap_rows} in {self.gaps} gaps" + (f" ({'; '.join(why)})" if why else ""))
        if self.reconnect_rows:
            out.append(f"{self.reconnect_rows} across {self.reconnect_gaps} reconnection"
                       f"{'s' if self.reconnect_gaps != 1 else ''} (while the link was down)")
        if self.not_written_rows:
            out.append(f"{self.not_written_rows} not written (no room in the output)")
        return out

    def line(self, path, max_loss: float) -> str:
        """The verdict, for a session that lost more than `max_loss`."""
        return (f"{path}: LOSS: {self.lost_rows} of {self.stored_rows + self.lost_rows} rows lost "
                f"({self.fraction:.3%}, more than --max-loss {max_loss:g}): {'; '.join(self.causes())}")

    def detail(self) -> dict:
        """JSON-able facts for the stop event."""
        return {"lost_in_gaps": self.gap_rows, "lost_across_reconnects": self.reconnect_rows,
                "loss_fraction": self.fraction, "loss_causes": self.causes()}
