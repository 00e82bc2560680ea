"""Accuracy and latency of a configuration: RMS error against the truth, its ratio to the
Cramer-Rao bound, and group delay and settling time from the step response.

Cramer-Rao bound. Disc d reads A_p cos theta + A_q sin theta + DC + noise (variance s_d^2).
Over whole turns the least-squares fit of [cos, sin, 1] to N samples gives each coefficient the
variance 2 s_d^2 / N, which is the bound for unbiased estimates from those N samples; the two
discs that see a body axis fused by inverse variance give 2 / (N (1/s_a^2 + 1/s_b^2)), i.e.
s^2 / N for equal sensors. N is the number of samples per disc the rig delivers within the
configuration's span, the window the method declares (`MethodSpec.span_s`: a whole turn for
quarter-turn, K turns for demod, 1/rate_hz or one sample for strapdown, whose fixed sensors give
s^2 / N directly), or for a method without a finite window (kalman) twice its measured group
delay (a boxcar of N samples has a group delay of N/2 samples).
The ratio reported is mean-square error / bound (1 = efficient for the data spanned).
"""
from __future__ import annotations

import math

import numpy as np

from estimator import Timing
from estimator.fusion import COS_DISC, SIN_DISC

from .configs import Config
from .scenes import STEP_AT_S, STEP_M_S2, SimRun, noise_var_m2_s4, samples_per_s, turn_s

SETTLE_BAND = 0.02
"""Settled: within this fraction of the step of the final value, for good."""
WARMUP_S = 1.0
"""Estimates referring to the first second are not scored (every method starts from nothing)."""


def scored(est, run: SimRun, warmup_s: float = WARMUP_S) -> tuple[np.ndarray, float]:
    """(errors (M, 3) against the truth of the valid estimates referring to [warmup_s, end),
    fraction of the estimates in that span that are valid)."""
    e = est
    span = (e.t_s >= warmup_s) & (e.t_s < run.duration_s)
    ok = span & e.valid & np.isfinite(e.accel_m_s2).all(axis=1)
    err = e.accel_m_s2[ok] - run.truth_accel_m_s2(e.t_s[ok])
    return err, float(ok.sum() / span.sum()) if span.any() else 0.0


def rms(err: np.ndarray, axis=None):
    if err.size == 0:
        return math.nan if axis is None else np.full(err.shape[1], math.nan)
    return np.sqrt(np.mean(err * err, axis=axis))


def timing(run: SimRun) -> Timing:
    return Timing(turn_s(run), 1.0 / samples_per_s(run))


def span_s(cfg: Config, run: SimRun, group_delay_s: float) -> float:
    """The time span of data behind one estimate (see the module docstring)."""
    span = cfg.spec.span_s(cfg.typed_params(), timing(run))
    return 2.0 * group_delay_s if span is None else span


def crb_m2_s4(cfg: Config, run: SimRun, group_delay_s: float) -> float:
    """Mean over the body axes of the per-axis Cramer-Rao bound (variance, (m/s^2)^2)."""
    n = max(1.0, span_s(cfg, run, group_delay_s) * samples_per_s(run))
    var = noise_var_m2_s4(run.scene)
    if not np.all(var > 0):
        return math.nan
    if cfg.uses_fixed:
        return float(np.mean(var / n))
    per_axis = [2.0 / (n * (1.0 / var[COS_DISC[a]] + 1.0 / var[SIN_DISC[a]])) for a in range(3)]
    return float(np.mean(per_axis))


def step_response(background, stepped) -> tuple[np.ndarray, np.ndarray]:
    """(availability times, normalised response (M, 3)) of a method on a step test, in time order:
    (its estimate on the stepped run - its estimate at the same instant on the background) / step,
    per body axis, so 0 before the step and 1 after; where both estimates are valid."""
    a, b = background.estimates, stepped.estimates
    if np.array_equal(a.t_s, b.t_s):
        ia = ib = np.arange(len(a.t_s))
    else:  # instants that depend on the readings: the ones both runs have
        _, ia, ib = np.intersect1d(a.t_s, b.t_s, return_indices=True)
    ok = (a.valid[ia] & b.valid[ib] & np.isfinite(a.accel_m_s2[ia]).all(axis=1)
          & np.isfinite(b.accel_m_s2[ib]).all(axis=1) & np.isfinite(stepped.available_s[ib]))
    ia, ib = ia[ok], ib[ok]
    t_av = stepped.available_s[ib]
    order = np.argsort(t_av, kind="stable")
    return t_av[order], ((b.accel_m_s2[ib] - a.accel_m_s2[ia]) / STEP_M_S2)[order]


def group_delay_s(t_av: np.ndarray, resp: np.ndarray, t_end_s: float, final_s: float = 1.0,
                  step_at_s: float = STEP_AT_S) -> float:
    """Centroid of the impulse response: the integral of (g - step response) / g after the step,
    g the final value (mean over the last final_s, at most the second half of the record after the
    step), with the output held between estimates (what a
    consumer of the stream sees). Mean over the axes; NaN without estimates on both sides of the
    step and in the final span."""
    after = t_av >= step_at_s
    if not np.any(after) or not np.any(t_av < step_at_s):
        return math.nan
    final_s = min(final_s, 0.5 * (t_end_s - step_at_s))  # never reach back into the transient
    settled = t_av >= t_end_s - final_s
    if not np.any(settled):
        return math.nan
    final = np.mean(resp[settled], axis=0)
    knots = np.concatenate([[step_at_s], t_av[after], [t_end_s]])
    held = np.vstack([resp[~after][-1:], resp[after]])  # until the first estimate after the step
    widths = np.diff(knots)[:, None]
    return float(np.mean(np.sum((final - held) * widths, axis=0) / final))


def settling_s(t_av: np.ndarray, resp: np.ndarray, band: float = SETTLE_BAND, step_at_s: float = STEP_AT_S) -> float:
    """Time from the step until every axis stays within `band` of 1 (NaN if it never does)."""
    outside = np.any(np.abs(resp - 1.0) > band, axis=1)
    late = t_av >= step_at_s
    if not np.any(late) or outside[-1]:
        return math.nan
    last_out = np.nonzero(outside & late)[0]
    if len(last_out) == 0:
        first = np.nonzero(late)[0][0]
        return float(t_av[first] - step_at_s)
    nxt = last_out[-1] + 1
    return float(t_av[nxt] - step_at_s)
