"""Each disc's readings over one short block, reduced to the sufficient statistics of the block's
basis (layout.py): the Gram matrix G, the projections g, the sum of squares and the count. A
linear measurement model over the block needs nothing else, so the filter runs at the block rate
while every sample counts in full.

A block holds the rows with t in [t_first, t_first + block_s); it closes early before a lost
sample (sequence jump or a time step over max_gap_s) and before a row where some disc's rate
changes sign (a spin reversal), so the disc rate is smooth inside every block. The blocks depend
only on the samples, not on how the stream is chunked.
"""
from __future__ import annotations

import numba
import numpy as np

from rigcore.batch import SampleBatch

from ..trig import sincos
from .layout import NB

# carried float state: t_first, t_last, and per disc (sw, stw) at 2 + 2 d; then last finite rate x3
_CF = 2 + 6 + 3
# carried int state: started, open (a block is open), seq_prev, n_rows, gap_pending, sign x3
_CI = 8


@numba.njit(cache=True, nogil=True)
def _close(k, h, cf, ci, acc_g, acc_gv, acc_s, acc_n, acc_sat, sums_t,
           o_t, o_gap, o_rows, o_g, o_gv, o_syy, o_n, o_w, o_wd, o_sat):
    """Write the open block to output slot k and reset the accumulators."""
    n = ci[3]
    o_t[k] = cf[0] + h
    o_gap[k] = ci[4] == 1
    o_rows[k] = n
    st, stt = sums_t[0], sums_t[1]
    den = n * stt - st * st
    for d in range(3):
        for a in range(NB):
            for b in range(a, NB):
                o_g[k, d, a, b] = acc_g[d, a, b]
                o_g[k, d, b, a] = acc_g[d, a, b]
            o_gv[k, d, a] = acc_gv[d, a]
        o_syy[k, d] = acc_s[d]
        o_n[k, d] = acc_n[d]
        o_sat[k, d] = acc_sat[d]
        sw, stw = cf[2 + 2 * d], cf[3 + 2 * d]
        slope = (n * stw - st * sw) / den if den > 0.0 else 0.0
        o_w[k, d] = (sw - slope * st) / n
        o_wd[k, d] = slope / h
        cf[2 + 2 * d] = 0.0
        cf[3 + 2 * d] = 0.0
        acc_s[d] = 0.0
        acc_n[d] = 0
        acc_sat[d] = 0
        for a in range(NB):
            acc_gv[d, a] = 0.0
            for b in range(NB):
                acc_g[d, a, b] = 0.0
    sums_t[0] = 0.0
    sums_t[1] = 0.0
    ci[1] = 0
    ci[3] = 0
    ci[4] = 0


@numba.njit(cache=True, nogil=True)
def accumulate(t, seq, accel, angle, rate, radius, sat_level, block_s, max_gap_s,
               cf, ci, acc_g, acc_gv, acc_s, acc_n, acc_sat, sums_t,
               o_t, o_gap, o_rows, o_g, o_gv, o_syy, o_n, o_w, o_wd, o_sat):
    """Add rows to the open block, closing blocks into the o_* arrays; returns the number closed."""
    h = 0.5 * block_s
    k = 0
    phi = np.empty(NB)
    w_row = np.empty(3)
    for i in range(t.shape[0]):
        for d in range(3):
            w = rate[i, d]
            if np.isfinite(w):
                cf[8 + d] = w
            w_row[d] = cf[8 + d]
        if ci[0] == 1:
            dt = t[i] - cf[1]
            gap = seq[i] - ci[2] != 1 or not (dt > 0.0) or dt > max_gap_s
            flip = False
            if ci[1] == 1:
                for d in range(3):
                    s = 1 if w_row[d] > 0.0 else (-1 if w_row[d] < 0.0 else 0)
                    if s != 0 and ci[5 + d] != 0 and s != ci[5 + d]:
                        flip = True
            if ci[1] == 1 and (gap or flip or t[i] >= cf[0] + block_s):
                _close(k, h, cf, ci, acc_g, acc_gv, acc_s, acc_n, acc_sat, sums_t,
                       o_t, o_gap, o_rows, o_g, o_gv, o_syy, o_n, o_w, o_wd, o_sat)
                k += 1
            if gap:
                ci[4] = 1
        if ci[1] == 0:
            cf[0] = t[i]
            ci[1] = 1
            for d in range(3):
                ci[5 + d] = 1 if w_row[d] > 0.0 else (-1 if w_row[d] < 0.0 else 0)
        tau = (t[i] - cf[0]) / h - 1.0
        sums_t[0] += tau
        sums_t[1] += tau * tau
        ci[3] += 1
        for d in range(3):
            w = w_row[d]
            cf[2 + 2 * d] += w
            cf[3 + 2 * d] += tau * w
            if ci[5 + d] == 0 and w != 0.0:
                ci[5 + d] = 1 if w > 0.0 else -1
            y = accel[i, d]
            if not (abs(y) < sat_level):
                acc_sat[d] += 1
                continue
            y += radius[d] * w * w
            s1, c1 = sincos(angle[i, d])
            phi[0] = c1
            phi[1] = s1
            phi[2] = tau * c1
            phi[3] = tau * s1
            phi[4] = 1.0
            phi[5] = tau
            phi[6] = (c1 - s1) * (c1 + s1)
            phi[7] = 2.0 * c1 * s1
            for a in range(NB):
                pa = phi[a]
                acc_gv[d, a] += pa * y
                for b in range(a, NB):
                    acc_g[d, a, b] += pa * phi[b]
            acc_s[d] += y * y
            acc_n[d] += 1
        ci[0] = 1
        ci[2] = seq[i]
        cf[1] = t[i]
    return k


class Blocks:
    """Closed blocks: reference time (the nominal block middle), per-disc statistics and rates."""

    def __init__(self, n: int):
        self.t_s = np.empty(n)
        self.gap_before = np.zeros(n, np.bool_)
        self.rows = np.zeros(n, np.int64)
        self.gram = np.zeros((n, 3, NB, NB))
        self.proj = np.zeros((n, 3, NB))
        self.syy = np.zeros((n, 3))
        self.count = np.zeros((n, 3), np.int64)
        self.rate_rad_s = np.zeros((n, 3))
        self.rate_dot_rad_s2 = np.zeros((n, 3))
        self.saturated = np.zeros((n, 3), np.int64)

    def __len__(self) -> int:
        return len(self.t_s)

    def head(self, k: int) -> "Blocks":
        return self.sub(slice(0, k))

    def sub(self, rows: slice) -> "Blocks":
        """The blocks in `rows` (views)."""
        out = Blocks.__new__(Blocks)
        for name, v in vars(self).items():
            setattr(out, name, v[rows])
        return out

    @staticmethod
    def concat(parts: list["Blocks"]) -> "Blocks":
        out = Blocks.__new__(Blocks)
        for name in vars(Blocks(0)):
            setattr(out, name, np.concatenate([getattr(p, name) for p in parts]))
        return out


class BlockStream:
    """Turns consecutive sample batches into closed blocks, carrying the open block over."""

    def __init__(self, radius_m, sat_level_m_s2: float, block_s: float, max_gap_s: float):
        self.radius = np.ascontiguousarray(radius_m, np.float64)
        self.sat = float(sat_level_m_s2)
        self.block_s = float(block_s)
        self.max_gap_s = float(max_gap_s)
        self._cf = np.zeros(_CF)
        self._ci = np.zeros(_CI, np.int64)
        self._g = np.zeros((3, NB, NB))
        self._gv = np.zeros((3, NB))
        self._s = np.zeros(3)
        self._n = np.zeros(3, np.int64)
        self._sat = np.zeros(3, np.int64)
        self._st = np.zeros(2)

    @property
    def open_rows(self) -> int:
        return int(self._ci[3])

    @property
    def open_t_s(self) -> float:
        """The reference time of the open block (inf if none): every block still to come has a
        later one, so the closed blocks are all those up to any earlier instant."""
        return float(self._cf[0]) + 0.5 * self.block_s if self._ci[1] == 1 else np.inf

    def push(self, batch: SampleBatch) -> Blocks:
        n = len(batch)
        out = Blocks(n + 1)
        if n == 0:
            return out.head(0)
        f64 = np.float64
        k = accumulate(np.ascontiguousarray(batch.t_s, f64), np.ascontiguousarray(batch.seq, np.int64),
                       np.ascontiguousarray(batch.accel_m_s2, f64), np.ascontiguousarray(batch.angle_rad, f64),
                       np.ascontiguousarray(batch.disc_rate_rad_s, f64), self.radius, self.sat, self.block_s,
                       self.max_gap_s, self._cf, self._ci, self._g, self._gv, self._s, self._n, self._sat,
                       self._st, out.t_s, out.gap_before, out.rows, out.gram, out.proj, out.syy, out.count,
                       out.rate_rad_s, out.rate_dot_rad_s2, out.saturated)
        return out.head(k)

    def flush(self) -> Blocks:
        """Close the open block (end of stream)."""
        out = Blocks(1)
        if self._ci[1] == 0:
            return out.head(0)
        _close(0, 0.5 * self.block_s, self._cf, self._ci, self._g, self._gv, self._s, self._n, self._sat,
               self._st, out.t_s, out.gap_before, out.rows, out.gram, out.proj, out.syy, out.count,
               out.rate_rad_s, out.rate_dot_rad_s2, out.saturated)
        return out


def holding_rate(rate_rad_s: np.ndarray, rate_dot_rad_s2: np.ndarray, tolerance: float) -> np.ndarray:
    """Where each disc holds its rate: it changes by at most `tolerance` (a fraction) over a turn.
    Elsewhere (spin-up, reversal) the block's linear disc-rate model fits worst."""
    w = np.abs(rate_rad_s)
    return ~(np.abs(rate_dot_rad_s2) * 2.0 * np.pi > tolerance * w * w)
