"""Per-sample features of the sample-by-sample methods (quarter-turn, kalman): signed unwrapped
angle `phi`, travelled angle `psi` (never decreasing), running counts of gaps and of saturated
readings, computed with state carried from batch to batch."""
from __future__ import annotations

import math

import numba
import numpy as np

from rigcore.batch import SampleBatch

TWO_PI = 2.0 * math.pi
PI = math.pi


@numba.njit(cache=True)
def _features(t, seq, angle, accel, sat_level, max_gap_s, state_f, state_i, phi, psi, gapc, satc):
    """Fill phi, psi (3, n), gapc (n,), satc (3, n) for new rows, continuing from the carried state.

    state_f = [t_prev, theta_prev x3, phi_prev x3, psi_prev x3]; state_i = [started, seq_prev,
    gaps, saturated x3]. gapc[i] counts gaps up to and including the step (i-1 -> i).
    """
    started = state_i[0]
    g = state_i[2]
    for i in range(t.shape[0]):
        if started:
            dt = t[i] - state_f[0]
            if seq[i] - state_i[1] != 1 or not (dt > 0.0) or dt > max_gap_s:
                g += 1
        gapc[i] = g
        for d in range(3):
            th = angle[i, d]
            if started:
                dth = th - state_f[1 + d]
                if dth > PI:
                    dth -= TWO_PI
                elif dth < -PI:
                    dth += TWO_PI
                state_f[4 + d] += dth
                state_f[7 + d] += abs(dth)
            else:
                state_f[4 + d] = th
                state_f[7 + d] = 0.0
            state_f[1 + d] = th
            phi[d, i] = state_f[4 + d]
            psi[d, i] = state_f[7 + d]
            if abs(accel[i, d]) >= sat_level:
                state_i[3 + d] += 1
            satc[d, i] = state_i[3 + d]
        started = 1
        state_f[0] = t[i]
        state_i[1] = seq[i]
    state_i[0] = started
    state_i[2] = g


class FeatureStream:
    """phi, psi, gap and saturation counts of each new batch, continuing from the previous one."""

    def __init__(self, sat_level_m_s2: float, max_gap_s: float):
        self._sat = sat_level_m_s2
        self._gap = max_gap_s
        self._sf = np.zeros(10)
        self._si = np.zeros(6, np.int64)

    def compute(self, batch: SampleBatch):
        """(phi (3, n), psi (3, n), gapc (n,), satc (3, n)) for the batch's rows."""
        n = len(batch)
        phi, psi = np.empty((3, n)), np.empty((3, n))
        gapc, satc = np.empty(n, np.int64), np.empty((3, n), np.int64)
        _features(np.ascontiguousarray(batch.t_s, np.float64), np.ascontiguousarray(batch.seq, np.int64),
                  np.ascontiguousarray(batch.angle_rad, np.float64), np.ascontiguousarray(batch.accel_m_s2, np.float64),
                  self._sat, self._gap, self._sf, self._si, phi, psi, gapc, satc)
        return phi, psi, gapc, satc


def end_rows(t: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each output time (-1: before the first)."""
    return np.searchsorted(t, t_out, side="right") - 1
