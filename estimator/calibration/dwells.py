"""Cutting a calibration sweep into dwells: runs of samples in which a disc's measured rate is
steady at one level, found from the per-sample `disc_rate_rad_s` alone (no schedule needed)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from rigcore.batch import SampleBatch

from .model import FitLimits

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Dwell:
    """Rows start..stop-1 of a sweep where one disc turns steadily at `rate_rad_s` (mean)."""

    disc: int
    start: int
    stop: int
    rate_rad_s: float
    windows: tuple[tuple[int, int], ...]
    """Consecutive row ranges covering the dwell, for the stationarity test."""

    @property
    def n_rows(self) -> int:
        return self.stop - self.start


def _breaks(batch: SampleBatch) -> np.ndarray:
    """(N,) bool: row i does not follow row i-1 (a sequence gap, a reboot or a time step back)."""
    n = len(batch)
    out = np.zeros(n, bool)
    if n:
        out[0] = True
        out[1:] = (np.diff(batch.seq) != 1) | (np.diff(batch.t_s) <= 0)
    return out


def find_dwells(batch: SampleBatch, disc: int, limits: FitLimits = FitLimits()) -> list[Dwell]:
    """The steady dwells of disc `disc` in `batch`, in time order."""
    n = len(batch)
    if n < 2:
        return []
    t, w = batch.t_s, batch.disc_rate_rad_s[:, disc]
    dt = float(np.median(np.diff(t)))
    half = max(1, int(math.ceil(limits.settle_s / dt))) if dt > 0 else 1
    size = 2 * half + 1
    spread = maximum_filter1d(w, size, mode="nearest") - minimum_filter1d(w, size, mode="nearest")
    brk = _breaks(batch)
    # a row within `half` rows of a break is not known to be steady
    near_break = maximum_filter1d(brk.astype(np.uint8), size, mode="constant", origin=0) > 0
    ok = (spread <= limits.rate_tolerance * np.abs(w)) & (np.abs(w) >= limits.min_rate_rad_s) & ~near_break
    dwells: list[Dwell] = []
    i = 0
    while i < n:
        if not ok[i]:
            i += 1
            continue
        start, level = i, w[i]
        i += 1
        while i < n and ok[i] and not brk[i] and abs(w[i] - level) <= limits.rate_tolerance * abs(level):
            i += 1
        dwell = _make(disc, start, i, t, w, limits)
        if dwell is not None:
            dwells.append(dwell)
    return dwells


def _make(disc: int, start: int, stop: int, t: np.ndarray, w: np.ndarray, limits: FitLimits) -> Dwell | None:
    rate = float(np.mean(w[start:stop]))
    turns = abs(rate) * (t[stop - 1] - t[start]) / TWO_PI
    if stop - start < 8 or turns < limits.min_dwell_turns:
        return None
    n_win = max(1, min(limits.windows_per_dwell, int(turns)))
    edges = np.linspace(start, stop, n_win + 1).round().astype(int)
    return Dwell(disc, start, stop, rate, tuple((int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])))


def rate_levels(disc_rates_rad_s, tolerance: float) -> list[float]:
    """Distinct |rate| levels among dwell rates (levels closer than `tolerance` relative merge)."""
    levels: list[float] = []
    for r in sorted(abs(float(x)) for x in disc_rates_rad_s):
        if not levels or r > levels[-1] * (1.0 + 2.0 * tolerance):
            levels.append(r)
    return levels
