"""`demod`: least-squares demodulation of every disc over a sliding window of whole turns.

Each disc's readings in the window, less the centripetal term r w^2 of each sample's measured
disc rate (so once-per-revolution speed ripple does not reach the coefficients; the removed level
is added back into the DC term), are fitted with [cos theta, sin theta, 1] (by default plus the
trend terms tau cos theta, tau sin theta, tau; optionally cos 2 theta, sin 2 theta) at the
measured encoder angles; the two discs that see a body axis are fused with inverse-variance
weights. Output at the grid times k / rate_hz; each estimate refers to the middle of its window.
Windows are whole blocks of rows (a sixteenth of a turn at the rig's top rate), so a window of K
turns is K turns to within one block. The fit needs no evenly spaced samples: a window with a few
lost samples stays valid (`max_lost_fraction`, `max_gap_turns`). The DC term feeds the
rate-from-DC model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

from . import blocks, lsq
from .base import Estimator
from .common import RateParams, ValidityParams
from .estimates import Estimates
from .flags import Invalid, bit
from .fusion import fuse
from .grid import OutputGrid, forward_fill
from .params import param
from .rate import RateFromDC
from .spec import ChartStyle, MethodSpec, Timing

SUPERBLOCK = 1024
"""Blocks per restart of the running sums."""
REVERSAL_SLACK_COUNTS = 4
"""Travelled angle beyond the net angle, in encoder counts, that counts as a direction change."""


@dataclass(frozen=True)
class DemodParams(ValidityParams, RateParams):
    window_turns: int = param(4, "window length in whole turns of each disc", ge=1, le=10000)
    rate_hz: float = param(100.0, "output rate (estimates per second)", gt=0)
    harmonics_2w: bool = param(False, "also fit cos 2 theta, sin 2 theta (cross-axis rate terms)")
    trend: bool | None = param(
        None, "also fit tau cos theta, tau sin theta, tau: acceleration and DC level changing linearly "
              "across the window (keeps dA/dt out of the DC level and so the rate, and a changing DC "
              "level out of A); none: on for windows of 2 turns or more (at 1 turn they cost a factor "
              "of ~20 in variance)")
    trend_sigmas: float = param(
        5.0, "the trend terms correct the fit in full where the window resolves a trend at this many "
             "standard deviations (joint test of the three trend coefficients), not at all below this minus 2, "
             "in proportion between: a steady scene pays no variance for them; 0: always (plain least squares)",
        ge=0)
    noise_var_m2_s4: float | None = param(
        None, "accelerometer noise variance for the fusion weights (none: from the fit residuals)", gt=0)
    max_lost_fraction: float = param(
        0.05, "a window stays valid with up to this fraction of its samples lost (the fit needs no evenly "
              "spaced samples); beyond it GAP (0: any lost sample)", ge=0, lt=1)
    max_gap_turns: float = param(
        0.25, "longest gap between consecutive samples inside a valid window, in turns of the disc; a "
              "longer one is GAP", gt=0, le=0.5)


class DemodEstimator(Estimator):
    name = "demod"
    params: DemodParams

    def __init__(self, rig: RigInfo, params: DemodParams):
        self.params = params
        self.rig = rig
        self.max_window_s = params.window_turns * 2.0 * math.pi / params.min_rate_rad_s
        self._gap_s = params.gap_s(rig)
        self.trend = params.trend if params.trend is not None else params.window_turns >= 2
        self._design = lsq.make_design(params.harmonics_2w, self.trend)
        self._src = lsq.term_sources(self._design, params.harmonics_2w)
        self._n_base = self._design.p - (3 if self.trend else 0)
        self._nbase = len(blocks.base_layout(params.harmonics_2w))
        self.block = blocks.block_rows(rig.odr_hz, rig.max_rate_rad_s)
        n_t = len(self._design.term_k)
        self._bh = blocks.BlockHistory(self.max_window_s, self._nbase, n_t)
        self._rows = 0
        self._sf = np.zeros(17)
        self._si = np.zeros(10, np.int64)
        self._part = np.zeros((3, 19))
        self._radius = np.asarray(rig.radius_m, np.float64)
        self._acc = np.zeros((3, n_t))
        self._out_sum = np.empty((0, 3, self._nbase))
        self._anchor = np.zeros(1)
        self._slack = REVERSAL_SLACK_COUNTS * 2.0 * math.pi / rig.encoder_cpr
        self._grid = OutputGrid(params.rate_hz)
        self._rate = RateFromDC(params, rig.radius_m, params.rate_hz)
        self._last_half_s = np.nan
        self._t_first_s = np.nan

    def update(self, batch: SampleBatch) -> Estimates:
        n = len(batch)
        if not n:
            return Estimates.empty()
        p = self.params
        cap = n // self.block + 2
        if len(self._out_sum) < cap:
            self._out_sum = np.empty((cap, 3, self._nbase))
        out_sum = self._out_sum
        bh = self._bh
        o = bh.reserve(cap)
        nb = blocks.accumulate(np.ascontiguousarray(batch.t_s, np.float64), np.ascontiguousarray(batch.seq, np.int64),
                               np.ascontiguousarray(batch.angle_rad, np.float64),
                               np.ascontiguousarray(batch.accel_m_s2, np.float64),
                               np.ascontiguousarray(batch.disc_rate_rad_s, np.float64), self._radius, self._rows,
                               self.block, p.saturation_level_m_s2(self.rig), self._gap_s, float(self.rig.odr_hz),
                               p.harmonics_2w, self._sf, self._si, self._part, out_sum, o["t"], o["n"], o["gap"],
                               o["gap_s"], o["psi"], o["phi"], o["satc"])
        if self._rows == 0:
            self._grid.take(float(batch.t_s[0]), -math.inf)
            # until a window is full, label estimates half a nominal window back (but not before the
            # middle of the data so far), so t_s is monotonic and inside the data
            spin_rad_s = max(float(np.max(np.abs(batch.disc_rate_rad_s[0]))), p.min_rate_rad_s)
            self._last_half_s = p.window_turns * math.pi / spin_rad_s
            self._t_first_s = float(batch.t_s[0])
            self._rate.start(float(batch.t_s[0]))
        self._rows += n
        if nb == 0:
            return Estimates.empty()
        lsq.block_terms(out_sum[:nb], o["n"][:nb].astype(np.float64), o["t"][:nb, 0], bh.b0 + len(bh), SUPERBLOCK,
                        self._acc, self._anchor, self._design.term_k, self._src, o["terms"][:nb], o["anchor"][:nb])
        bh.commit(nb)
        out = self._estimate(self._grid.take(None, float(bh.t[-1, 2])))
        bh.trim()
        return out

    def finish(self) -> Estimates:
        return Estimates.empty()

    def _estimate(self, t_out: np.ndarray) -> Estimates:
        bh, p, dz = self._bh, self.params, self._design
        m = len(t_out)
        if m == 0:
            return Estimates.empty()
        be = np.searchsorted(bh.t[:, 2], t_out, side="right") - 1
        early = be < 2
        be = np.maximum(be, 2)
        if len(bh) < 3:  # no window fits yet (the first block only starts one)
            bs, be = np.zeros((m, 3), np.int64), np.zeros(m, np.int64)
            flags, rate = np.full((m, 3), bit(Invalid.TOO_FEW_SAMPLES), np.uint32), np.full((m, 3), np.nan)
        else:
            bs, flags, rate = blocks.turn_windows(bh, be, p.window_turns, self.max_window_s, p.min_rate_rad_s,
                                                  p.rate_tolerance, self._slack, p.max_lost_fraction, p.max_gap_turns)
            # an output instant inside lost samples (more than a window may hold)
            flags[blocks.in_gap(bh, be, t_out, rate, p.max_gap_turns)] |= bit(Invalid.GAP)
        flags[early] |= bit(Invalid.TOO_FEW_SAMPLES)
        usable = flags == 0
        tc = 0.5 * (bh.t[bs, 1] + bh.t[be, 2][:, None])
        sums = np.empty((m, 3, len(dz.term_k)))
        lsq.window_sums(bh.terms, bh.anchor, bh.b0, SUPERBLOCK, bs, be, tc, dz.term_k, dz.term_lower, sums)
        ncum = np.cumsum(bh.n)
        count = ncum[be][:, None] - ncum[bs] + bh.n[bs]
        coef = np.empty((m, 3, dz.p))
        var = np.empty((m, 3, dz.p))
        ok = np.empty((m, 3), np.bool_)
        lsq.fit(sums, count, dz.gram_coef, dz.gram_idx, dz.rhs_idx, dz.yy_idx, p.noise_var_m2_s4 or 0.0,
                self._n_base, p.trend_sigmas, coef, var, ok)
        flags[usable & ~ok] |= bit(Invalid.TOO_FEW_SAMPLES)
        usable &= ok
        coef[~usable] = np.nan
        var[~usable] = np.nan
        accel = fuse(coef[:, :, 0], coef[:, :, 1], var[:, :, 0], var[:, :, 1])
        n_used = usable.sum(axis=1)
        mid = np.where(usable, tc, 0.0).sum(axis=1) / np.maximum(n_used, 1)
        half = np.where(usable, bh.t[be, 2][:, None] - tc, 0.0).sum(axis=1) / np.maximum(n_used, 1)
        half = forward_fill(np.where(n_used > 0, half, np.nan), self._last_half_s)
        self._last_half_s = half[-1]
        t_s = np.where(n_used > 0, mid, np.maximum(t_out - half, 0.5 * (self._t_first_s + t_out)))
        reason = np.bitwise_or.reduce(flags, axis=1).astype(np.uint32)
        dc = coef[:, :, 2] - lsq.removed_level(sums, dz.level_idx)
        omega, rate_reason = self._rate.process(t_s, dc, rate, usable, var[:, :, 2])
        valid = np.isfinite(accel).all(axis=1)
        return Estimates(t_s, accel, omega, valid, reason | rate_reason, dc)


def _response(params: DemodParams, f_hz: float, timing: Timing) -> complex:
    """The fit averages the acceleration over its window of K turns: sinc(f K T)."""
    return complex(np.sinc(f_hz * params.window_turns * timing.turn_s))


SPEC = MethodSpec(
    name="demod", estimator=DemodEstimator, params=DemodParams,
    summary="least-squares fit of cos, sin, 1 over a sliding window of whole turns, two discs fused",
    style=ChartStyle("s", "tab:blue"),
    span_s=lambda params, timing: params.window_turns * timing.turn_s,
    response=_response)
