"""The live status of a session on stderr: a tqdm bar with a status line on a terminal, plain
lines (one per update) for logs with --progress, nothing otherwise."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np
from tqdm import tqdm

UPDATE_INTERVAL_S = 0.25
"""The status is redrawn at most this often."""


@dataclass(frozen=True)
class Status:
    """A snapshot of a running session."""

    phase: str
    """'spin-up', 'recording', 'stopping' or 'reconnecting'."""
    elapsed_s: float
    """Wall time since the session began."""
    recorded_s: float
    """Device time recorded at speed."""
    samples: int
    rate_hz: float
    """Samples per second of wall time, over the last update interval."""
    gaps: int
    lost_rows: int
    crc_errors: int
    decode_errors: int
    """Every frame the decoder dropped (CRC, COBS, short, unknown, ...)."""
    disc_rate_rad_s: tuple[float, float, float] | None
    estimate: str = ""
    """The latest live estimate, formatted."""

    def line(self, duration_s: float) -> str:
        rates = ("disc " + " ".join(f"{r:+7.1f}" for r in self.disc_rate_rad_s) + " rad/s"
                 if self.disc_rate_rad_s is not None else "disc -")
        parts = [f"{self.phase:<10}", f"{self.elapsed_s:6.1f} s", f"rec {self.recorded_s:.1f}/{duration_s:g} s",
                 f"samples {self.samples}", f"{self.rate_hz:7.0f}/s", f"gaps {self.gaps} ({self.lost_rows} lost)",
                 f"crc {self.crc_errors}", f"dropped {self.decode_errors}", rates]
        if self.estimate:
            parts.append(self.estimate)
        return "  ".join(parts)


def format_estimate(method: str, accel_m_s2: np.ndarray, omega_rad_s: np.ndarray) -> str:
    """One estimate row as `method a=(x,y,z) m/s^2 w=(x,y,z) rad/s` (rate only if estimated)."""
    text = f"{method} a=({','.join(f'{v:+.3f}' for v in accel_m_s2)}) m/s^2"
    if np.all(np.isfinite(omega_rad_s)):
        text += f" w=({','.join(f'{v:+.3f}' for v in omega_rad_s)}) rad/s"
    return text


class StatusDisplay:
    """Shows `Status` snapshots. `mode`: 'bar' (terminal), 'lines' (logs) or 'off'."""

    def __init__(self, duration_s: float, mode: str, stream: TextIO | None = None) -> None:
        self.duration_s = duration_s
        self.mode = mode
        self.stream = stream or sys.stderr
        self._last = -math.inf
        self._bar = None
        if mode == "bar":
            self._bar = tqdm(total=duration_s, unit="s", file=self.stream, dynamic_ncols=True, leave=True,
                             bar_format="{percentage:3.0f}%|{bar:20}| {desc}", mininterval=0)

    @staticmethod
    def mode_for(stream: TextIO, progress: bool, quiet: bool) -> str:
        if quiet:
            return "off"
        if stream.isatty():
            return "bar"
        return "lines" if progress else "off"

    def due(self) -> bool:
        return self.mode != "off" and time.monotonic() - self._last >= UPDATE_INTERVAL_S

    def show(self, status: Status) -> None:
        self._last = time.monotonic()
        text = status.line(self.duration_s)
        if self._bar is not None:
            self._bar.n = min(status.recorded_s, self.duration_s)
            self._bar.set_description_str(text, refresh=False)
            self._bar.refresh()
        elif self.mode == "lines":
            print(f"rig acquire: {text}", file=self.stream, flush=True)

    def message(self, text: str) -> None:
        """A line of its own (an event worth telling), above the bar."""
        if self.mode == "off":
            return
        if self._bar is not None:
            self._bar.write(f"rig acquire: {text}", file=self.stream)
        else:
            print(f"rig acquire: {text}", file=self.stream, flush=True)

    def close(self, status: Status | None = None) -> None:
        if status is not None and self.mode != "off":
            self.show(status)
        if self._bar is not None:
            self._bar.close()
            self._bar = None
