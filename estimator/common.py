"""Parameter groups shared by several methods: validity limits and rate from the DC level."""
from __future__ import annotations

from dataclasses import dataclass

from rigcore.riginfo import GAP_HELP, RigInfo

from .params import param


@dataclass(frozen=True)
class ValidityParams:
    """When a disc's contribution counts as usable."""

    min_rate_rad_s: float = param(10.0, "slowest absolute disc rate (rad/s) at which a disc is used", gt=0)
    rate_tolerance: float = param(
        0.02, "largest relative change of a disc's rate across a window for it to count as at speed", gt=0)
    saturation_fraction: float = param(
        0.98, "a reading at or beyond this fraction of the full scale counts as saturated", gt=0, le=1)
    max_gap_s: float | None = param(None, GAP_HELP, gt=0)

    def saturation_level_m_s2(self, rig: RigInfo) -> float:
        return self.saturation_fraction * rig.accel_full_scale_m_s2

    def gap_s(self, rig: RigInfo) -> float:
        if self.max_gap_s is not None:
            return self.max_gap_s
        return rig.default_gap_s()


@dataclass(frozen=True)
class RateParams:
    """Body rate from each disc's DC level (see docs/estimators.md, "Rate without gyros")."""

    calibration_s: float = param(
        0.0, "at-rest bias calibration: the first this many seconds the body is assumed at rest "
             "(0: none)", ge=0)
    reversal: bool = param(True, "recalibrate each disc's bias at every spin reversal it makes")
    reversal_average_s: float = param(
        0.5, "DC levels are averaged over this long on each side of a reversal", gt=0)
    reversal_steady_m_s2: float = param(
        0.003, "a reversal is not used if either side's DC level strays from a straight line by more "
               "than this RMS (beyond 3 times its noise)", ge=0)
    reversal_reject_m_s2: float = param(
        0.05, "a reversal whose bias differs from the current bias model by more than this is kept pending "
              "(a rate step hidden in the reversal): dropped when the next agrees with the model, taken when "
              "the next ones show the bias moved (a step, or a drift the model had not seen)", gt=0)
    reversal_max_gap_s: float = param(
        2.0, "longest time between the last DC before and the first after a reversal", gt=0)
    bias_fit_points: int = param(
        4, "the bias used between calibrations is a line through this many latest calibrations "
           "(1: the latest value held)", ge=1, le=64)
