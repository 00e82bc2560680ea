"""Blocks of B consecutive rows (B counted from the start of the stream): one fused pass over
the rows accumulates, per block and disc, the sums the least-squares fit needs (cos n theta,
sin n theta, y, y cos theta, ...) and the per-row features (travelled and signed angle, lost
samples, saturated readings). Windows are then whole blocks, so no per-row state is kept.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .flags import Invalid
from .trig import sincos

TWO_PI = 2.0 * math.pi
PI = math.pi


def base_layout(harmonics_2w: bool) -> list:
    """Per-disc block sums: (kind, n, y) with kind 0 = cos n theta, 1 = sin n theta, y the power of
    the reading it is multiplied by. The row count is kept separately."""
    nh = 4 if harmonics_2w else 2
    out = [(kind, n, 0) for n in range(1, nh + 1) for kind in (0, 1)]
    out += [(0, 0, 1), (0, 1, 1), (1, 1, 1)]
    if harmonics_2w:
        out += [(0, 2, 1), (1, 2, 1)]
    out.append((0, 0, 2))
    return out


def block_rows(odr_hz: float, max_rate_rad_s: float) -> int:
    """Rows per block: a power of two near a sixteenth of a turn at the rig's top disc rate (1 for
    quarter-turn sampling)."""
    if odr_hz <= 0:
        return 1
    per_turn = odr_hz * TWO_PI / max_rate_rad_s
    return max(1, 1 << int(round(math.log2(max(per_turn / 16.0, 1.0)))))


@numba.njit(cache=True)
def _disc_pass(d, t, angle, accel, abs0, block, sat_level, h2, started, sf, si, part,
               out_sum, out_psi, out_phi, out_sat):
    """One disc's features and block sums over the new rows (accumulators in registers)."""
    theta_prev, phi, psi = sf[1 + d], sf[4 + d], sf[7 + d]
    sat = si[5 + d]
    p = part[d]
    a0, a1, a2, a3, a4, a5, a6, a7 = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    nb = 0
    left = block - abs0 % block  # rows until the open block is complete
    for i in range(t.shape[0]):
        th = angle[i, d]
        if started or i > 0:
            dth = th - theta_prev
            if dth > PI:
                dth -= TWO_PI
            elif dth < -PI:
                dth += TWO_PI
            phi += dth
            psi += abs(dth)
        else:
            phi = th
            psi = 0.0
        theta_prev = th
        y = accel[i, d]
        if abs(y) >= sat_level:
            sat += 1
        s1, c1 = sincos(th)
        c2 = (c1 - s1) * (c1 + s1)
        s2 = 2.0 * c1 * s1
        if h2:
            c3 = c2 * c1 - s2 * s1
            s3 = s2 * c1 + c2 * s1
            p[8] += c3
            p[9] += s3
            p[10] += c2 * c2 - s2 * s2
            p[11] += 2.0 * c2 * s2
            p[12] += y
            p[13] += y * c1
            p[14] += y * s1
            p[15] += y * c2
            p[16] += y * s2
            p[17] += y * y
        else:
            a4 += y
            a5 += y * c1
            a6 += y * s1
            a7 += y * y
        a0 += c1
        a1 += s1
        a2 += c2
        a3 += s2
        left -= 1
        if left == 0:
            left = block
            o = out_sum[nb, d]
            o[0], o[1], o[2], o[3] = a0, a1, a2, a3
            a0 = a1 = a2 = a3 = 0.0
            if h2:
                for k in range(8, 18):
                    o[k - 4] = p[k]
                    p[k] = 0.0
            else:
                o[4], o[5], o[6], o[7] = a4, a5, a6, a7
                a4 = a5 = a6 = a7 = 0.0
            out_psi[nb, d] = psi
            out_phi[nb, d] = phi
            out_sat[nb, d] = sat
            sat = 0
            nb += 1
    p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7] = a0, a1, a2, a3, a4, a5, a6, a7
    sf[1 + d], sf[4 + d], sf[7 + d] = theta_prev, phi, psi
    si[5 + d] = sat


@numba.njit(cache=True)
def accumulate(t, seq, angle, accel, abs0, block, sat_level, max_gap_s, h2, sf, si, part,
               out_sum, out_t, out_n, out_gap, out_psi, out_phi, out_sat):
    """Fold new rows into blocks; returns the number of blocks completed (written to out_*).

    Carried state: sf = [t_prev, theta_prev x3, phi x3, psi x3, sum t, first t]; si = [started, seq_prev,
    rows, gaps, gap at first row, saturated x3]; part (3, 18) the open block's sums (with the
    2 theta terms in slots 8..17 while open). Per block: out_sum (3, nbase), out_t = [mean, first,
    last] time, out_n rows, out_gap = [gaps after its first row, gap at its first row],
    out_psi / out_phi at its last row, out_sat counts.
    """
    started = si[0] != 0
    for d in range(3):
        _disc_pass(d, t, angle, accel, abs0, block, sat_level, h2, started, sf, si, part,
                   out_sum, out_psi, out_phi, out_sat)
    nb = 0
    left = block - abs0 % block
    for i in range(t.shape[0]):
        gap = 0
        if si[0]:
            dt = t[i] - sf[0]
            if seq[i] - si[1] != 1 or not (dt > 0.0) or dt > max_gap_s:
                gap = 1
        if si[2] == 0:
            sf[11] = t[i]
            si[4] = gap
        elif gap:
            si[3] += 1
        si[2] += 1
        sf[10] += t[i]
        si[0] = 1
        si[1] = seq[i]
        sf[0] = t[i]
        left -= 1
        if left == 0:
            left = block
            n = si[2]
            out_n[nb] = n
            out_t[nb, 0] = sf[10] / n
            out_t[nb, 1] = sf[11]
            out_t[nb, 2] = t[i]
            out_gap[nb, 0] = si[3]
            out_gap[nb, 1] = si[4]
            si[2] = 0
            si[3] = 0
            sf[10] = 0.0
            nb += 1
    return nb


class BlockHistory:
    """Completed blocks (their sums, times, features), the latest `keep_s` seconds and two more.

    Arrays are views into buffers that grow by doubling and are compacted when half unused, so
    appending costs O(new blocks), not O(history).
    """

    _FIELDS = ("t", "n", "gap", "psi", "phi", "satc", "gapc", "terms", "anchor")

    def __init__(self, keep_s: float, nbase: int, nterm: int):
        self.keep_s = keep_s
        self.b0 = 0
        """Block number (since the stream start) of row 0 of the arrays."""
        self._buf = {"t": np.empty((16, 3)), "n": np.empty(16, np.int64), "gap": np.empty((16, 2), np.int64),
                     "psi": np.empty((16, 3)), "phi": np.empty((16, 3)), "satc": np.empty((16, 3), np.int64),
                     "gapc": np.empty(16, np.int64), "terms": np.empty((16, 3, nterm)), "anchor": np.empty(16)}
        self._lo = 0
        self._hi = 0
        self._views()

    def _views(self) -> None:
        for name in self._FIELDS:
            setattr(self, name, self._buf[name][self._lo:self._hi])

    def __len__(self) -> int:
        return self._hi - self._lo

    @property
    def at_stream_start(self) -> bool:
        return self.b0 == 0

    def append(self, t, n, gap, psi, phi, sat, terms, anchor) -> None:
        """Add completed blocks; `sat` are their saturated-reading counts (kept as running counts)."""
        k = len(n)
        last_sat = self.satc[-1] if len(self) else np.zeros(3, np.int64)
        last_gap = self.gapc[-1] if len(self) else 0
        size = len(self)
        cap = len(self._buf["n"])
        if self._hi + k > cap:
            new_cap = max(2 * (size + k), 16)
            for name, old in self._buf.items():
                grown = np.empty((new_cap,) + old.shape[1:], old.dtype)
                grown[:size] = old[self._lo:self._hi]
                self._buf[name] = grown
            self._lo, self._hi = 0, size
        lo, hi = self._hi, self._hi + k
        b = self._buf
        b["t"][lo:hi] = t
        b["n"][lo:hi] = n
        b["gap"][lo:hi] = gap
        b["psi"][lo:hi] = psi
        b["phi"][lo:hi] = phi
        b["satc"][lo:hi] = last_sat + np.cumsum(sat, axis=0)
        b["gapc"][lo:hi] = last_gap + np.cumsum(gap[:, 0])
        b["terms"][lo:hi] = terms
        b["anchor"][lo:hi] = anchor
        self._hi = hi
        self._views()

    def trim(self) -> None:
        """Keep the blocks that end within keep_s of the newest, plus two before them."""
        if not len(self):
            return
        k = int(np.searchsorted(self.t[:, 2], self.t[-1, 2] - self.keep_s, side="left")) - 2
        if k <= 0:
            return
        self.b0 += k
        self._lo += k
        if self._lo > len(self._buf["n"]) // 2:
            size = len(self)
            for name, old in self._buf.items():
                old[:size] = old[self._lo:self._hi].copy()
            self._lo, self._hi = 0, size
        self._views()


_TOO_FEW = np.uint32(Invalid.TOO_FEW_SAMPLES)
_STOPPED = np.uint32(Invalid.DISC_STOPPED)
_REVERSING = np.uint32(Invalid.REVERSING)
_NOT_AT_SPEED = np.uint32(Invalid.NOT_AT_SPEED)
_GAP = np.uint32(Invalid.GAP)
_SATURATED = np.uint32(Invalid.SATURATED)


@numba.njit(cache=True)
def _count(a, d, hi, x, strict):
    """Number of leading entries of a[0..hi-1, d] (non-decreasing) that are <= x (< x if strict)."""
    lo = 0
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid, d] < x or (not strict and a[mid, d] == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _windows(t, psi, phi, satc, gap_all, gap_first, be, young_stream, turns, max_window_s, min_rate, tol, slack,
             bs_out, flags_out, rate_out):
    nb = t.shape[0]
    for m in range(be.shape[0]):
        e = be[m]
        te = t[e, 2]
        j = _count(t, 1, nb, te - max_window_s, True)  # first block starting at or after the limit
        young = young_stream and te - t[0, 1] < max_window_s
        for d in range(3):
            target = psi[e, d] - TWO_PI * turns
            c = _count(psi, d, nb, target, False) - 1
            found = c >= max(j - 1, 0) and c < e
            f = np.uint32(0)
            if found and c + 1 < e and psi[c + 1, d] - target < target - psi[c, d]:
                c += 1
            if not found:
                slow = psi[e, d] - psi[0, d] < min_rate * (te - t[0, 1])
                f = _TOO_FEW if young and not slow else _STOPPED
                c = 0
            elif e - c < 2:
                f = _TOO_FEW
            w = np.nan
            if f == 0:
                net = phi[e, d] - phi[c, d]
                w = net / (te - t[c, 2])
                if psi[e, d] - psi[c, d] - abs(net) > slack:
                    f |= _REVERSING
                if not (abs(w) >= min_rate):
                    f |= _STOPPED
                mid = _count(psi, d, nb, 0.5 * (psi[c, d] + psi[e, d]), True)
                mid = min(max(mid, c + 1), max(e - 1, c + 1))
                w1 = (phi[mid, d] - phi[c, d]) / (t[mid, 2] - t[c, 2])
                w2 = (phi[e, d] - phi[mid, d]) / (te - t[mid, 2]) if e > mid else w1
                if abs(w1 - w2) > tol * abs(w):
                    f |= _NOT_AT_SPEED
                bs = min(c + 1, e)
                if gap_all[e] - gap_all[c] - gap_first[bs] > 0:
                    f |= _GAP
                if satc[e, d] - satc[c, d] > 0:
                    f |= _SATURATED
            bs_out[m, d] = min(c + 1, e)
            flags_out[m, d] = f
            rate_out[m, d] = w if f == 0 else np.nan


def turn_windows(bh: BlockHistory, be: np.ndarray, turns: int, max_window_s: float, min_rate_rad_s: float,
                 rate_tolerance: float, reversal_slack_rad: float):
    """Windows of whole blocks ending with block `be` (M,) that travel closest to `turns` turns.

    Returns (bs (M, 3) first block, flags (M, 3) uint32, rate (M, 3) signed mean disc rate over
    the window from the encoder angles, NaN where flagged). The window starts after block c = bs
    - 1; it is not searched back further than max_window_s.
    """
    m = len(be)
    bs = np.zeros((m, 3), np.int64)
    flags = np.zeros((m, 3), np.uint32)
    rate = np.full((m, 3), np.nan)
    if m:
        gap_first = np.ascontiguousarray(bh.gap[:, 1])
        _windows(bh.t, bh.psi, bh.phi, bh.satc, bh.gapc + np.cumsum(gap_first), gap_first,
                 np.ascontiguousarray(be, np.int64), bh.at_stream_start, turns, max_window_s, min_rate_rad_s,
                 rate_tolerance, reversal_slack_rad, bs, flags, rate)
    return bs, flags, rate
