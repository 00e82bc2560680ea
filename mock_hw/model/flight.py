"""`kind = "flight"`: a multicopter-like flight made from a spectrum (scene.FlightMotion).

A multicopter's specific force points along its thrust, body Z, whatever its attitude; the
body rate is what its controller and the air make it. So each of the six channels (specific
force fluctuation per body axis, body rate per axis) is drawn on its own: a random-phase
multisine whose component amplitudes follow the power spectrum 1 / (1 + (f / f_c)^2)^n
(specific force: n = 1, f_c = accel_corner_hz; rate: n = 2, f_c = rate_corner_hz) between
f_c / 30 and max_freq_hz (log-spaced, jittered frequencies), scaled to the channel's RMS; the
specific force also gets flat vibration between vibration_low_hz and max_freq_hz. Any f0(t) and
Omega(t) are a possible rigid-body motion, so the two need no coupling; alpha is the rate's exact
derivative.
"""
from __future__ import annotations

import numpy as np

from rigcore.constants import STANDARD_GRAVITY_M_S2

from .motion import Motion, MotionState
from .scene import FlightMotion
from .sinusoids import SinusoidSum


def _multisine(rng, n: int, f_lo: float, f_hi: float, rms: float, corner_hz: float | None, order: int = 1):
    """(amplitude, frequency, phase) of n sinusoids with total RMS `rms`: log-spaced, jittered
    frequencies in [f_lo, f_hi], power per component S(f) df with S = (1 + (f / corner_hz)^2)^-order
    (flat if corner_hz is None)."""
    edges = np.geomspace(f_lo, f_hi, n + 1)
    freq = np.exp(rng.uniform(np.log(edges[:-1]), np.log(edges[1:])))
    density = np.ones(n) if corner_hz is None else (1.0 + (freq / corner_hz) ** 2) ** -order
    power = density * np.diff(edges)
    amp = np.sqrt(2.0 * power / power.sum()) * rms if n else power
    return amp, freq, rng.uniform(0.0, 2.0 * np.pi, n)


class FlightMotionSource(Motion):
    def __init__(self, cfg: FlightMotion, seed: int):
        rng = np.random.default_rng([seed, 0xF17])
        accel = []
        for rms in cfg.accel_rms_m_s2:
            body = _multisine(rng, cfg.components, cfg.accel_corner_hz / 30.0, cfg.max_freq_hz, rms,
                              cfg.accel_corner_hz)
            vib = _multisine(rng, cfg.components, cfg.vibration_low_hz, cfg.max_freq_hz, cfg.vibration_rms_m_s2, None)
            accel.append(tuple(np.concatenate(x) for x in zip(body, vib)))
        rates = [_multisine(rng, cfg.components, cfg.rate_corner_hz / 30.0, cfg.max_freq_hz, rms,
                            cfg.rate_corner_hz, order=2) for rms in cfg.rate_rms_rad_s]
        self._accel = SinusoidSum(accel, orders=1)
        self._rate = SinusoidSum(rates, orders=2)
        self._mean = np.array([0.0, 0.0, STANDARD_GRAVITY_M_S2])[:, None]

    def _state(self, a, w):
        return MotionState(self._mean + a[:, 0], w[:, 0].copy(), w[:, 1].copy())

    def at(self, t_s):
        return self._state(self._accel.at(t_s), self._rate.at(t_s))

    def on_grid(self, first, n, rate_hz):
        return self._state(self._accel.on_grid(first, n, rate_hz), self._rate.on_grid(first, n, rate_hz))
