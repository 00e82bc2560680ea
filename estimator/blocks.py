"""Blocks of B consecutive rows (B counted from the start of the stream): one fused pass over
the rows accumulates, per block and disc, the sums the least-squares fit needs (cos n theta,
sin n theta, y, y cos theta, ...) and the per-row features (travelled and signed angle, lost
samples, saturated readings). Windows are then whole blocks, so no per-row state is kept.

The reading y is fitted with its centripetal term removed sample by sample: y + r w^2, w the
measured disc rate of that row, so a disc rate that changes within a turn (once-per-revolution
ripple) does not reach the cos and sin coefficients; the block sums of r w^2 are kept to add it
back into the DC level.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .flags import DISC_STOPPED_BIT, GAP_BIT, NOT_AT_SPEED_BIT, REVERSING_BIT, SATURATED_BIT, TOO_FEW_SAMPLES_BIT
from .rowstep import STEP_BROKEN, STEP_LOST, TWO_PI, angle_step, saturated, step_kind
from .trig import sincos

CENTRIPETAL = 3
"""The `y` code of the block sum of r w^2 (the centripetal term removed from each reading)."""


def base_layout(harmonics_2w: bool) -> list:
    """Per-disc block sums: (kind, n, y) with kind 0 = cos n theta, 1 = sin n theta, y the power of
    the (centripetal-free) reading it is multiplied by, y = CENTRIPETAL for the removed term r w^2.
    The row count is kept separately."""
    nh = 4 if harmonics_2w else 2
    out = [(kind, n, 0) for n in range(1, nh + 1) for kind in (0, 1)]
    out += [(0, 0, 1), (0, 1, 1), (1, 1, 1)]
    if harmonics_2w:
        out += [(0, 2, 1), (1, 2, 1)]
    out += [(0, 0, 2), (0, 0, CENTRIPETAL)]
    return out


def block_rows(odr_hz: float, max_rate_rad_s: float) -> int:
    """Rows per block: a power of two near a sixteenth of a turn at the rig's top disc rate (1 for
    quarter-turn sampling)."""
    if odr_hz <= 0:
        return 1
    per_turn = odr_hz * TWO_PI / max_rate_rad_s
    return max(1, 1 << int(round(math.log2(max(per_turn / 16.0, 1.0)))))


@numba.njit(cache=True, nogil=True)
def _disc_pass(d, t, angle, accel, rate, radius, abs0, block, sat_level, h2, started, sf, si, part,
               out_sum, out_psi, out_phi, out_sat):
    """One disc's features and block sums over the new rows (accumulators in registers)."""
    theta_prev, phi, psi = sf[1 + d], sf[4 + d], sf[7 + d]
    w_last = sf[14 + d]
    sat = si[7 + d]
    p = part[d]
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    nb = 0
    left = block - abs0 % block  # rows until the open block is complete
    for i in range(t.shape[0]):
        th = angle[i, d]
        if started or i > 0:
            dth = angle_step(th, theta_prev)
            phi += dth
            psi += abs(dth)
        else:
            phi = th
            psi = 0.0
        theta_prev = th
        if np.isfinite(rate[i, d]):  # a link that has no rate yet: the last one known (0 before any)
            w_last = rate[i, d]
        raw = accel[i, d]
        if saturated(raw, sat_level):
            sat += 1
        cen = radius * w_last * w_last
        y = raw + cen
        a8 += cen
        s1, c1 = sincos(th)
        c2 = (c1 - s1) * (c1 + s1)
        s2 = 2.0 * c1 * s1
        if h2:
            c3 = c2 * c1 - s2 * s1
            s3 = s2 * c1 + c2 * s1
            p[9] += c3
            p[10] += s3
            p[11] += c2 * c2 - s2 * s2
            p[12] += 2.0 * c2 * s2
            p[13] += y
            p[14] += y * c1
            p[15] += y * s1
            p[16] += y * c2
            p[17] += y * s2
            p[18] += y * y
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
                for k in range(9, 19):
                    o[k - 5] = p[k]
                    p[k] = 0.0
                o[14] = a8
            else:
                o[4], o[5], o[6], o[7], o[8] = a4, a5, a6, a7, a8
                a4 = a5 = a6 = a7 = 0.0
            a8 = 0.0
            out_psi[nb, d] = psi
            out_phi[nb, d] = phi
            out_sat[nb, d] = sat
            sat = 0
            nb += 1
    p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8] = a0, a1, a2, a3, a4, a5, a6, a7, a8
    sf[1 + d], sf[4 + d], sf[7 + d] = theta_prev, phi, psi
    sf[14 + d] = w_last
    si[7 + d] = sat


@numba.njit(cache=True, nogil=True)
def accumulate(t, seq, angle, accel, rate, radius, abs0, block, sat_level, max_gap_s, odr_hz, h2, sf, si, part,
               out_sum, out_t, out_n, out_gap, out_gap_s, out_psi, out_phi, out_sat):
    """Fold new rows into blocks; returns the number of blocks completed (written to out_*).

    A step between rows is a gap when the sequence number does not advance by one or the time
    step is not in (0, max_gap_s]. It is broken (the data cannot be trusted across it) when the
    sequence number or the time does not increase; otherwise its samples are lost: seq jump - 1 of
    them, or as many as the time step says (at odr_hz > 0), at least one.

    Carried state: sf = [t_prev, theta_prev x3, phi x3, psi x3, sum t, first t, longest gap,
    gap at first row, last finite rate x3]; si = [started, seq_prev, rows, broken, broken at first
    row, lost, lost at first row, saturated x3]; part (3, 19) the open block's sums (with the
    2 theta terms in slots 9..18 while open). Per block: out_sum (3, nbase), out_t = [mean, first,
    last] time, out_n rows, out_gap = [broken steps after its first row, broken step into its first
    row, samples lost after its first row, samples lost before its first row], out_gap_s = [longest
    gap after its first row, gap before its first row] (s, 0 where none), out_psi / out_phi at its
    last row, out_sat counts.
    """
    started = si[0] != 0
    for d in range(3):
        _disc_pass(d, t, angle, accel, rate, radius[d], abs0, block, sat_level, h2, started, sf, si, part,
                   out_sum, out_psi, out_phi, out_sat)
    nb = 0
    left = block - abs0 % block
    started_i = si[0] != 0
    t_prev, seq_prev, rows, n_broken, n_lost = sf[0], si[1], si[2], si[3], si[5]
    sum_t, longest = sf[10], sf[12]
    for i in range(t.shape[0]):
        broken = 0
        lost = 0
        gap_s = 0.0
        ti = t[i]
        if started_i:
            dt = ti - t_prev
            ds = seq[i] - seq_prev
            kind = step_kind(ds, dt, max_gap_s)
            if kind == STEP_BROKEN:
                broken = 1
            elif kind == STEP_LOST:
                lost = ds - 1
                if odr_hz > 0.0:
                    lost = max(lost, int(dt * odr_hz + 0.5) - 1)
                lost = max(lost, 1)
                gap_s = dt
        if rows == 0:
            sf[11] = ti
            sf[13] = gap_s
            si[4] = broken
            si[6] = lost
        else:
            n_broken += broken
            n_lost += lost
            longest = max(longest, gap_s)
        rows += 1
        sum_t += ti
        started_i = True
        seq_prev = seq[i]
        t_prev = ti
        left -= 1
        if left == 0:
            left = block
            out_n[nb] = rows
            out_t[nb, 0] = sum_t / rows
            out_t[nb, 1] = sf[11]
            out_t[nb, 2] = ti
            out_gap[nb, 0] = n_broken
            out_gap[nb, 1] = si[4]
            out_gap[nb, 2] = n_lost
            out_gap[nb, 3] = si[6]
            out_gap_s[nb, 0] = longest
            out_gap_s[nb, 1] = sf[13]
            rows = 0
            n_broken = 0
            n_lost = 0
            sum_t = 0.0
            longest = 0.0
            nb += 1
    if t.shape[0]:
        si[0] = 1
    sf[0], si[1], si[2], si[3], si[5] = t_prev, seq_prev, rows, n_broken, n_lost
    sf[10], sf[12] = sum_t, longest
    return nb


class BlockHistory:
    """Completed blocks (their sums, times, features), the latest `keep_s` seconds and two more.

    Arrays are views into buffers that grow by doubling and are compacted when half unused, so
    appending costs O(new blocks), not O(history).
    """

    _FIELDS = ("t", "n", "gap", "gap_s", "psi", "phi", "satc", "brokenc", "lostc", "terms", "anchor")
    t: np.ndarray
    n: np.ndarray
    gap: np.ndarray
    gap_s: np.ndarray
    psi: np.ndarray
    phi: np.ndarray
    satc: np.ndarray
    brokenc: np.ndarray
    lostc: np.ndarray
    terms: np.ndarray
    anchor: np.ndarray
    """The fields above: views of the kept rows, set by `_views`."""

    def __init__(self, keep_s: float, nbase: int, nterm: int):
        self.keep_s = keep_s
        self.b0 = 0
        """Block number (since the stream start) of row 0 of the arrays."""
        self._buf = {"t": np.empty((16, 3)), "n": np.empty(16, np.int64), "gap": np.empty((16, 4), np.int64),
                     "gap_s": np.empty((16, 2)), "psi": np.empty((16, 3)), "phi": np.empty((16, 3)),
                     "satc": np.empty((16, 3), np.int64), "brokenc": np.empty(16, np.int64),
                     "lostc": np.empty(16, np.int64), "terms": np.empty((16, 3, nterm)), "anchor": np.empty(16)}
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

    def reserve(self, k: int) -> dict:
        """Room for up to k new blocks after the newest: views (k rows) of every field, for the
        kernels to write into; `commit` then adds the first of them. `satc` takes the blocks'
        saturated-reading counts and `gap` their broken steps and lost samples (`brokenc`,
        `lostc` are filled by `commit`)."""
        size = len(self)
        cap = len(self._buf["n"])
        if self._hi + k > cap:
            if size + k <= cap:  # room once the trimmed blocks are dropped: reuse the buffers
                self._compact()
            else:
                new_cap = max(2 * (size + k), 16)
                for name, old in self._buf.items():
                    grown = np.empty((new_cap,) + old.shape[1:], old.dtype)
                    grown[:size] = old[self._lo:self._hi]
                    self._buf[name] = grown
                self._lo, self._hi = 0, size
            self._views()
        return {name: buf[self._hi:self._hi + k] for name, buf in self._buf.items()}

    def commit(self, k: int) -> None:
        """Add the first k reserved blocks, turning their saturated, broken and lost counts into
        running counts over every step."""
        lo, hi = self._hi, self._hi + k
        b = self._buf
        last_sat = b["satc"][lo - 1].copy() if len(self) else np.zeros(3, np.int64)
        last_broken = b["brokenc"][lo - 1] if len(self) else 0
        last_lost = b["lostc"][lo - 1] if len(self) else 0
        satc, gap = b["satc"][lo:hi], b["gap"][lo:hi]
        np.cumsum(satc, axis=0, out=satc)
        satc += last_sat
        b["brokenc"][lo:hi] = last_broken + np.cumsum(gap[:, 0] + gap[:, 1])
        b["lostc"][lo:hi] = last_lost + np.cumsum(gap[:, 2] + gap[:, 3])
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
            self._compact()
        self._views()

    def _compact(self) -> None:
        """Move the kept blocks to the start of the buffers."""
        size = len(self)
        for old in self._buf.values():
            old[:size] = old[self._lo:self._hi].copy()
        self._lo, self._hi = 0, size


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, nogil=True)
def _longest_gap_s(gap_s, bs, e):
    """Longest time step between consecutive rows of blocks bs..e (0 if none is a gap)."""
    g = gap_s[bs, 0]
    for j in range(bs + 1, e + 1):
        g = max(g, gap_s[j, 0], gap_s[j, 1])
    return g


@numba.njit(cache=True, nogil=True)
def _windows(t, n, psi, phi, satc, brokenc, lostc, gap, gap_s, be, young_stream, turns, max_window_s, min_rate, tol,
             slack, max_lost_fraction, max_gap_rad, bs_out, flags_out, rate_out):
    nb = t.shape[0]
    ncum = np.cumsum(n)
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
                f = TOO_FEW_SAMPLES_BIT if young and not slow else DISC_STOPPED_BIT
                c = 0
            elif e - c < 2:
                f = TOO_FEW_SAMPLES_BIT
            w = np.nan
            if f == 0:
                net = phi[e, d] - phi[c, d]
                w = net / (te - t[c, 2])
                if psi[e, d] - psi[c, d] - abs(net) > slack:
                    f |= REVERSING_BIT
                if not (abs(w) >= min_rate):
                    f |= DISC_STOPPED_BIT
                mid = _count(psi, d, nb, 0.5 * (psi[c, d] + psi[e, d]), True)
                mid = min(max(mid, c + 1), max(e - 1, c + 1))
                w1 = (phi[mid, d] - phi[c, d]) / (t[mid, 2] - t[c, 2])
                w2 = (phi[e, d] - phi[mid, d]) / (te - t[mid, 2]) if e > mid else w1
                if abs(w1 - w2) > tol * abs(w):
                    f |= NOT_AT_SPEED_BIT
                bs = min(c + 1, e)
                # steps between the window's rows: those into blocks bs+1..e and inside blocks bs..e
                if brokenc[e] - brokenc[c] - gap[bs, 1] > 0:
                    f |= GAP_BIT
                lost = lostc[e] - lostc[c] - gap[bs, 3]
                if lost > 0:
                    rows = ncum[e] - ncum[c]
                    if lost > max_lost_fraction * (rows + lost) or _longest_gap_s(gap_s, bs, e) * abs(w) > max_gap_rad:
                        f |= GAP_BIT
                if satc[e, d] - satc[c, d] > 0:
                    f |= SATURATED_BIT
            bs_out[m, d] = min(c + 1, e)
            flags_out[m, d] = f
            rate_out[m, d] = w if f == 0 else np.nan


def turn_windows(bh: BlockHistory, be: np.ndarray, turns: int, max_window_s: float, min_rate_rad_s: float,
                 rate_tolerance: float, reversal_slack_rad: float, max_lost_fraction: float, max_gap_turns: float):
    """Windows of whole blocks ending with block `be` (M,) that travel closest to `turns` turns.

    Returns (bs (M, 3) first block, flags (M, 3) uint32, rate (M, 3) signed mean disc rate over
    the window from the encoder angles, NaN where flagged). The window starts after block c = bs
    - 1; it is not searched back further than max_window_s. Lost samples inside a window are GAP
    only beyond `max_lost_fraction` of its samples or in a gap longer than `max_gap_turns` turns
    of the disc; a broken step (sequence number or time not increasing) always is.
    """
    m = len(be)
    bs = np.zeros((m, 3), np.int64)
    flags = np.zeros((m, 3), np.uint32)
    rate = np.full((m, 3), np.nan)
    if m:
        _windows(bh.t, bh.n, bh.psi, bh.phi, bh.satc, bh.brokenc, bh.lostc, bh.gap, bh.gap_s,
                 np.ascontiguousarray(be, np.int64), bh.at_stream_start, turns, max_window_s, min_rate_rad_s,
                 rate_tolerance, reversal_slack_rad, max_lost_fraction, TWO_PI * max_gap_turns, bs, flags, rate)
    return bs, flags, rate


def in_gap(bh: BlockHistory, be: np.ndarray, t_out: np.ndarray, rate: np.ndarray, max_gap_turns: float) -> np.ndarray:
    """(M, 3) True where the output instant t_out falls between block be and a next block that
    starts after a gap that is broken or longer than `max_gap_turns` turns of the disc."""
    nxt = np.minimum(be + 1, len(bh) - 1)
    after = (t_out > bh.t[be, 2]) & (nxt > be)
    broken = bh.gap[nxt, 1] > 0
    with np.errstate(invalid="ignore"):
        long = bh.gap_s[nxt, 1][:, None] * np.abs(rate) > TWO_PI * max_gap_turns
    lost = (bh.gap[nxt, 3] > 0)[:, None] & (long | ~np.isfinite(rate))
    return after[:, None] & (broken[:, None] | lost)
