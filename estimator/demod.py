"""`demod`: least-squares demodulation of every disc over a sliding window of whole turns.

Each disc's readings in the window are fitted with [cos theta, sin theta, 1] (optionally plus
[cos 2 theta, sin 2 theta]) at the measured encoder angles; the two discs that see a body axis
are fused with inverse-variance weights. Output at the grid times k / rate_hz; each estimate
refers to the middle of its window. The DC term feeds the rate-from-DC model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

from . import lsq
from .base import Estimator
from .common import RateParams, ValidityParams
from .estimates import Estimates
from .features import History, end_rows, turn_windows
from .flags import Invalid, bit
from .fusion import fuse
from .grid import OutputGrid, forward_fill
from .params import param
from .rate import RateFromDC


@dataclass(frozen=True)
class DemodParams(ValidityParams, RateParams):
    window_turns: int = param(4, "window length in whole turns of each disc", ge=1, le=10000)
    rate_hz: float = param(100.0, "output rate (estimates per second)", gt=0)
    harmonics_2w: bool = param(False, "also fit cos 2 theta, sin 2 theta (cross-axis rate terms)")
    trend: bool = param(True, "also fit tau cos theta, tau sin theta, tau: acceleration and DC level "
                              "changing linearly across the window (keeps dA/dt out of the DC level and "
                              "so the rate, and a changing DC level out of A)")
    noise_var_m2_s4: float | None = param(
        None, "accelerometer noise variance for the fusion weights (none: from the fit residuals)", gt=0)


class DemodEstimator(Estimator):
    name = "demod"

    def __init__(self, rig: RigInfo, params: DemodParams):
        self.params = params
        self.rig = rig
        self.max_window_s = params.window_turns * 2.0 * math.pi / params.min_rate_rad_s
        self._hist = History(self.max_window_s, params.saturation_level_m_s2(rig), params.gap_s(rig))
        self._gap_s = params.gap_s(rig)
        self._design = lsq.make_design(params.harmonics_2w, params.trend)
        self._block = lsq.block_rows(rig.odr_hz, rig.max_rate_rad_s)
        self._acc = np.zeros((3, len(self._design.term_k)))
        self._anchor = np.zeros(1)
        self._grid = OutputGrid(params.rate_hz)
        self._rate = RateFromDC(params, rig.radius_m, params.rate_hz)
        self._last_half_s = np.nan

    def update(self, batch: SampleBatch) -> Estimates:
        if not len(batch):
            return Estimates.empty()
        h = self._hist
        p = self.params
        n = len(batch)
        dz = self._design
        sums = np.empty((n, 3, self._acc.shape[1]))
        anchors = np.empty(n)
        lsq.running_sums(np.ascontiguousarray(batch.t_s, np.float64),
                         np.ascontiguousarray(batch.angle_rad, np.float64),
                         np.ascontiguousarray(batch.accel_m_s2, np.float64), h.abs0 + len(h), self._block,
                         self._acc, self._anchor, dz.term_k, dz.term_kind, dz.term_n, dz.term_y, sums, anchors)
        h.append(batch, sums=sums, anchors=anchors)
        t_out = self._grid.take(h.t[0] if h.at_stream_start else None, h.t[-1])
        out = self._estimate(t_out)
        h.trim()
        return out

    def finish(self) -> Estimates:
        return Estimates.empty()

    def _estimate(self, t_out: np.ndarray) -> Estimates:
        h, p = self._hist, self.params
        m = len(t_out)
        if m == 0:
            return Estimates.empty()
        e = end_rows(h.t, t_out)
        s, flags, rate = turn_windows(h, e, p.window_turns, self.max_window_s, p.min_rate_rad_s,
                                      p.rate_tolerance, self.rig.encoder_cpr)
        in_gap = t_out - h.t[e] > self._gap_s
        flags[in_gap] |= bit(Invalid.GAP)
        usable = flags == 0
        dz = self._design
        sums = np.empty((m, 3, self._acc.shape[1]))
        lsq.window_sums(h.extra["sums"], h.extra["anchors"], h.t, h.abs0, self._block, s, e, dz.term_k,
                        dz.term_lower, sums)
        coef = np.empty((m, 3, dz.p))
        var = np.empty((m, 3, dz.p))
        ok = np.empty((m, 3), np.bool_)
        lsq.fit(sums, e[:, None] - s + 1, dz.gram_coef, dz.gram_idx, dz.rhs_idx, dz.yy_idx,
                p.noise_var_m2_s4 or 0.0, coef, var, ok)
        flags[usable & ~ok] |= bit(Invalid.TOO_FEW_SAMPLES)
        usable &= ok
        coef[~usable] = np.nan
        var[~usable] = np.nan
        accel = fuse(coef[:, :, 0], coef[:, :, 1], var[:, :, 0], var[:, :, 1])
        half = np.where(usable, 0.5 * (h.t[e][:, None] - h.t[s]), 0.0).sum(axis=1)
        n_used = usable.sum(axis=1)
        half = np.where(n_used > 0, half / np.maximum(n_used, 1), np.nan)
        mid = h.t[e] - half
        half = forward_fill(half, self._last_half_s)
        self._last_half_s = half[-1]
        t_s = np.where(n_used > 0, mid, np.where(np.isfinite(half), t_out - half, t_out))
        reason = np.bitwise_or.reduce(flags, axis=1).astype(np.uint32)
        dc = coef[:, :, 2]
        omega, rate_reason = self._rate.process(t_s, dc, rate, usable, var[:, :, 2])
        reason |= rate_reason
        valid = np.isfinite(accel).all(axis=1)
        return Estimates(t_s, accel, omega, valid, reason, dc)
