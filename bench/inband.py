"""The in-band error of an estimate on real motion.

A rotating accelerometer carries the body's acceleration at the disc frequency, so content of the
motion near or above half of it cannot come out of any estimate: "in band" means the error is
low-passed below w / (4 pi) (8 Hz at 100 rad/s), with truth and estimate filtered alike, so an
estimate is neither credited nor blamed for content it cannot carry.

How: each method's valid estimates are split into runs at every gap longer than a few of its
output intervals; each run is interpolated onto a common 200 Hz lattice over its whole span, its
error against the truth there is filtered with a zero-phase 4th-order Butterworth low-pass at the
band edge, and scored on the grid (from the warm-up to a second before the end) except the first
and last EDGE_S of each run (the filter's start-up). Two methods are compared on the
grid points where both have a filtered error, so a method gains nothing by leaving hard stretches
out: what it leaves out is left out of the other's score too, and the shared coverage says how
much that was.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scenes import SimRun

GRID_HZ = 200.0
EDGE_S = 0.125
"""Dropped at each end of a run of valid estimates (about one period at the band edge)."""
ORDER = 4


def band_edge_hz(run: SimRun) -> float:
    """w / (4 pi) of the slowest spinning disc."""
    rates = [abs(r) for r in run.scene.rig.disc_rates_rad_s if r != 0.0]
    return min(rates) / (4.0 * math.pi)


def grid(run: SimRun, warmup_s: float = 1.0) -> np.ndarray:
    """The common grid of a run: GRID_HZ from warmup_s to a second before the end."""
    return np.arange(warmup_s, run.duration_s - 1.0, 1.0 / GRID_HZ)


def filtered_error(run: SimRun, t_s: np.ndarray, accel: np.ndarray, valid: np.ndarray, fc_hz: float,
                   at: np.ndarray) -> np.ndarray:
    """(len(at), 3) the low-passed error of the valid estimates at the grid instants `at`; NaN
    where it is not defined (outside runs of valid estimates, or within EDGE_S of their ends)."""
    from scipy.signal import butter, sosfiltfilt  # imported here: slow to import, only the bench needs it

    out = np.full((len(at), 3), np.nan)
    tv, av = t_s[valid], accel[valid]
    if len(tv) < 4:
        return out
    step = float(np.median(np.diff(tv)))
    breaks = np.flatnonzero(np.diff(tv) > max(3.0 * step, 0.03)) + 1
    dt = at[1] - at[0]
    sos = butter(ORDER, fc_hz, fs=1.0 / dt, output="sos")
    for a, b in zip(np.r_[0, breaks], np.r_[breaks, len(tv)]):
        t0, t1 = tv[a], tv[b - 1]
        inside = np.flatnonzero((at >= t0 + EDGE_S) & (at <= t1 - EDGE_S))
        # filtered over the whole run on the grid's lattice: the grid's own ends are not the filter's
        k0, k1 = math.ceil((t0 - at[0]) / dt), math.floor((t1 - at[0]) / dt)
        if b - a < 4 or t1 - t0 < 2 * EDGE_S + 0.1 or len(inside) == 0 or k1 - k0 < 3 * (2 * ORDER + 1):
            continue
        g = at[0] + dt * np.arange(k0, k1 + 1)
        err = np.column_stack([np.interp(g, tv[a:b], av[a:b, i]) for i in range(3)]) - run.truth_accel_m_s2(g)
        out[inside] = sosfiltfilt(sos, err, axis=0)[inside - k0]
    return out


@dataclass(frozen=True)
class InBand:
    """A method's in-band RMS error per axis next to the reference's on the same grid points."""

    rms_m_s2: np.ndarray
    reference_rms_m_s2: np.ndarray
    coverage: float
    """Fraction of the grid where both are scored."""

    @property
    def ratio(self) -> np.ndarray:
        return self.rms_m_s2 / self.reference_rms_m_s2


def compare(run: SimRun, est, reference, warmup_s: float = 1.0) -> InBand:
    """In-band error of `est` and of `reference` (Estimates) on their common scored grid points."""
    fc = band_edge_hz(run)
    at = grid(run, warmup_s)
    a = filtered_error(run, est.t_s, est.accel_m_s2, est.valid, fc, at)
    b = filtered_error(run, reference.t_s, reference.accel_m_s2, reference.valid, fc, at)
    both = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    if not both.any():
        nan = np.full(3, np.nan)
        return InBand(nan, nan, 0.0)
    return InBand(np.sqrt(np.mean(a[both] ** 2, axis=0)), np.sqrt(np.mean(b[both] ** 2, axis=0)),
                  float(both.mean()))


def error_psd(run: SimRun, est, warmup_s: float = 1.0, nperseg: int = 512):
    """(frequency_hz, PSD (m/s^2)^2/Hz per axis) of the error of the valid estimates, interpolated
    onto the common grid across short gaps (Welch, over the longest run of valid estimates)."""
    from scipy.signal import welch

    at = grid(run, warmup_s)
    ok = est.valid
    tv, av = est.t_s[ok], est.accel_m_s2[ok]
    if len(tv) < 4:
        return np.empty(0), np.empty((0, 3))
    err = np.column_stack([np.interp(at, tv, av[:, i]) for i in range(3)]) - run.truth_accel_m_s2(at)
    return welch(err, fs=GRID_HZ, axis=0, nperseg=min(nperseg, len(at)))
