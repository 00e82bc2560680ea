"""`quarter-turn`: the paper's method. Per disc and turn, the samples nearest theta = 0, pi/2,
pi, 3 pi/2 (by the measured encoder angle); half-differences of opposite samples give the cos
and sin coefficients, half-sums the DC level; the two discs that see a body axis are averaged.
One estimate per turn, at the mean time of the samples used; while no disc completes a turn, an
estimate flagged DISC_STOPPED every `stopped_interval_s`.

With eqs 12-14 (disc about Z reads A_x cos + A_y sin + DC): cos = (a(0) - a(pi)) / 2,
sin = (a(pi/2) - a(3 pi/2)) / 2, whatever the spin direction (samples are identified by angle).
The differences are taken at the samples' measured angles (a 2x2 solve that reduces to those
half-differences at exact quarters), so a sample a little off its quarter (high-rate data, a
calibrated encoder offset) does not leak one coefficient into the other.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

from .base import Estimator
from .common import RateParams, ValidityParams
from .estimates import Estimates
from .features import FeatureStream
from .flags import BAD_ORDER_BIT, DISC_STOPPED_BIT, GAP_BIT, NO_TURN_BIT, NOT_AT_SPEED_BIT, REVERSING_BIT, SATURATED_BIT
from .fusion import fuse
from .params import param
from .rate import RateFromDC
from .rowstep import saturated
from .spec import ChartStyle, MethodSpec, Timing

HALF_PI = 0.5 * math.pi

# per-disc visit state: sector, best distance, y, t, phi, saturated
# per-disc turn state: n visits, direction, then 4 x (sector, y, t, phi, saturated)
_RES = 7  # result columns: t, cos, sin, dc, dc variance, signed rate, span


@numba.njit(cache=True, nogil=True)
def _emit(res, res_flag, res_n, d, vals, flag):
    k = res_n[d]
    for c in range(_RES):
        res[d, k, c] = vals[c]
    res_flag[d, k] = flag
    res_n[d] = k + 1


@numba.njit(cache=True, nogil=True)
def _close_turn(turn, d, flag, min_rate, tol, dc_tol, res, res_flag, res_n):
    """Emit the turn being built (complete when 4 visits, else flagged) and clear it."""
    nv = int(turn[d, 0])
    if nv == 0:
        return
    vals = np.full(_RES, np.nan)
    tsum = 0.0
    for v in range(nv):
        tsum += turn[d, 2 + 5 * v + 2]
    vals[0] = tsum / nv
    vals[6] = turn[d, 2 + 5 * (nv - 1) + 2] - turn[d, 2 + 2]
    if nv == 4 and flag == 0:
        y = np.empty(4)
        th = np.empty(4)
        sat = False
        for v in range(4):
            y[int(turn[d, 2 + 5 * v])] = turn[d, 2 + 5 * v + 1]
            th[int(turn[d, 2 + 5 * v])] = turn[d, 2 + 5 * v + 3]
            sat = sat or turn[d, 2 + 5 * v + 4] > 0
        t0, t1, t2, t3 = turn[d, 4], turn[d, 9], turn[d, 14], turn[d, 19]
        p0, p1, p2, p3 = turn[d, 5], turn[d, 10], turn[d, 15], turn[d, 20]
        w = (p3 - p0) / (t3 - t0)
        wa = (p2 - p0) / (t2 - t0)
        wb = (p3 - p1) / (t3 - t1)
        if sat:
            flag |= SATURATED_BIT
        if not (abs(w) >= min_rate):
            flag |= DISC_STOPPED_BIT
        elif abs(wa - wb) > tol * abs(w) or abs(wa * wa - wb * wb) > dc_tol:
            flag |= NOT_AT_SPEED_BIT
        if flag == 0:
            # opposite-sample differences at the measured angles: y0 - y2 = c (cos th0 - cos th2)
            # + s (sin th0 - sin th2), likewise y1 - y3; at exact quarters c = (y0 - y2) / 2 and
            # s = (y1 - y3) / 2, the paper's half-differences
            ca, sa = math.cos(th[0]) - math.cos(th[2]), math.sin(th[0]) - math.sin(th[2])
            cb, sb = math.cos(th[1]) - math.cos(th[3]), math.sin(th[1]) - math.sin(th[3])
            det = ca * sb - sa * cb
            d02, d13 = y[0] - y[2], y[1] - y[3]
            c = (d02 * sb - sa * d13) / det
            sn = (ca * d13 - cb * d02) / det
            csum = math.cos(th[0]) + math.cos(th[1]) + math.cos(th[2]) + math.cos(th[3])
            ssum = math.sin(th[0]) + math.sin(th[1]) + math.sin(th[2]) + math.sin(th[3])
            h1 = 0.5 * (y[0] + y[2])
            h2 = 0.5 * (y[1] + y[3])
            vals[1] = c
            vals[2] = sn
            vals[3] = 0.5 * (h1 + h2) - 0.25 * (c * csum + sn * ssum)
            vals[4] = 0.25 * (h1 - h2) ** 2
            vals[5] = w
    elif flag == 0:
        flag = BAD_ORDER_BIT
    _emit(res, res_flag, res_n, d, vals, flag)
    turn[d, 0] = 0.0


@numba.njit(cache=True, nogil=True)
def _visit_done(visit, turn, d, min_rate, tol, dc_tol, res, res_flag, res_n):
    """The disc left the sector of `visit`: add its nearest sample to the turn being built."""
    sector = int(visit[d, 0])
    nv = int(turn[d, 0])
    if nv == 1:
        step = (sector - int(turn[d, 2])) & 3
        if step == 1 or step == 3:
            turn[d, 1] = 1.0 if step == 1 else -1.0
        else:
            _close_turn(turn, d, BAD_ORDER_BIT, min_rate, tol, dc_tol, res, res_flag, res_n)
            nv = 0
    elif nv > 1:
        prev = int(turn[d, 2 + 5 * (nv - 1)])
        if sector != ((prev + int(turn[d, 1])) & 3):
            back = sector == ((prev - int(turn[d, 1])) & 3)
            _close_turn(turn, d, REVERSING_BIT if back else BAD_ORDER_BIT, min_rate, tol, dc_tol, res, res_flag, res_n)
            nv = 0
    if nv == 0 and sector != 0:
        return
    base = 2 + 5 * nv
    turn[d, base] = sector
    turn[d, base + 1] = visit[d, 2]
    turn[d, base + 2] = visit[d, 3]
    turn[d, base + 3] = visit[d, 4]
    turn[d, base + 4] = visit[d, 5]
    turn[d, 0] = nv + 1
    if nv + 1 == 4:
        _close_turn(turn, d, np.uint32(0), min_rate, tol, dc_tol, res, res_flag, res_n)


@numba.njit(cache=True, nogil=True)
def _pick(t, angle, accel, phi, gapc, gap_prev, sat_level, min_rate, tol, dc_tol, max_turn_s, visit, turn,
          res, res_flag, res_n):
    """Run the per-disc quarter-angle state machine over new rows; completed turns go to res.

    A turn still open max_turn_s after its first visit (a disc below 7/8 of min_rate) is closed as
    DISC_STOPPED, and a first-quarter visit that has not started a turn forgets a nearest sample
    older than that, so no pending turn refers further back than max_turn_s (see `_earliest`)."""
    for i in range(t.shape[0]):
        gap = gapc[i] != gap_prev[0]
        gap_prev[0] = gapc[i]
        for d in range(3):
            th = angle[i, d]
            q = int(np.floor(th / HALF_PI + 0.5)) & 3
            dist = th - q * HALF_PI
            dist = abs(dist - 2.0 * math.pi * np.floor(dist / (2.0 * math.pi) + 0.5))
            if gap:
                if turn[d, 0] > 0:
                    _close_turn(turn, d, GAP_BIT, min_rate, tol, dc_tol[d], res, res_flag, res_n)
                visit[d, 0] = -1.0
            if turn[d, 0] > 0 and t[i] - turn[d, 4] > max_turn_s:
                _close_turn(turn, d, DISC_STOPPED_BIT, min_rate, tol, dc_tol[d], res, res_flag, res_n)
            if turn[d, 0] == 0 and visit[d, 0] == 0 and t[i] - visit[d, 3] > max_turn_s:
                visit[d, 1] = np.inf
            if q != int(visit[d, 0]):
                if visit[d, 0] >= 0:
                    _visit_done(visit, turn, d, min_rate, tol, dc_tol[d], res, res_flag, res_n)
                visit[d, 0] = q
                visit[d, 1] = np.inf
            if dist < visit[d, 1]:
                visit[d, 1] = dist
                visit[d, 2] = accel[i, d]
                visit[d, 3] = t[i]
                visit[d, 4] = phi[d, i]
                visit[d, 5] = 1.0 if saturated(accel[i, d], sat_level) else 0.0


@numba.njit(cache=True, nogil=True)
def _earliest(visit, turn):
    """Lower bound of the time of any turn result still to come: a result's time is the mean of
    its visits' sample times, none earlier than its turn's first visit or, before that, the
    nearest sample so far of the first-quarter visit that may start it."""
    low = np.inf
    for d in range(3):
        if turn[d, 0] > 0:
            low = min(low, turn[d, 4])
        elif visit[d, 0] == 0:
            low = min(low, visit[d, 3])
    return low


@numba.njit(cache=True, nogil=True)
def _stopped_rows(until, t_last, period, mt, absent, row_t, m):
    """Rows flagged DISC_STOPPED at the instants k * period that are at least a period after the
    previous row (mt[0]) and before `until` (and not after the latest sample t_last)."""
    while True:
        tk = math.ceil((mt[0] + period) / period) * period
        if not (tk < until and tk <= t_last):
            return m
        row_t[m] = tk
        for d in range(3):
            absent[m, d] = DISC_STOPPED_BIT
        mt[0] = tk
        m += 1


@numba.njit(cache=True, nogil=True)
def _merge_queues(q, qf, qn, qpos, t_now, t_last, earliest, min_rate, max_turn_s, period, mt, last_t, last_f,
                  idx, absent, row_t):
    """Rows of turn results, one per disc at most, whose times are within half a turn of each
    other; idx[row, disc] = queue position (-1: none), absent[row, disc] why a disc is not in the
    row. Stops while a disc with an empty queue could still deliver a matching turn. Between rows
    more than `period` apart (all discs stopped: no turns at all), rows with idx -1 everywhere at
    the instants k * period (row_t; NaN for turn rows), emitted once no turn result can come before
    them (`earliest`). Advances qpos; mt[0] = time of the last row, last_t / last_f = time and flag
    of each disc's last turn in a row. Returns the number of rows."""
    m = 0
    while True:
        t_min = np.inf
        top = 0.0
        for d in range(3):
            if qpos[d] < qn[d]:
                t_min = min(t_min, q[d, qpos[d], 0])
                w = abs(q[d, qpos[d], 5])
                if np.isfinite(w):
                    top = max(top, w)
        if t_min == np.inf:
            return _stopped_rows(earliest, t_last, period, mt, absent, row_t, m)
        tol = math.pi / max(top, min_rate)
        waiting = False
        for d in range(3):
            member = qpos[d] < qn[d] and q[d, qpos[d], 0] <= t_min + tol
            if not member and qpos[d] >= qn[d]:
                waiting = True
        if waiting and t_now <= t_min + tol + max_turn_s:
            return _stopped_rows(min(earliest, t_min), t_last, period, mt, absent, row_t, m)
        m = _stopped_rows(t_min, t_last, period, mt, absent, row_t, m)
        tsum = 0.0
        k = 0
        for d in range(3):
            if qpos[d] < qn[d] and q[d, qpos[d], 0] <= t_min + tol:
                idx[m, d] = qpos[d]
                last_t[d] = q[d, qpos[d], 0]
                last_f[d] = qf[d, qpos[d]]
                tsum += last_t[d]
                k += 1
                qpos[d] += 1
            elif t_min - last_t[d] <= max_turn_s + tol and (last_f[d] & DISC_STOPPED_BIT) == 0:
                absent[m, d] = NO_TURN_BIT  # turning, slower than the others: its turn is near another row
            else:
                absent[m, d] = DISC_STOPPED_BIT
        mt[0] = tsum / k
        row_t[m] = np.nan
        m += 1


@dataclass(frozen=True)
class QuarterTurnParams(ValidityParams, RateParams):
    max_dc_change_m_s2: float = param(
        0.05, "a turn whose centripetal term r w^2 changes by more than this between its two halves is "
              "not at speed (the change leaks into the half-differences)", gt=0)
    stopped_interval_s: float | None = param(
        None, "while no disc completes a turn, an estimate flagged DISC_STOPPED every this many seconds "
              "(none: one turn at min_rate_rad_s)", gt=0)


class QuarterTurnEstimator(Estimator):
    name = "quarter-turn"
    params: QuarterTurnParams

    def __init__(self, rig: RigInfo, params: QuarterTurnParams):
        self.params = params
        self.rig = rig
        self._features = FeatureStream(params.gap_s(rig))
        self._visit = np.full((3, 6), -1.0)
        self._turn = np.zeros((3, 2 + 5 * 4))
        self._gap_prev = np.zeros(1, np.int64)
        self._q = np.empty((3, 1, _RES))
        self._qf = np.zeros((3, 1), np.uint32)
        self._qn = np.zeros(3, np.int64)
        self._qpos = np.zeros(3, np.int64)
        self.max_turn_s = 2.0 * math.pi / params.min_rate_rad_s
        self._period = params.stopped_interval_s or self.max_turn_s
        self._mt = np.full(1, np.nan)  # time of the last row (the first sample's before any)
        self._last_t = np.full(3, -np.inf)
        self._last_f = np.zeros(3, np.uint32)
        self._t_last = -math.inf
        self._dc_tol = params.max_dc_change_m_s2 / np.asarray(rig.radius_m, np.float64)  # limit on |wa^2 - wb^2|
        self._rate = RateFromDC(params, rig.radius_m, 1.5 * rig.max_rate_rad_s / (2.0 * math.pi) + 1.0)

    def update(self, batch: SampleBatch) -> Estimates:
        if not len(batch):
            return Estimates.empty()
        n = len(batch)
        if math.isnan(self._mt[0]):
            self._mt[0] = float(batch.t_s[0])
        self._t_last = float(batch.t_s[-1])
        phi, gapc = self._features.compute(batch)
        res = np.empty((3, n + 3, _RES))
        res_flag = np.zeros((3, n + 3), np.uint32)
        res_n = np.zeros(3, np.int64)
        p = self.params
        _pick(np.ascontiguousarray(batch.t_s, np.float64), np.ascontiguousarray(batch.angle_rad, np.float64),
              np.ascontiguousarray(batch.accel_m_s2, np.float64), phi, gapc, self._gap_prev,
              p.saturation_level_m_s2(self.rig), p.min_rate_rad_s, p.rate_tolerance, self._dc_tol, self.max_turn_s,
              self._visit, self._turn, res, res_flag, res_n)
        self._queue(res, res_flag, res_n)
        return self._merge(float(batch.t_s[-1]), _earliest(self._visit, self._turn))

    def finish(self) -> Estimates:
        """End of stream: the last visit of each disc is complete too (it may close a turn)."""
        res = np.empty((3, 2, _RES))
        res_flag = np.zeros((3, 2), np.uint32)
        res_n = np.zeros(3, np.int64)
        p = self.params
        for d in range(3):
            if self._visit[d, 0] >= 0:
                _visit_done(self._visit, self._turn, d, p.min_rate_rad_s, p.rate_tolerance, self._dc_tol[d], res,
                            res_flag, res_n)
                self._visit[d, 0] = -1.0
        self._queue(res, res_flag, res_n)
        return self._merge(math.inf, math.inf)

    def _queue(self, res, res_flag, res_n) -> None:
        """Append new per-disc turn results to the queues (dropping the ones already merged)."""
        keep = [slice(self._qpos[d], self._qn[d]) for d in range(3)]
        n_new = max(int(self._qn[d] - self._qpos[d] + res_n[d]) for d in range(3))
        q = np.empty((3, max(n_new, 1), _RES))
        qf = np.zeros((3, max(n_new, 1)), np.uint32)
        qn = np.zeros(3, np.int64)
        for d in range(3):
            old = self._qn[d] - self._qpos[d]
            q[d, :old] = self._q[d, keep[d]]
            qf[d, :old] = self._qf[d, keep[d]]
            q[d, old:old + res_n[d]] = res[d, :res_n[d]]
            qf[d, old:old + res_n[d]] = res_flag[d, :res_n[d]]
            qn[d] = old + res_n[d]
        self._q, self._qf, self._qn, self._qpos = q, qf, qn, np.zeros(3, np.int64)

    def _merge(self, t_now: float, earliest: float) -> Estimates:
        """Group the three discs' turns that belong together (times within half a turn) into rows,
        with DISC_STOPPED rows every `stopped_interval_s` while no disc delivers a turn.

        A group is closed once no disc can still deliver a matching turn, and a stopped row once no
        turn can come before it, so the rows do not depend on chunking.
        """
        t_last = self._t_last
        cap = int(self._qn.sum()) + 2
        if t_last > self._mt[0]:
            cap += int((t_last - self._mt[0]) / self._period) + 2
        idx = np.full((cap, 3), -1, np.int64)
        absent = np.zeros((cap, 3), np.uint32)
        row_t = np.empty(cap)
        m = _merge_queues(self._q, self._qf, self._qn, self._qpos, t_now, t_last, earliest,
                          self.params.min_rate_rad_s, self.max_turn_s, self._period, self._mt, self._last_t,
                          self._last_f, idx, absent, row_t)
        return self._rows(idx[:m], absent[:m], row_t[:m])

    def _rows(self, idx, absent, row_t) -> Estimates:
        m = len(idx)
        if m == 0:
            return Estimates.empty()
        present = idx >= 0
        d_idx = np.broadcast_to(np.arange(3), idx.shape)
        res = self._q[d_idx, np.maximum(idx, 0)]  # (m, 3, _RES)
        flag = np.where(present, self._qf[d_idx, np.maximum(idx, 0)], absent).astype(np.uint32)
        with np.errstate(invalid="ignore"):
            t = np.where(present, res[:, :, 0], 0.0).sum(axis=1) / present.sum(axis=1)
        t = np.where(np.isnan(row_t), t, row_t)
        reason = np.bitwise_or.reduce(flag, axis=1).astype(np.uint32)
        good = present & (flag == 0)
        cos, sin, dc, dcv, w = (np.where(good, res[:, :, c], np.nan) for c in (1, 2, 3, 4, 5))
        accel = fuse(cos, sin)
        ok = np.isfinite(dc)
        omega, rate_reason = self._rate.process(t, dc, w, ok, dcv)
        return Estimates(t, accel, omega, np.isfinite(accel).all(axis=1), reason | rate_reason, dc)


def _response(params: QuarterTurnParams, f_hz: float, timing: Timing) -> complex:
    """Each axis is the mean of a cos pair and a sin pair, each pair half a turn apart and centred
    an eighth of a turn either side of the estimate's instant."""
    return complex(math.cos(math.pi * f_hz * timing.turn_s / 2) * math.cos(math.pi * f_hz * timing.turn_s / 4))


SPEC = MethodSpec(
    name="quarter-turn", estimator=QuarterTurnEstimator, params=QuarterTurnParams,
    summary="the paper's method: samples at the four quarter angles of each turn, half-differences, "
            "two discs averaged; one estimate per turn",
    style=ChartStyle("o", "tab:red"),
    span_s=lambda params, timing: timing.turn_s,
    response=_response)
