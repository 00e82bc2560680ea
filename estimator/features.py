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


class History:
    """The latest samples (at least `keep_s` seconds) with their features, plus per-row arrays a
    method adds (`extra`). Row 0 of the arrays is sample number `abs0` of the stream."""

    def __init__(self, keep_s: float, sat_level_m_s2: float, max_gap_s: float):
        self.keep_s = keep_s
        self._sat = sat_level_m_s2
        self._gap = max_gap_s
        self._sf = np.zeros(10)
        self._si = np.zeros(6, dtype=np.int64)
        self.abs0 = 0
        self.t = np.empty(0)
        self.seq = np.empty(0, np.int64)
        self.angle = np.empty((0, 3))
        self.accel = np.empty((0, 3))
        self.disc_rate = np.empty((0, 3))
        self.phi = np.empty((3, 0))
        self.psi = np.empty((3, 0))
        self.gapc = np.empty(0, np.int64)
        self.satc = np.empty((3, 0), np.int64)
        self.extra: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.t)

    @property
    def at_stream_start(self) -> bool:
        """True while row 0 is the first sample of the stream (nothing trimmed yet)."""
        return self.abs0 == 0

    def append(self, batch: SampleBatch, **extra: np.ndarray) -> int:
        """Add a batch (and the method's per-row arrays for it); returns the index of its first row."""
        n = len(batch)
        t = np.ascontiguousarray(batch.t_s, dtype=np.float64)
        seq = np.ascontiguousarray(batch.seq, dtype=np.int64)
        angle = np.ascontiguousarray(batch.angle_rad, dtype=np.float64)
        accel = np.ascontiguousarray(batch.accel_m_s2, dtype=np.float64)
        phi, psi = np.empty((3, n)), np.empty((3, n))
        gapc, satc = np.empty(n, np.int64), np.empty((3, n), np.int64)
        _features(t, seq, angle, accel, self._sat, self._gap, self._sf, self._si, phi, psi, gapc, satc)
        first = len(self.t)
        self.t = np.concatenate([self.t, t])
        self.seq = np.concatenate([self.seq, seq])
        self.angle = np.concatenate([self.angle, angle])
        self.accel = np.concatenate([self.accel, accel])
        self.disc_rate = np.concatenate([self.disc_rate, np.asarray(batch.disc_rate_rad_s, np.float64)])
        self.phi = np.concatenate([self.phi, phi], axis=1)
        self.psi = np.concatenate([self.psi, psi], axis=1)
        self.gapc = np.concatenate([self.gapc, gapc])
        self.satc = np.concatenate([self.satc, satc], axis=1)
        for name, arr in extra.items():
            old = self.extra.get(name)
            self.extra[name] = arr if old is None else np.concatenate([old, arr])
        return first

    def trim(self) -> None:
        """Drop rows no future window can reach: keep every row within keep_s of the newest, plus one."""
        if not len(self.t):
            return
        k = int(np.searchsorted(self.t, self.t[-1] - self.keep_s, side="left")) - 1
        if k <= 0:
            return
        self.abs0 += k
        for name in ("t", "seq", "angle", "accel", "disc_rate", "gapc"):
            setattr(self, name, getattr(self, name)[k:].copy())
        for name in ("phi", "psi", "satc"):
            setattr(self, name, getattr(self, name)[:, k:].copy())
        self.extra = {name: arr[k:].copy() for name, arr in self.extra.items()}


def end_rows(t: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each output time."""
    return np.searchsorted(t, t_out, side="right") - 1
