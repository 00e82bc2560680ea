"""`kalman`: a state-space filter over every sample.

State: body specific force A_x, A_y, A_z (random walks, `accel_process_noise`) and each disc's
DC level D_X, D_Y, D_Z (random walks, `bias_process_noise`); the process noises set the bandwidth.
Measurement of disc d at each sample: y_d + r w_d^2 = A_p cos theta + A_q sin theta + D_d + noise
(with `harmonics_2w` also + C_d cos 2 theta + S_d sin 2 theta, the cross-axis rate terms, as six more
random-walk states, `harmonic_process_noise`), at the measured encoder angle, with the measured disc rate w_d removing the large centripetal
term (so D_d = bias - 2 r w O_k - ... changes only with the body rate). Every reading is one scalar
update in Joseph form, (I - K h) P (I - K h)^T + R K K^T, and P is symmetrised after each row, so
it stays symmetric positive definite over arbitrarily long runs. A disc whose rate is not steady
(spin-up, reversal) or whose reading saturates is skipped; when it is used again its DC variance
is reset (the DC level jumps at a reversal).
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
from .features import FeatureStream, end_rows
from .flags import Invalid, bit
from .grid import OutputGrid
from .params import param
from .rate import RateFromDC
from .spec import ChartStyle, MethodSpec
from .trig import sincos

_GAP = np.uint32(Invalid.GAP)
_SAT = np.uint32(Invalid.SATURATED)
_SPEED = np.uint32(Invalid.NOT_AT_SPEED)
_REV = np.uint32(Invalid.REVERSING)
_STOP = np.uint32(Invalid.DISC_STOPPED)
NX = 6
"""States without the 2 theta terms: A_x, A_y, A_z, D_X, D_Y, D_Z."""
NX_2W = 12
"""With them: then C_X, S_X, C_Y, S_Y, C_Z, S_Z (each disc's cos 2 theta and sin 2 theta terms)."""


@dataclass(frozen=True)
class KalmanParams(ValidityParams, RateParams):
    rate_hz: float = param(100.0, "output rate (estimates per second)", gt=0)
    accel_process_noise: float = param(
        0.3, "random-walk intensity of the body acceleration, m/s^2/sqrt(s) (sets the bandwidth)", gt=0)
    bias_process_noise: float = param(
        0.01, "random-walk intensity of each disc's DC level, m/s^2/sqrt(s)", gt=0)
    noise_var_m2_s4: float = param(0.01, "accelerometer white-noise variance per sample, (m/s^2)^2", gt=0)
    max_accel_std_m_s2: float = param(
        0.1, "an acceleration whose posterior standard deviation exceeds this is not output", gt=0)
    max_dc_std_m_s2: float = param(
        0.01, "a DC level whose posterior standard deviation exceeds this gives no rate", gt=0)
    steady_turns: float = param(
        1.0, "time constant, in turns, of the reference a disc's rate is compared with for steadiness", gt=0)
    initial_var_m2_s4: float = param(100.0, "initial variance of every state, (m/s^2)^2", gt=0)
    harmonics_2w: bool = param(
        False, "also estimate each disc's cos 2 theta and sin 2 theta terms (cross-axis body rates: "
               "r (O_p^2 - O_q^2) / 2 and r O_p O_q) as states; without them a body rate of a few rad/s "
               "about two axes leaks into the acceleration (half the speed; the rate from spin reversal "
               "gets noisier)")
    harmonic_process_noise: float = param(
        0.01, "random-walk intensity of each 2 theta term, m/s^2/sqrt(s)", gt=0)


@numba.njit(cache=True)
def _record(o, x, p, w, flags, used, gate, out_x, out_var, out_w, out_flags, out_used, out_gate):
    for a in range(out_x.shape[1]):
        out_x[o, a] = x[a]
        out_var[o, a] = p[a, a]
    for d in range(3):
        out_w[o, d] = w[d]
        out_used[o, d] = used[d]
        out_gate[o, d] = gate[d] == 1
        used[d] = False
    out_flags[o] = flags[0]
    flags[0] = 0


@numba.njit(cache=True)
def filter_rows(t, accel, angle, rate, gapc, sat_level, radius, qa, qb, qh, noise_var, min_rate, tol,
                steady_turns, reset_var, x, p, sf, w_ref, gate, last_sign, last_w, flags, used, gap_prev,
                out_rows, out_x, out_var, out_w, out_flags, out_used, out_gate):
    """Filter new rows; record the state after row out_rows[k] (-1: before the first new row).

    Carried state: x (nx,), p (nx, nx) with nx = NX, or NX_2W with the 2 theta terms (states 6 + 2d,
    7 + 2d of disc d), sf = [started, t_prev], w_ref, gate, last_sign, last_w (3,), flags (1,) and
    used (3,) accumulated since the last record, gap_prev (1,).
    """
    nx = x.shape[0]
    h2 = nx == NX_2W
    u = np.zeros(nx)
    k = np.zeros(nx)
    mh = np.zeros(nx)
    m = np.zeros((nx, nx))
    o = 0
    n_out = out_rows.shape[0]
    while o < n_out and out_rows[o] < 0:
        _record(o, x, p, last_w, flags, used, gate, out_x, out_var, out_w, out_flags, out_used, out_gate)
        o += 1
    for i in range(t.shape[0]):
        dt = t[i] - sf[1] if sf[0] else 0.0
        if dt > 0.0:
            for a in range(3):
                p[a, a] += qa * qa * dt
                p[3 + a, 3 + a] += qb * qb * dt
            for a in range(NX, nx):
                p[a, a] += qh * qh * dt
        if gapc[i] != gap_prev[0]:
            flags[0] |= _GAP
            gap_prev[0] = gapc[i]
        for d in range(3):
            w = rate[i, d]
            last_w[d] = w
            if not sf[0]:
                w_ref[d] = w
            elif dt > 0.0:
                alpha = min(1.0, dt * abs(w) / (2.0 * math.pi * steady_turns))
                w_ref[d] += alpha * (w - w_ref[d])
            sgn = 1 if w > 0 else -1
            if not (abs(w) >= min_rate):
                flags[0] |= _STOP
                gate[d] = 0
                continue
            if abs(w - w_ref[d]) > tol * abs(w):
                flags[0] |= _REV if (last_sign[d] != 0 and sgn != last_sign[d]) else _SPEED
                gate[d] = 0
                continue
            if abs(accel[i, d]) >= sat_level:
                flags[0] |= _SAT
                continue
            if gate[d] == 0 and last_sign[d] != 0:
                for a in range(nx):
                    p[3 + d, a] = 0.0
                    p[a, 3 + d] = 0.0
                p[3 + d, 3 + d] = reset_var
            gate[d] = 1
            last_sign[d] = sgn
            used[d] = True
            s1, c1 = sincos(angle[i, d])
            ip, iq, idc = (d + 1) % 3, (d + 2) % 3, 3 + d
            ic2, is2 = NX + 2 * d, NX + 2 * d + 1  # used only with the 2 theta terms
            c2 = (c1 - s1) * (c1 + s1) if h2 else 0.0
            s2 = 2.0 * c1 * s1 if h2 else 0.0
            z = accel[i, d] + radius[d] * w * w
            for a in range(nx):
                u[a] = p[a, ip] * c1 + p[a, iq] * s1 + p[a, idc]
                if h2:
                    u[a] += p[a, ic2] * c2 + p[a, is2] * s2
            s = u[ip] * c1 + u[iq] * s1 + u[idc] + noise_var
            innov = z - (x[ip] * c1 + x[iq] * s1 + x[idc])
            if h2:
                s += u[ic2] * c2 + u[is2] * s2
                innov -= x[ic2] * c2 + x[is2] * s2
            for a in range(nx):
                k[a] = u[a] / s
                x[a] += k[a] * innov
            # Joseph form: m = (I - k h^T) p; p = m (I - k h^T)^T + R k k^T
            for a in range(nx):
                for b in range(nx):
                    m[a, b] = p[a, b] - k[a] * u[b]
            for a in range(nx):
                mh[a] = m[a, ip] * c1 + m[a, iq] * s1 + m[a, idc]
                if h2:
                    mh[a] += m[a, ic2] * c2 + m[a, is2] * s2
            for a in range(nx):
                for b in range(nx):
                    p[a, b] = m[a, b] - mh[a] * k[b] + noise_var * k[a] * k[b]
        for a in range(nx):
            for b in range(a):
                v = 0.5 * (p[a, b] + p[b, a])
                p[a, b] = v
                p[b, a] = v
        sf[0] = 1.0
        sf[1] = t[i]
        while o < n_out and out_rows[o] == i:
            _record(o, x, p, last_w, flags, used, gate, out_x, out_var, out_w, out_flags, out_used, out_gate)
            o += 1


class KalmanEstimator(Estimator):
    name = "kalman"

    def __init__(self, rig: RigInfo, params: KalmanParams):
        self.params = params
        self.rig = rig
        self.radius = np.asarray(rig.radius_m, np.float64)
        self._gap_s = params.gap_s(rig)
        self._features = FeatureStream(params.saturation_level_m_s2(rig), self._gap_s)
        self._grid = OutputGrid(params.rate_hz)
        self._rate = RateFromDC(params, rig.radius_m, params.rate_hz)
        nx = NX_2W if params.harmonics_2w else NX
        self.x = np.zeros(nx)
        self.p = np.eye(nx) * params.initial_var_m2_s4
        self._sf = np.zeros(2)
        self._w_ref = np.zeros(3)
        self._gate = np.zeros(3, np.int64)
        self._last_sign = np.zeros(3, np.int64)
        self._last_w = np.full(3, np.nan)
        self._flags = np.zeros(1, np.uint32)
        self._used = np.zeros(3, np.bool_)
        self._gap_prev = np.zeros(1, np.int64)
        self._t_prev = math.nan

    @property
    def covariance(self) -> np.ndarray:
        """The current state covariance (6 x 6: A_x, A_y, A_z, D_X, D_Y, D_Z; 12 x 12 with the 2 theta
        terms C_X, S_X, C_Y, S_Y, C_Z, S_Z after them)."""
        return self.p.copy()

    def update(self, batch: SampleBatch) -> Estimates:
        n = len(batch)
        if not n:
            return Estimates.empty()
        pr = self.params
        _, _, gapc, _ = self._features.compute(batch)
        t = np.ascontiguousarray(batch.t_s, np.float64)
        t_out = self._grid.take(float(t[0]) if math.isnan(self._t_prev) else None, float(t[-1]))
        e = end_rows(t, t_out)
        m = len(t_out)
        nx = len(self.x)
        out_x, out_var = np.empty((m, nx)), np.empty((m, nx))
        out_w, out_flags, out_used = np.empty((m, 3)), np.zeros(m, np.uint32), np.zeros((m, 3), np.bool_)
        out_gate = np.zeros((m, 3), np.bool_)
        t_end = np.where(e >= 0, t[np.maximum(e, 0)], self._t_prev)
        filter_rows(t, np.ascontiguousarray(batch.accel_m_s2, np.float64),
                    np.ascontiguousarray(batch.angle_rad, np.float64),
                    np.ascontiguousarray(batch.disc_rate_rad_s, np.float64), gapc,
                    pr.saturation_level_m_s2(self.rig), self.radius, pr.accel_process_noise,
                    pr.bias_process_noise, pr.harmonic_process_noise, pr.noise_var_m2_s4, pr.min_rate_rad_s, pr.rate_tolerance,
                    pr.steady_turns, pr.initial_var_m2_s4, self.x, self.p, self._sf, self._w_ref, self._gate,
                    self._last_sign, self._last_w, self._flags, self._used, self._gap_prev,
                    e.astype(np.int64), out_x, out_var, out_w, out_flags, out_used, out_gate)
        self._t_prev = float(t[-1])
        return self._estimates(t_out, t_end, out_x, out_var, out_w, out_flags, out_used, out_gate)

    def finish(self) -> Estimates:
        return Estimates.empty()

    def _estimates(self, t_out, t_end, x, var, w, flags, used, gate) -> Estimates:
        pr = self.params
        reason = flags.copy()
        in_gap = t_out - t_end > self._gap_s
        reason[in_gap] |= bit(Invalid.GAP)
        accel = x[:, :3].copy()
        axis_seen = used[:, [2, 0, 1]] | used[:, [1, 2, 0]]
        conv = var[:, :3] <= pr.max_accel_std_m_s2 ** 2
        reason[~conv.all(axis=1)] |= bit(Invalid.NOT_CONVERGED)
        # an axis unseen with no flag from the interval's samples: the interval had no sample (output
        # faster than the sampling, e.g. quarter-turn triggered samples)
        reason[~axis_seen.all(axis=1) & (flags == 0)] |= bit(Invalid.TOO_FEW_SAMPLES)
        accel[~(conv & axis_seen) | in_gap[:, None]] = np.nan
        dc = x[:, 3:6] - self.radius * w * w
        dc_ok = gate & used & (var[:, 3:6] <= pr.max_dc_std_m_s2 ** 2) & ~in_gap[:, None]
        dc[~dc_ok] = np.nan
        omega, rate_reason = self._rate.process(t_end, dc, w, dc_ok, var[:, 3:6])
        return Estimates(t_end, accel, omega, np.isfinite(accel).all(axis=1), reason | rate_reason, dc)


SPEC = MethodSpec(
    name="kalman", estimator=KalmanEstimator, params=KalmanParams,
    summary="state-space filter over every sample: body acceleration and each disc's DC level as "
            "random walks, Joseph-form updates",
    style=ChartStyle("^", "tab:green"))
