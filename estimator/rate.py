"""Body rate without gyros, from each disc's DC level.

Physics (radial sensor at radius r on a disc spinning at w about body axis k, body rate Omega):
    DC_k = b_k - r (w + O_k)^2 - r (O_p^2 + O_q^2) / 2
with b_k the sensor's bias and p, q the other two axes. With the bias known,
    O_k = sign(w) sqrt((b_k - DC_k - r (O_p^2 + O_q^2)/2) / r) - w,
solved for the three axes together by fixed-point iteration on the cross-axis term.

The bias comes from calibrations, each a (time, bias) point per disc:
- at rest (`calibration_s`): b = mean of DC + r w^2 over the first seconds;
- at a spin reversal (w -> -w'): with the DC levels D1 before and D2 after, averaged over
  `reversal_average_s` each, D1 - D2 = -r (w1 - w2)(w1 + w2 + 2 O), which gives O and then b
  without knowing b (for w2 = -w1: D1 - D2 = -4 r w1 O). A reversal is not used when either
  side's DC level strays from a straight line (a drifting bias is fine, a rate step is not) by
  more than 3 times its noise plus `reversal_steady_m_s2`. One whose bias differs from the current
  bias model by more than `reversal_reject_m_s2` (a rate step hidden in the reversal transient) is
  kept pending until the next ones show whether the bias itself moved (see `_accept`).
Between calibrations the bias is the least-squares line through the latest `bias_fit_points`
calibrations (so a linear drift is followed). Rates come from a bias model once it is trusted: an
at-rest calibration, or two reversal calibrations that agree (a single one cannot tell a drift, or a
rate step hidden in its reversal, from the bias).
"""
from __future__ import annotations

import numba
import numpy as np

from .common import RateParams
from .flags import CALIBRATING_BIT, UNCALIBRATED_BIT

# segment sums: n, sum dt, dt^2, dD, dD^2, dt dD, w, var, t_ref, D_ref (dt = t - t_ref, dD = D - D_ref)
_SEG = 10


@numba.njit(cache=True, nogil=True)
def _seg_add(seg, t, dc, w, v):
    if seg[0] == 0.0:
        seg[8] = t
        seg[9] = dc
    dt = t - seg[8]
    dd = dc - seg[9]
    seg[0] += 1.0
    seg[1] += dt
    seg[2] += dt * dt
    seg[3] += dd
    seg[4] += dd * dd
    seg[5] += dt * dd
    seg[6] += w
    seg[7] += v


@numba.njit(cache=True, nogil=True)
def _seg_means(seg):
    """(n, mean t, mean D, mean squared deviation of D from its straight line, mean w, mean var)."""
    n = seg[0]
    mt = seg[1] / n
    md = seg[3] / n
    stt = seg[2] / n - mt * mt
    sdd = seg[4] / n - md * md
    std_ = seg[5] / n - mt * md
    resid = sdd - (std_ * std_ / stt if stt > 0.0 else 0.0)
    return n, seg[8] + mt, seg[9] + md, max(resid, 0.0), seg[6] / n, seg[7] / n


@numba.njit(cache=True, nogil=True)
def _add_cal(cal_t, cal_b, cal_n, d, t, b):
    nf = cal_t.shape[1]
    k = cal_n[d] % nf
    cal_t[d, k] = t
    cal_b[d, k] = b
    cal_n[d] += 1


@numba.njit(cache=True, nogil=True)
def _slope(cal_t, cal_b, cal_n, d):
    """(mean t, mean b, slope) of the least-squares line through disc d's calibrations (slope 0 for one)."""
    nf = cal_t.shape[1]
    cnt = min(cal_n[d], nf)
    t0 = cal_t[d, (cal_n[d] - 1) % nf]
    tm = 0.0
    bm = 0.0
    for j in range(cnt):
        tm += cal_t[d, j] - t0
        bm += cal_b[d, j]
    tm /= cnt
    bm /= cnt
    sxx = 0.0
    sxy = 0.0
    for j in range(cnt):
        dx = cal_t[d, j] - t0 - tm
        sxx += dx * dx
        sxy += dx * (cal_b[d, j] - bm)
    return t0 + tm, bm, (sxy / sxx if sxx > 0.0 else 0.0)


@numba.njit(cache=True, nogil=True)
def _bias_at(cal_t, cal_b, cal_n, d, t):
    tm, bm, slope = _slope(cal_t, cal_b, cal_n, d)
    return bm + slope * (t - tm)


@numba.njit(cache=True, nogil=True)
def _on_chord(ta, ba, tb, bb, tc, bc, tol):
    """Whether (tb, bb) lies within tol of the straight line from (ta, ba) to (tc, bc)."""
    if not (tc > ta):
        return False
    return abs(bb - (ba + (bc - ba) * (tb - ta) / (tc - ta))) <= tol


@numba.njit(cache=True, nogil=True)
def _restart(cal_t, cal_b, cal_n, trusted, pend_n, d, ts, bs, k):
    """The bias model of disc d from the k calibrations (ts, bs) alone: the bias changed."""
    cal_n[d] = 0
    for j in range(k):
        _add_cal(cal_t, cal_b, cal_n, d, ts[j], bs[j])
    trusted[d] = True
    pend_n[d] = 0


@numba.njit(cache=True, nogil=True)
def _accept(cal_t, cal_b, cal_n, pend_t, pend_b, pend_n, trusted, d, t, b, reject):
    """Add a reversal calibration (t, b) of disc d to its bias model, or keep it pending.

    It is added when within `reject` of the model's line at t (the model is trusted, i.e. gives rates,
    from its second agreeing calibration on: one alone cannot tell a drift or a rate step hidden in
    its reversal). A disagreeing one (a rate step hidden in the reversal transient puts r w x the
    step into it) is kept pending with the one before; the model restarts when the pending values
    show that the bias itself moved: the newest and the one pending before it agree given the model's
    slope (a step of the bias), or the last accepted calibration, the pending one and the newest lie on
    a line (a drift the model had not seen yet, e.g. faster than `reject` per reversal from a single
    calibration), or the two pending and the newest do (a new trend after a disturbance). An outlier
    followed by a calibration that agrees with the model again is dropped. While one is pending the
    rates keep using the model (right if the reversal hid a rate step; a bias that jumped, which one
    reversal cannot tell from that, reads as a rate of jump / (2 r w) until the next one confirms it).
    """
    nf = cal_t.shape[1]
    if cal_n[d] == 0:
        _add_cal(cal_t, cal_b, cal_n, d, t, b)
        pend_n[d] = 0
        return
    tm, bm, slope = _slope(cal_t, cal_b, cal_n, d)
    if abs(b - (bm + slope * (t - tm))) <= reject:
        _add_cal(cal_t, cal_b, cal_n, d, t, b)
        pend_n[d] = 0
        trusted[d] = trusted[d] or cal_n[d] >= 2
        return
    ts = np.empty(3)
    bs = np.empty(3)
    if pend_n[d] > 0:
        tp, bp = pend_t[d, pend_n[d] - 1], pend_b[d, pend_n[d] - 1]
        last = (cal_n[d] - 1) % nf
        t0, b0 = cal_t[d, last], cal_b[d, last]
        if abs(b - bp - slope * (t - tp)) <= reject:
            ts[0], bs[0], ts[1], bs[1] = tp, bp, t, b
            _restart(cal_t, cal_b, cal_n, trusted, pend_n, d, ts, bs, 2)
            return
        if _on_chord(t0, b0, tp, bp, t, b, reject):
            ts[0], bs[0], ts[1], bs[1], ts[2], bs[2] = t0, b0, tp, bp, t, b
            _restart(cal_t, cal_b, cal_n, trusted, pend_n, d, ts, bs, 3)
            return
        if pend_n[d] == 2 and _on_chord(pend_t[d, 0], pend_b[d, 0], tp, bp, t, b, reject):
            ts[0], bs[0], ts[1], bs[1], ts[2], bs[2] = pend_t[d, 0], pend_b[d, 0], tp, bp, t, b
            _restart(cal_t, cal_b, cal_n, trusted, pend_n, d, ts, bs, 3)
            return
    if pend_n[d] == 2:
        pend_t[d, 0], pend_b[d, 0] = pend_t[d, 1], pend_b[d, 1]
        pend_n[d] = 1
    pend_t[d, pend_n[d]] = t
    pend_b[d, pend_n[d]] = b
    pend_n[d] += 1


@numba.njit(cache=True, nogil=True)
def _reversal_rate(pre, post, radius, floor):
    """(t, O, usable) of a reversal from the DC levels either side; O does not depend on the bias."""
    n1, t1, d1, msd1, w1, v1 = _seg_means(pre)
    n2, t2, d2, msd2, w2, v2 = _seg_means(post)
    usable = msd1 <= 9.0 * v1 + floor * floor and msd2 <= 9.0 * v2 + floor * floor
    o = 0.5 * (-(d1 - d2) / (radius * (w1 - w2)) - (w1 + w2))
    return 0.5 * (t1 + t2), o, usable


@numba.njit(cache=True, nogil=True)
def _reversal_bias(pre, post, radius, o, cross):
    """The bias that makes both sides' DC levels consistent with rate o and cross-axis term `cross`."""
    _, _, d1, _, w1, _ = _seg_means(pre)
    _, _, d2, _, w2, _ = _seg_means(post)
    return 0.5 * (d1 + radius * (w1 + o) ** 2 + d2 + radius * (w2 + o) ** 2) + cross


@numba.njit(cache=True, nogil=True)
def _rate_kernel(t, dc, w, ok, dcvar, radius, cal_s, use_rev, avg_s, max_gap_s, floor, reject,
                 sf, cal, cal_t, cal_b, cal_n, pend_t, pend_b, pend_n, trusted, rev_t, rev_o, pol, ring, ring_n, pre,
                 post, post_on, last_om, omega, reason):
    """One pass over output rows; every array after `reject` is carried state (see RateFromDC)."""
    cap = ring.shape[1]
    om = np.empty(3)
    xx = np.empty(3)
    done = np.zeros(3, np.bool_)
    for i in range(t.shape[0]):
        ti = t[i]
        if np.isnan(sf[0]):
            sf[0] = ti
        if cal_s > 0.0 and ti < sf[0] + cal_s:
            for d in range(3):
                omega[i, d] = np.nan
                if ok[i, d]:
                    cal[d, 0] += 1.0
                    cal[d, 1] += dc[i, d] + radius[d] * w[i, d] ** 2
                    cal[d, 2] += ti
                    pol[d] = 1 if w[i, d] > 0 else -1
            reason[i] |= CALIBRATING_BIT
            continue
        if cal_s > 0.0 and sf[1] == 0.0:
            for d in range(3):
                if cal[d, 0] > 0:
                    _add_cal(cal_t, cal_b, cal_n, d, cal[d, 2] / cal[d, 0], cal[d, 1] / cal[d, 0])
                    trusted[d] = True  # the body was at rest: the bias is known
            sf[1] = 1.0
        # rate from DC, cross-axis term by fixed-point iteration
        for d in range(3):
            xx[d] = 0.0
        for d in range(3):
            p, q = (d + 1) % 3, (d + 2) % 3
            op = last_om[p] if np.isfinite(last_om[p]) else 0.0
            oq = last_om[q] if np.isfinite(last_om[q]) else 0.0
            xx[d] = 0.5 * radius[d] * (op * op + oq * oq)
        for _ in range(3):
            for d in range(3):
                om[d] = np.nan
                if ok[i, d] and trusted[d]:  # a bias model from an at-rest or two agreeing calibrations
                    arg = (_bias_at(cal_t, cal_b, cal_n, d, ti) - dc[i, d] - xx[d]) / radius[d]
                    if arg >= 0.0:
                        sgn = 1.0 if w[i, d] > 0 else -1.0
                        om[d] = sgn * np.sqrt(arg) - w[i, d]
            for d in range(3):
                p, q = (d + 1) % 3, (d + 2) % 3
                op = om[p] if np.isfinite(om[p]) else 0.0
                oq = om[q] if np.isfinite(om[q]) else 0.0
                xx[d] = 0.5 * radius[d] * (op * op + oq * oq)
        for d in range(3):
            omega[i, d] = om[d]
            if ok[i, d] and not np.isfinite(om[d]):
                reason[i] |= UNCALIBRATED_BIT
            if np.isfinite(om[d]):
                last_om[d] = om[d]
        if not use_rev:
            continue
        # spin-reversal bookkeeping
        for d in range(3):
            done[d] = False
            if not ok[i, d]:
                continue
            sgn = 1 if w[i, d] > 0 else -1
            if pol[d] == 0:
                pol[d] = sgn
            if sgn == pol[d]:
                k = ring_n[d] % cap
                ring[d, k, 0] = ti
                ring[d, k, 1] = dc[i, d]
                ring[d, k, 2] = w[i, d]
                ring[d, k, 3] = dcvar[i, d]
                ring_n[d] += 1
                if post_on[d]:
                    _seg_add(post[d], ti, dc[i, d], w[i, d], dcvar[i, d])
                    if post[d, 2] > 0.0 and post[d, 1] / post[d, 0] >= 0.5 * avg_s:
                        post_on[d] = False
                        tr, o, usable = _reversal_rate(pre[d], post[d], radius[d], floor)
                        if usable:
                            rev_t[d] = tr
                            rev_o[d] = o
                            done[d] = True
                continue
            # direction changed: the old phase's last avg_s seconds are the "before" side
            for k in range(_SEG):
                pre[d, k] = 0.0
                post[d, k] = 0.0
            cnt = min(ring_n[d], cap)
            t_last = ring[d, (ring_n[d] - 1) % cap, 0] if cnt else -np.inf
            for j in range(cnt):
                k = (ring_n[d] - 1 - j) % cap
                if ring[d, k, 0] < t_last - avg_s:
                    break
                _seg_add(pre[d], ring[d, k, 0], ring[d, k, 1], ring[d, k, 2], ring[d, k, 3])
            post_on[d] = pre[d, 0] >= 2 and ti - t_last <= max_gap_s
            if post_on[d]:
                _seg_add(post[d], ti, dc[i, d], w[i, d], dcvar[i, d])
            ring[d, 0, 0] = ti
            ring[d, 0, 1] = dc[i, d]
            ring[d, 0, 2] = w[i, d]
            ring[d, 0, 3] = dcvar[i, d]
            ring_n[d] = 1
            pol[d] = sgn
        # the cross-axis term of a reversal's bias: the other axes' latest rate estimates, or before
        # they have any, their rates from the same reversal (which need no bias)
        for d in range(3):
            if not done[d]:
                continue
            cross = 0.0
            for other in ((d + 1) % 3, (d + 2) % 3):
                if np.isfinite(last_om[other]):
                    o_other = last_om[other]
                elif abs(rev_t[other] - rev_t[d]) <= avg_s:
                    o_other = rev_o[other]
                else:
                    o_other = 0.0
                cross += 0.5 * radius[d] * o_other * o_other
            b = _reversal_bias(pre[d], post[d], radius[d], rev_o[d], cross)
            _accept(cal_t, cal_b, cal_n, pend_t, pend_b, pend_n, trusted, d, rev_t[d], b, reject)


class RateFromDC:
    """Streaming rate-from-DC for one estimator: feed its output rows in order."""

    def __init__(self, params: RateParams, radius_m, max_rows_per_s: float):
        self.params = params
        self.radius = np.asarray(radius_m, dtype=np.float64)
        cap = int(np.ceil(params.reversal_average_s * max_rows_per_s)) + 4
        self._sf = np.array([np.nan, 0.0])
        self._cal = np.zeros((3, 3))
        self._cal_t = np.zeros((3, params.bias_fit_points))
        self._cal_b = np.zeros((3, params.bias_fit_points))
        self._cal_n = np.zeros(3, np.int64)
        self._pend_t = np.zeros((3, 2))
        self._pend_b = np.zeros((3, 2))
        self._pend_n = np.zeros(3, np.int64)
        self._trusted = np.zeros(3, np.bool_)
        self._rev_t = np.full(3, -np.inf)
        self._rev_o = np.zeros(3)
        self._pol = np.zeros(3, np.int64)
        self._ring = np.zeros((3, cap, 4))
        self._ring_n = np.zeros(3, np.int64)
        self._pre = np.zeros((3, _SEG))
        self._post = np.zeros((3, _SEG))
        self._post_on = np.zeros(3, np.bool_)
        self._last = np.full(3, np.nan)

    def start(self, t_s: float) -> None:
        """The session starts at `t_s` (the first sample): the at-rest calibration counts from there."""
        if np.isnan(self._sf[0]):
            self._sf[0] = t_s

    def process(self, t_s, dc_m_s2, rate_rad_s, ok, dc_var):
        """Rates (M, 3) and reason bits (M,) for rows with per-disc DC level, disc rate, usability and
        DC variance (each (M, 3))."""
        m = len(t_s)
        omega = np.full((m, 3), np.nan)
        reason = np.zeros(m, np.uint32)
        if m == 0:
            return omega, reason
        p = self.params
        f64 = np.float64
        _rate_kernel(np.ascontiguousarray(t_s, f64), np.ascontiguousarray(dc_m_s2, f64),
                     np.ascontiguousarray(rate_rad_s, f64), np.ascontiguousarray(ok, np.bool_),
                     np.ascontiguousarray(dc_var, f64), self.radius, p.calibration_s, p.reversal,
                     p.reversal_average_s, p.reversal_max_gap_s, p.reversal_steady_m_s2,
                     p.reversal_reject_m_s2, self._sf, self._cal, self._cal_t, self._cal_b, self._cal_n,
                     self._pend_t, self._pend_b, self._pend_n, self._trusted, self._rev_t, self._rev_o, self._pol,
                     self._ring, self._ring_n, self._pre, self._post, self._post_on, self._last, omega, reason)
        return omega, reason

    def bias_m_s2(self, t_s: float) -> np.ndarray:
        """Current bias model of each disc at t_s (NaN where none is trusted yet)."""
        return np.array([_bias_at(self._cal_t, self._cal_b, self._cal_n, d, t_s) if self._trusted[d] else np.nan
                         for d in range(3)])
