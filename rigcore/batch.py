"""The one batch type that drivers yield, sessions write and estimators consume."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SampleBatch:
    """A block of consecutive samples of the three discs (columns: discs about body X, Y, Z).

    Every row is one sampling instant of all three accelerometers.
    """

    t_s: np.ndarray
    """(N,) float64: device time of each sample, unwrapped, in seconds."""
    accel_m_s2: np.ndarray
    """(N, 3) float64: accelerometer reading of each disc's sensor, m/s^2."""
    angle_rad: np.ndarray
    """(N, 3) float64: encoder angle of each disc relative to the body at that sample, in [0, 2 pi)."""
    disc_rate_rad_s: np.ndarray
    """(N, 3) float64: measured signed spin rate of each disc relative to the body, rad/s."""
    seq: np.ndarray
    """(N,) int64: sample sequence number (consecutive within a segment; gaps mean lost samples)."""
    host_time_s: float = field(default=math.nan)
    """Host clock (time.time()) when the batch was received; NaN for simulated or replayed data."""

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name, cols in (("accel_m_s2", 3), ("angle_rad", 3), ("disc_rate_rad_s", 3)):
            shape = getattr(self, name).shape
            if shape != (n, cols):
                raise ValueError(f"SampleBatch.{name} has shape {shape}, expected ({n}, {cols})")
        if self.seq.shape != (n,):
            raise ValueError(f"SampleBatch.seq has shape {self.seq.shape}, expected ({n},)")

    def __len__(self) -> int:
        return len(self.t_s)

    def slice(self, start: int, stop: int) -> "SampleBatch":
        """Rows start..stop-1 (views, no copy)."""
        return SampleBatch(
            self.t_s[start:stop],
            self.accel_m_s2[start:stop],
            self.angle_rad[start:stop],
            self.disc_rate_rad_s[start:stop],
            self.seq[start:stop],
            self.host_time_s,
        )

    @staticmethod
    def empty() -> "SampleBatch":
        z3 = np.empty((0, 3))
        return SampleBatch(np.empty(0), z3, z3.copy(), z3.copy(), np.empty(0, dtype=np.int64))

    @staticmethod
    def concat(batches: list["SampleBatch"]) -> "SampleBatch":
        """Rows of all batches in order; host_time_s of the last one."""
        if not batches:
            return SampleBatch.empty()
        return SampleBatch(
            np.concatenate([b.t_s for b in batches]),
            np.concatenate([b.accel_m_s2 for b in batches]),
            np.concatenate([b.angle_rad for b in batches]),
            np.concatenate([b.disc_rate_rad_s for b in batches]),
            np.concatenate([b.seq for b in batches]),
            batches[-1].host_time_s,
        )
