"""Parameters shared by the state-space methods (`smoother`, `kalman`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigcore.riginfo import GAP_HELP, RigInfo

from ..params import param


@dataclass(frozen=True)
class StateSpaceParams:
    rate_hz: float = param(100.0, "output rate (estimates per second, at the instants k / rate_hz)", gt=0, le=10000)
    block_s: float = param(
        0.008, "the filter steps once per block of this many seconds of samples (every sample counts; "
               "shorter blocks follow faster motion at more cost)", gt=0, le=0.1)
    noise_var_m2_s4: float | None = param(
        None, "accelerometer white-noise variance per sample (none: estimated from the data)", gt=0)
    jerk_density: float | None = param(
        None, "white-noise density of the specific force's jerk, m/s^3/sqrt(Hz): sets how fast the estimate "
              "follows motion (none: smoother: maximum likelihood on the record; kalman: 300)", gt=0)
    angular_jerk_density: float = param(
        5.0, "white-noise density of the body's angular jerk, rad/s^3/sqrt(Hz) (not tuned on the record: "
             "docs/estimators.md says why)", gt=0)
    bias_walk: float = param(1e-4, "random walk of each sensor's bias, m/s^2/sqrt(s)", ge=0)
    drift_walk: float = param(1e-5, "random walk of each sensor's bias drift rate, m/s^3/sqrt(s)", ge=0)
    rate_time_constant_s: float = param(
        100.0, "the body rate's mean reversion (bounds it where nothing observes it)", gt=0)
    rest: bool = param(True, "find at-rest stretches and take the body rate as 0 there (calibrates the biases)")
    rest_window_s: float = param(2.0, "shortest at-rest stretch", gt=0)
    rest_vibration_m_s2: float = param(
        0.02, "RMS vibration of the specific force that still counts as at rest", ge=0)
    max_accel_std_m_s2: float | None = param(
        None, "an acceleration whose posterior standard deviation exceeds this is not output, NOT_CONVERGED "
              "(none: five times the accelerometer's noise per sample, "
              "0.05 m/s^2 for an ADXL355 at 4 kHz; an axis that no turning disc sees is never output)", gt=0)
    max_rate_std_rad_s: float = param(
        0.02, "a body rate whose posterior standard deviation exceeds this is not output "
              "(UNCALIBRATED: no rest and no spin reversal has fixed the biases)", gt=0)
    consistency_factor: float = param(
        3.0, "estimates whose nearby normalised innovations exceed this many times their typical level "
              "over the surrounding seconds (and the chi-square bound) are INCONSISTENT", gt=1)
    consistency_window_s: float = param(0.05, "the span of blocks each consistency test sums", gt=0)
    min_rate_rad_s: float = param(
        10.0, "a disc slower than this is flagged DISC_STOPPED (its readings still count)", gt=0)
    rate_tolerance: float = param(
        0.02, "a disc whose rate changes by more than this fraction over a turn is flagged NOT_AT_SPEED "
              "(its readings still count)", gt=0)
    saturation_fraction: float = param(
        0.98, "a reading at or beyond this fraction of the full scale is left out (SATURATED)", gt=0, le=1)
    max_gap_s: float | None = param(None, GAP_HELP, gt=0)

    def saturation_level_m_s2(self, rig: RigInfo) -> float:
        return self.saturation_fraction * rig.accel_full_scale_m_s2

    def accel_std_limit_m_s2(self, noise_var_m2_s4) -> float:
        if self.max_accel_std_m_s2 is not None:
            return self.max_accel_std_m_s2
        return 5.0 * float(np.sqrt(np.mean(noise_var_m2_s4)))

    def gap_s(self, rig: RigInfo) -> float:
        if self.max_gap_s is not None:
            return self.max_gap_s
        return rig.default_gap_s()
