"""`strapdown`: the paper's comparison baseline. Three accelerometers fixed along body X, Y, Z
(the batch's accel columns carry them: `SimBlock.fixed_accel_m_s2`, or /reference/fixed_accel
in a log); the estimate is the reading itself, optionally averaged over intervals of 1/rate_hz.
Bias and drift go straight into the estimate: that is the point of the comparison. No rate."""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import GAP_HELP, RigInfo

from .base import Estimator
from .estimates import Estimates
from .flags import GAP_BIT, SATURATED_BIT
from .params import param
from .rowstep import STEP_OK, saturated, step_kind
from .spec import ChartStyle, Inputs, MethodSpec, Timing


@dataclass(frozen=True)
class StrapdownParams:
    rate_hz: float | None = param(
        None, "average the readings over intervals of 1/rate_hz s (none: one estimate per sample)", gt=0)
    saturation_fraction: float = param(
        0.98, "a reading at or beyond this fraction of the full scale counts as saturated", gt=0, le=1)
    max_gap_s: float | None = param(None, GAP_HELP, gt=0)


@numba.njit(cache=True, nogil=True)
def _bins(t, y, seq, rate_hz, sat_level, gap_s, st, flag, acc, out_t, out_y, out_flag):
    """Average rows per interval [k, k+1) / rate_hz; st = [bin, started, t_prev, seq_prev], flag (1,),
    acc = [n, sum t, sum y x3]. Returns the number of closed intervals written."""
    m = 0
    for i in range(t.shape[0]):
        k = np.floor(t[i] * rate_hz)
        if st[1] and k != st[0]:
            out_t[m] = acc[1] / acc[0]
            for c in range(3):
                out_y[m, c] = acc[2 + c] / acc[0]
            out_flag[m] = flag[0]
            m += 1
            for c in range(5):
                acc[c] = 0.0
            flag[0] = 0
        if st[1] and k == st[0] and step_kind(int(seq[i] - st[3]), t[i] - st[2], gap_s) != STEP_OK:
            flag[0] |= GAP_BIT
        for c in range(3):
            if saturated(y[i, c], sat_level):
                flag[0] |= SATURATED_BIT
        st[0] = k
        st[1] = 1.0
        st[2] = t[i]
        st[3] = seq[i]
        acc[0] += 1.0
        acc[1] += t[i]
        for c in range(3):
            acc[2 + c] += y[i, c]
    return m


class StrapdownEstimator(Estimator):
    name = "strapdown"
    params: StrapdownParams

    def __init__(self, rig: RigInfo, params: StrapdownParams):
        self.params = params
        self._sat = params.saturation_fraction * rig.accel_full_scale_m_s2
        self._gap = params.max_gap_s if params.max_gap_s is not None else rig.default_gap_s()
        self._st = np.zeros(4)
        self._flag = np.zeros(1, np.uint32)
        self._acc = np.zeros(5)

    def update(self, batch: SampleBatch) -> Estimates:
        n = len(batch)
        if not n:
            return Estimates.empty()
        y = np.ascontiguousarray(batch.accel_m_s2, np.float64)
        t = np.ascontiguousarray(batch.t_s, np.float64)
        if self.params.rate_hz is None:
            sat = (np.abs(y) >= self._sat).any(axis=1)
            accel = np.where(sat[:, None], np.nan, y)
            return self._out(t.copy(), accel, np.where(sat, SATURATED_BIT, np.uint32(0)))
        out_t, out_y, out_f = np.empty(n), np.empty((n, 3)), np.zeros(n, np.uint32)
        m = _bins(t, y, np.ascontiguousarray(batch.seq, np.int64), self.params.rate_hz, self._sat, self._gap,
                  self._st, self._flag, self._acc, out_t, out_y, out_f)
        return self._out(out_t[:m], out_y[:m], out_f[:m])

    def finish(self) -> Estimates:
        if self.params.rate_hz is None or self._acc[0] == 0:
            return Estimates.empty()
        a = self._acc
        out = self._out(np.array([a[1] / a[0]]), (a[2:5] / a[0])[None, :], self._flag.copy())
        self._acc[:] = 0.0
        return out

    @staticmethod
    def _out(t, accel, reason) -> Estimates:
        accel = np.where(reason[:, None] != 0, np.nan, accel)
        m = len(t)
        return Estimates(t, accel, np.full((m, 3), np.nan), reason == 0, reason.astype(np.uint32))


def _span_s(params: StrapdownParams, timing: Timing) -> float:
    return timing.sample_period_s if params.rate_hz is None else 1.0 / params.rate_hz


def _response(params: StrapdownParams, f_hz: float, timing: Timing) -> complex:
    """The means over 1/rate_hz: sinc(f / rate_hz); single samples have no band limit."""
    return complex(1.0 if params.rate_hz is None else np.sinc(f_hz / params.rate_hz))


def _restarts(params: StrapdownParams, t_s: np.ndarray) -> np.ndarray:
    """Every sample (no averaging), else the first sample of each interval: an interval's mean,
    gap and saturation flags come from its own samples only."""
    out = np.ones(len(t_s), bool)
    if params.rate_hz is not None:
        k = np.floor(np.asarray(t_s, np.float64) * params.rate_hz)  # as _bins computes the interval
        out[1:] = k[1:] != k[:-1]
    out[:1] = False
    return out


SPEC = MethodSpec(
    name="strapdown", estimator=StrapdownEstimator, params=StrapdownParams,
    summary="the paper's baseline: accelerometers fixed along X, Y, Z read directly (feed the fixed "
            "accelerometers as the batch's accel columns)",
    style=ChartStyle("D", "tab:gray"), inputs=Inputs.FIXED,
    span_s=_span_s, response=_response, restarts=_restarts)
