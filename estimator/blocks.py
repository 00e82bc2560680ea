"""Blocks of B consecutive rows (B counted from the start of the stream): one fused pass over
the rows accumulates, per block and disc, the sums the least-squares fit needs (cos n theta,
sin n theta, y, y cos theta, ...) and the per-row features (travelled and signed angle, lost
samples, saturated readings). Windows are then whole blocks, so no per-row state is kept.
"""
from __future__ import annotations

import math

import numba
import numpy as np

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
    """Completed blocks (their sums, times, features), the latest `keep_s` seconds and one more."""

    def __init__(self, keep_s: float, nbase: int, nterm: int):
        self.keep_s = keep_s
        self.b0 = 0
        """Block number (since the stream start) of row 0 of the arrays."""
        self.t = np.empty((0, 3))
        self.n = np.empty(0, np.int64)
        self.gap = np.empty((0, 2), np.int64)
        self.psi = np.empty((0, 3))
        self.phi = np.empty((0, 3))
        self.satc = np.empty((0, 3), np.int64)
        """Running count of saturated readings (since the stream start) up to each block."""
        self.gapc = np.empty(0, np.int64)
        """Running count of gaps after each block's first row, up to each block."""
        self.terms = np.empty((0, 3, nterm))
        self.anchor = np.empty(0)

    def __len__(self) -> int:
        return len(self.n)

    @property
    def at_stream_start(self) -> bool:
        return self.b0 == 0

    def append(self, t, n, gap, psi, phi, sat, terms, anchor) -> None:
        last_sat = self.satc[-1] if len(self.satc) else np.zeros(3, np.int64)
        last_gap = self.gapc[-1] if len(self.gapc) else 0
        self.t = np.concatenate([self.t, t])
        self.n = np.concatenate([self.n, n])
        self.gap = np.concatenate([self.gap, gap])
        self.psi = np.concatenate([self.psi, psi])
        self.phi = np.concatenate([self.phi, phi])
        self.satc = np.concatenate([self.satc, last_sat + np.cumsum(sat, axis=0)])
        self.gapc = np.concatenate([self.gapc, last_gap + np.cumsum(gap[:, 0])])
        self.terms = np.concatenate([self.terms, terms])
        self.anchor = np.concatenate([self.anchor, anchor])

    def trim(self) -> None:
        """Keep the blocks that end within keep_s of the newest, plus two before them."""
        if not len(self.n):
            return
        k = int(np.searchsorted(self.t[:, 2], self.t[-1, 2] - self.keep_s, side="left")) - 2
        if k <= 0:
            return
        self.b0 += k
        for name in ("t", "n", "gap", "psi", "phi", "satc", "gapc", "terms", "anchor"):
            setattr(self, name, getattr(self, name)[k:].copy())


def turn_windows(bh: BlockHistory, be: np.ndarray, turns: int, max_window_s: float, min_rate_rad_s: float,
                 rate_tolerance: float, reversal_slack_rad: float):
    """Windows of whole blocks ending with block `be` (M,) that travel closest to `turns` turns.

    Returns (bs (M, 3) first block, flags (M, 3) uint32, rate (M, 3) signed mean disc rate over
    the window from the encoder angles, NaN where flagged). The window starts after block c = bs
    - 1; it is not searched back further than max_window_s.
    """
    from .flags import Invalid, bit

    m = len(be)
    bs_all = np.zeros((m, 3), np.int64)
    flags = np.zeros((m, 3), np.uint32)
    rate = np.full((m, 3), np.nan)
    if m == 0:
        return bs_all, flags, rate
    t_last = bh.t[:, 2]
    te = t_last[be]
    j = np.searchsorted(bh.t[:, 1], te - max_window_s, side="left")
    young = bh.at_stream_start & (te - bh.t[0, 1] < max_window_s)
    gap_all = bh.gapc + np.cumsum(bh.gap[:, 1])
    for d in range(3):
        psi, phi = bh.psi[:, d], bh.phi[:, d]
        target = psi[be] - TWO_PI * turns
        k = np.searchsorted(psi, target, side="right")  # blocks ending at or before the target
        c = k - 1
        found = (c >= np.maximum(j - 1, 0)) & (c < be)
        nearer = found & (c + 1 < be) & (psi[np.minimum(c + 1, be)] - target < target - psi[np.maximum(c, 0)])
        c = np.where(nearer, c + 1, c)
        c = np.where(found, c, 0)
        slow = psi[be] - psi[0] < min_rate_rad_s * (te - bh.t[0, 1])
        f = np.where(found, 0, np.where(young & ~slow, Invalid.TOO_FEW_SAMPLES, Invalid.DISC_STOPPED)).astype(
            np.uint32)
        short = found & (be - c < 2)
        f[short] |= bit(Invalid.TOO_FEW_SAMPLES)
        ok = found & ~short
        span = np.where(ok, te - t_last[c], 1.0)
        net = phi[be] - phi[c]
        w = np.where(ok, net / span, np.nan)
        f[ok & (psi[be] - psi[c] - np.abs(net) > reversal_slack_rad)] |= bit(Invalid.REVERSING)
        f[ok & ~(np.abs(w) >= min_rate_rad_s)] |= bit(Invalid.DISC_STOPPED)
        mid = np.searchsorted(psi, 0.5 * (psi[c] + psi[be]), side="left")
        mid = np.clip(mid, c + 1, np.maximum(be - 1, c + 1))
        w1 = (phi[mid] - phi[c]) / np.where(ok, t_last[mid] - t_last[c], 1.0)
        w2 = (phi[be] - phi[mid]) / np.where(ok & (be > mid), te - t_last[mid], 1.0)
        f[ok & (np.abs(w1 - w2) > rate_tolerance * np.abs(w))] |= bit(Invalid.NOT_AT_SPEED)
        bs = np.minimum(c + 1, be)
        inside_gaps = gap_all[be] - gap_all[c] - bh.gap[bs, 1]
        f[ok & (inside_gaps > 0)] |= bit(Invalid.GAP)
        f[ok & (bh.satc[be, d] - bh.satc[c, d] > 0)] |= bit(Invalid.SATURATED)
        flags[:, d] = f
        bs_all[:, d] = bs
        rate[:, d] = np.where(f == 0, w, np.nan)
    return bs_all, flags, rate
