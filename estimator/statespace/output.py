"""From smoothed (or filtered) states at the block instants to `Estimates` at the output
instants: cubic Hermite interpolation of each (value, derivative) pair, the posterior standard
deviations, and the validity flags."""
from __future__ import annotations

import numpy as np

from ..estimates import Estimates
from ..flags import Invalid, bit
from .blockstats import holding_rate
from .layout import BD, FD, NX, OM, B, F
from .params import StateSpaceParams

_VALUE = np.r_[F:F + 3, OM:OM + 3, B:B + 3]
_DERIV = np.r_[FD:FD + 3, OM + 3:OM + 6, BD:BD + 3]


def hermite(t0: np.ndarray, t1: np.ndarray, x0: np.ndarray, x1: np.ndarray, var0: np.ndarray,
            var1: np.ndarray, t: np.ndarray, inv_tau_om: float):
    """(state (M, NX), standard deviation (M, NX)) at the instants t from the states x0 at t0 and
    x1 at t1 around each (with their covariance diagonals). Values follow a cubic Hermite curve
    through the two values and derivatives (dOmega/dt = alpha - Omega / tau); where t1 == t0 (past
    the last block) they are carried along the derivative."""
    d0, d1 = x0[:, _DERIV].copy(), x1[:, _DERIV].copy()
    d0[:, 3:6] -= inv_tau_om * x0[:, OM:OM + 3]
    d1[:, 3:6] -= inv_tau_om * x1[:, OM:OM + 3]
    out = np.empty((len(t), NX))
    inside = t1 > t0
    span = np.where(inside, t1 - t0, 1.0)
    s = np.where(inside, (t - t0) / span, 0.0)[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    sp = span[:, None]
    herm = h00 * x0[:, _VALUE] + h10 * sp * d0 + h01 * x1[:, _VALUE] + h11 * sp * d1
    carried = x0[:, _VALUE] + (t - t0)[:, None] * d0
    out[:, _VALUE] = np.where(inside[:, None], herm, carried)
    out[:, _DERIV] = np.where(inside[:, None], (1.0 - s) * x0[:, _DERIV] + s * x1[:, _DERIV], x0[:, _DERIV])
    sd0, sd1 = np.sqrt(np.maximum(var0, 0.0)), np.sqrt(np.maximum(var1, 0.0))
    return out, np.where(inside[:, None], (1.0 - s) * sd0 + s * sd1, sd0)


def interpolate(t_b: np.ndarray, x: np.ndarray, p: np.ndarray, t: np.ndarray, inv_tau_om: float):
    """(state, standard deviation, index k of the block at or before each t) at the instants t
    from the states and covariances at the block instants t_b (see `hermite`)."""
    k = np.clip(np.searchsorted(t_b, t, side="right") - 1, 0, len(t_b) - 1)
    k1 = np.minimum(k + 1, len(t_b) - 1)
    var = np.diagonal(p, axis1=1, axis2=2)
    xt, std = hermite(t_b[k], t_b[k1], x[k], x[k1], var[k], var[k1], t, inv_tau_om)
    return xt, std, k


def consistency_ratio(nis: np.ndarray, count: np.ndarray, t_b: np.ndarray, t: np.ndarray,
                      window_s: float, last: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(ratio, samples): the summed normalised innovations over the summed sample count of the
    blocks within window_s / 2 of each instant t (1 on average where the model fits); with `last`,
    only blocks up to index last[i] count for instant i (what a fixed-lag estimate has seen)."""
    v = np.nan_to_num(nis).sum(axis=1)
    n = np.where(np.isfinite(nis), count, 0).sum(axis=1).astype(float)
    cv, cn = np.concatenate([[0.0], np.cumsum(v)]), np.concatenate([[0.0], np.cumsum(n)])
    lo = np.searchsorted(t_b, t - 0.5 * window_s, side="left")
    hi = np.searchsorted(t_b, t + 0.5 * window_s, side="right")
    if last is not None:
        hi = np.minimum(hi, last + 1)
        lo = np.minimum(lo, hi)
    ns = cn[hi] - cn[lo]
    return np.where(ns > 0, (cv[hi] - cv[lo]) / np.maximum(ns, 1.0), np.nan), ns


def inconsistent(ratio: np.ndarray, samples: np.ndarray, baseline: np.ndarray, factor: float) -> np.ndarray:
    """Where the ratio exceeds factor x its typical level around that time (baseline) and the
    chi-square bound: a misfit that stands out from how well the model fits the motion nearby."""
    bound = np.maximum(factor * baseline, 1.0 + 5.0 * np.sqrt(2.0 / np.maximum(samples, 1.0)))
    return np.isfinite(ratio) & (ratio > bound)


def local_level(ratio: np.ndarray, half_width: int) -> np.ndarray:
    """The median of the ratio over +-half_width values (its typical level around each instant)."""
    from scipy.ndimage import median_filter  # imported here: slow to import, needed only here

    fill = np.nanmedian(ratio) if np.isfinite(ratio).any() else 1.0
    return median_filter(np.where(np.isfinite(ratio), ratio, fill), size=2 * half_width + 1, mode="nearest")


def dc_levels(xt: np.ndarray, rate_rad_s: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(M, 3) each disc's DC reading: bias - r (w + O_k)^2 - r (O_p^2 + O_q^2) / 2."""
    om = xt[:, OM:OM + 3]
    out = np.empty((len(xt), 3))
    for d in range(3):
        p, q = (d + 1) % 3, (d + 2) % 3
        out[:, d] = (xt[:, B + d] - radius[d] * (rate_rad_s[:, d] + om[:, d]) ** 2
                     - 0.5 * radius[d] * (om[:, p] ** 2 + om[:, q] ** 2))
    return out


def make_estimates(t: np.ndarray, xt: np.ndarray, std: np.ndarray, k: np.ndarray, t_b: np.ndarray,
                   gap_before: np.ndarray, saturated: np.ndarray, count: np.ndarray, rate_rad_s: np.ndarray,
                   rate_dot_rad_s2: np.ndarray, radius: np.ndarray,
                   bad_fit: np.ndarray, params: StateSpaceParams, gap_s: float, noise_var: np.ndarray,
                   k1: np.ndarray | None = None) -> Estimates:
    """Estimates with their flags: NaN acceleration on an axis that no turning disc with readings
    sees, or whose standard deviation is above the limit (NOT_CONVERGED), and on every axis in a gap
    (GAP: no samples within a block and max_gap_s; lost samples nearby only set the bit) or where
    the model does not fit
    (INCONSISTENT); NaN rate where the rate is not known to within its limit (UNCALIBRATED).
    DISC_STOPPED (a disc slower than min_rate_rad_s) and NOT_AT_SPEED (a disc's rate changing by
    more than rate_tolerance over a turn) only inform: the model holds at any disc rate and uses
    those readings too, and the posterior says what that leaves known."""
    m = len(t)
    reason = np.zeros(m, np.uint32)
    k1 = np.minimum(k + 1, len(t_b) - 1) if k1 is None else k1
    in_gap = np.where(k1 > k, gap_before[k1] & (t_b[k1] - t_b[k] > params.block_s + gap_s),
                      t - t_b[k] > params.block_s + gap_s)  # or no block after t within reach
    reason[in_gap | gap_before[k] | gap_before[k1]] |= bit(Invalid.GAP)  # lost samples nearby
    reason[(saturated[k] > 0).any(axis=1) | (saturated[k1] > 0).any(axis=1)] |= bit(Invalid.SATURATED)
    w = np.abs(rate_rad_s[k])
    # axis a is seen by the discs about the two other axes; a stopped disc (a still accelerometer
    # whose bias nothing separates from the force) or one without readings there does not count
    turning = (w >= params.min_rate_rad_s) & (count[k] > 0) & (count[k1] > 0)
    unseen = ~(np.roll(turning, -1, axis=1) | np.roll(turning, -2, axis=1))
    # ... and a posterior far wider than the noise, or a state numerically lost, is unknown too
    axis_unknown = (unseen | ~(std[:, F:F + 3] <= params.accel_std_limit_m_s2(noise_var))
                    | ~np.isfinite(xt[:, F:F + 3]))
    reason[axis_unknown.any(axis=1)] |= bit(Invalid.NOT_CONVERGED)
    reason[bad_fit] |= bit(Invalid.INCONSISTENT)
    stopped = (w < params.min_rate_rad_s).any(axis=1)
    reason[stopped] |= bit(Invalid.DISC_STOPPED)
    # changing by more than rate_tolerance over a turn (spin-up, reversal)
    changing = ~holding_rate(rate_rad_s[k], rate_dot_rad_s2[k], params.rate_tolerance)
    reason[changing.any(axis=1) & ~stopped] |= bit(Invalid.NOT_AT_SPEED)
    accel = xt[:, F:F + 3].copy()
    accel[axis_unknown] = np.nan
    accel_bad = in_gap | bad_fit | axis_unknown.all(axis=1)
    accel[accel_bad] = np.nan
    omega = xt[:, OM:OM + 3].copy()
    rate_unknown = ~(std[:, OM:OM + 3] <= params.max_rate_std_rad_s) | ~np.isfinite(omega)
    reason[rate_unknown.any(axis=1) & ~accel_bad] |= bit(Invalid.UNCALIBRATED)
    omega[rate_unknown | accel_bad[:, None]] = np.nan
    dc = dc_levels(xt, rate_rad_s[k], radius)
    dc[accel_bad] = np.nan
    dc[(count[k] == 0) | (count[k1] == 0)] = np.nan  # a disc without readings there has no DC level
    return Estimates(t.copy(), accel, omega, np.isfinite(accel).all(axis=1), reason, dc)
