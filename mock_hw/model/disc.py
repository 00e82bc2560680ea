"""Spin of one disc relative to the body: commanded target rates, first-order spin-up, periodic
spin reversal and speed ripple, with the angle integrated in closed form piecewise (exact at any
time, no accumulated step error).

Nominal rate in a segment starting at t_k with rate w_k and target W, time constant tau:
    w(t) = W + (w_k - W) exp(-(t - t_k)/tau)          (tau = 0: w = W at once)
    theta(t) = theta_k + W s + (w_k - W) s exprel(-s/tau),  s = t - t_k
(exprel(x) = expm1(x) / x: the same as -(w_k - W) tau expm1(-s/tau), without overflowing for a
huge tau).
Ripple multiplies the rate by (1 + eps sin(phase)), phase = theta_nominal + phi (once per
revolution) or 2 pi f t + phi (fixed frequency); its angle is integrated in closed form too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import DiscConfig


def _exprel(x):
    """expm1(x) / x (1 at x = 0), elementwise."""
    x = np.asarray(x, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0.0, 1.0, np.expm1(x) / np.where(x == 0.0, 1.0, x))


@dataclass(frozen=True)
class DiscState:
    """Angle (rad, unwrapped, of the sensitive axis), rate (rad/s) and its derivative (rad/s^2)."""

    theta: np.ndarray
    rate: np.ndarray
    rate_dot: np.ndarray


class DiscModel:
    """One disc's spin as a list of closed-form segments, extended lazily at reversal instants."""

    def __init__(self, cfg: DiscConfig, target_rate_rad_s: float, *, reversal_period_s: float = 0.0,
                 start_from_rest: bool = False):
        self.cfg = cfg
        self._period = reversal_period_s
        self._command = float(target_rate_rad_s)
        self._eps = cfg.ripple_fraction
        self._wr = 2.0 * math.pi * cfg.ripple_freq_hz
        # segment table: start time, nominal angle, nominal rate, target, tau, ripple integral
        self._seg: list[tuple[float, float, float, float, float, float]] = []
        w0 = 0.0 if start_from_rest else self._command
        self._seg.append((0.0, cfg.initial_angle_rad, w0, self._command, cfg.spin_up_tau_s, 0.0))
        self._arrays = None
        self._extended_to = 0.0

    # --- commands -------------------------------------------------------------------------
    def command(self, t_s: float, target_rate_rad_s: float) -> None:
        """New target rate from t_s on (spin-up with the disc's tau); reversal keeps its phase."""
        self.extend_to(t_s)
        th, w, r = self._nominal_at_scalar(t_s)
        self._seg = [seg for seg in self._seg if seg[0] < t_s]
        self._command = float(target_rate_rad_s)
        self._seg.append((t_s, th, w, self._command * self._reversal_sign(t_s), self.cfg.spin_up_tau_s, r))
        self._arrays = None
        self._extended_to = t_s

    def _reversal_sign(self, t_s: float) -> float:
        if self._period <= 0.0:
            return 1.0
        return -1.0 if math.floor(t_s / self._period) % 2 else 1.0

    def _append(self, t_s: float, target: float) -> None:
        th, w, r = self._nominal_at_scalar(t_s)
        self._seg.append((t_s, th, w, target, self.cfg.spin_up_tau_s, r))
        self._arrays = None

    def extend_to(self, t_s: float) -> None:
        """Make sure the reversal segments up to t_s exist."""
        if self._period <= 0.0 or t_s <= self._extended_to:
            return
        k = math.floor(self._extended_to / self._period) + 1
        while k * self._period <= t_s:
            t_k = k * self._period
            if t_k > self._seg[-1][0]:
                self._append(t_k, self._command * self._reversal_sign(t_k))
            k += 1
        self._extended_to = t_s

    # --- evaluation -----------------------------------------------------------------------
    def _table(self):
        if self._arrays is None:
            self._arrays = np.array(self._seg, dtype=float).T.copy()
        return self._arrays

    def _nominal_at_scalar(self, t_s: float):
        th, w, _, r = self._nominal(np.array([t_s]))
        return float(th[0]), float(w[0]), 0.0 if r is None else float(r[0])

    def _segment_params(self, t):
        """Per-time segment parameters: Python floats if one segment covers all of t, else arrays."""
        table = self._table()
        ts = table[0]
        if ts.size > 1 and t.size:
            k_lo, k_hi = np.searchsorted(ts, [t.min(), t.max()], side="right") - 1
            if k_lo != k_hi:
                k = np.maximum(np.searchsorted(ts, t, side="right") - 1, 0)
                return tuple(col[k] for col in table)
            k = max(int(k_lo), 0)
        else:
            k = 0
        return tuple(float(col[k]) for col in table)

    def _nominal(self, t):
        """Nominal angle, rate, rate derivative and the fixed-frequency ripple integral at t."""
        ts, th0, w0, W, tau, r0 = self._segment_params(t)
        s = t - ts
        if isinstance(ts, float):
            d, tau_safe = (w0 - W, tau) if tau > 0 else (0.0, 1.0)
            spinning_up = d != 0.0
        else:
            d = np.where(tau > 0, w0 - W, 0.0)
            tau_safe = np.where(tau > 0, tau, 1.0)
            spinning_up = bool(np.any(d != 0))
        if spinning_up:
            e = np.exp(-s / tau_safe)
            rate = W + d * e
            theta = th0 + W * s + d * s * _exprel(-s / tau_safe)
            rate_dot = -d / tau_safe * e
        else:
            rate = np.full(s.shape, W) if isinstance(W, float) else W.copy()
            theta = th0 + W * s
            rate_dot = np.zeros(s.shape)
        ripple = None
        if self._eps and self._wr > 0:
            wr, beta = self._wr, self._wr * ts + self.cfg.ripple_phase_rad
            a = -1.0 / tau_safe
            integ_w = W / wr * (np.cos(beta) - np.cos(wr * s + beta))
            ea = np.exp(a * s)
            integ_d = d * ((ea * (a * np.sin(wr * s + beta) - wr * np.cos(wr * s + beta))
                            - (a * np.sin(beta) - wr * np.cos(beta))) / (a * a + wr * wr))
            ripple = r0 + integ_w + integ_d
        return theta, rate, rate_dot, ripple

    def at(self, t_s) -> DiscState:
        """True angle (unwrapped), rate and rate derivative relative to the body at times t_s."""
        t = np.asarray(t_s, dtype=float)
        if t.size:
            self.extend_to(float(t.max()))
        theta, rate, rate_dot, ripple = self._nominal(t)
        eps = self._eps
        if eps == 0.0:
            return DiscState(theta, rate, rate_dot)
        phi = self.cfg.ripple_phase_rad
        if self._wr == 0.0:  # once per revolution: phase is the nominal angle
            ph = theta + phi
            s, c = np.sin(ph), np.cos(ph)
            return DiscState(theta + eps * (math.cos(self.cfg.initial_angle_rad + phi) - c),
                             rate * (1.0 + eps * s), rate_dot * (1.0 + eps * s) + eps * rate * rate * c)
        ph = self._wr * t + phi
        s, c = np.sin(ph), np.cos(ph)
        return DiscState(theta + eps * ripple, rate * (1.0 + eps * s),
                         rate_dot * (1.0 + eps * s) + eps * rate * self._wr * c)

    def breakpoints(self, t0: float, t1: float) -> np.ndarray:
        """Instants in (t0, t1) where the angle may turn: segment starts and zero-rate times."""
        self.extend_to(t1)
        ts, _, w0, W, tau, _ = self._table()
        out = list(ts)
        for tk, wk, Wk, tk_tau in zip(ts, w0, W, tau):
            d = wk - Wk
            if tk_tau > 0 and d != 0 and 0 < -Wk / d < 1:
                out.append(tk - tk_tau * math.log(-Wk / d))
        out = np.array(sorted(out))
        return out[(out > t0) & (out < t1)]
