"""The calibration of one rig: per-disc true radius, scale error, bias and encoder phase offset,
each with its 1-sigma uncertainty, and a summary of the fit that produced it.

Conventions (docs/calibration.md):
- a reading is `y = (1 + scale_error) f + bias_m_s2 + noise`, f the specific force along the
  sensitive axis (centripetal `-radius_m w^2` included);
- `phase_offset_rad` is added to the reported encoder angle to give the angle of the sensitive
  axis (the true minus the nominal encoder offset of the rig's scene model).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from rigcore.config import setting
from rigcore.constants import AXES

FORMAT_VERSION = 1
DISC_KEYS = ("radius_m", "radius_sigma_m", "scale_error", "scale_error_sigma", "bias_m_s2", "bias_sigma_m_s2",
             "phase_offset_rad", "phase_offset_sigma_rad", "residual_rms_m_s2")
"""Every per-disc value of a calibration, in file order."""


@dataclass(frozen=True)
class DiscCalibration:
    """Fitted values of one disc and their 1-sigma uncertainties."""

    radius_m: float = setting(gt=0)
    radius_sigma_m: float = setting(ge=0)
    scale_error: float = setting(ge=-0.5, lt=0.5)
    """True scale factor is 1 + this."""
    scale_error_sigma: float = setting(ge=0)
    bias_m_s2: float = setting()
    bias_sigma_m_s2: float = setting(ge=0)
    phase_offset_rad: float = setting(ge=-math.pi, le=math.pi)
    """Added to the reported encoder angle: the angle of the sensitive axis."""
    phase_offset_sigma_rad: float = setting(ge=0)
    residual_rms_m_s2: float = setting(ge=0)
    """RMS of the sample residuals of the fit (noise plus anything the model misses)."""

    @property
    def gain(self) -> float:
        return 1.0 + self.scale_error


def _nan_or_finite(v: float) -> float:
    """A statistic that is NaN where it could not be computed, else finite (never infinite)."""
    if math.isinf(v):
        raise ValueError(f"expected a finite number or nan, got {v}")
    return v


@dataclass(frozen=True)
class FitSummary:
    """How the calibration was obtained, for the record (file and log)."""

    gravity_m_s2: float
    poses: int = setting(ge=0)
    attitude_known: bool = setting()
    disc_rates_rad_s: tuple[float, ...] = setting()
    """Distinct signed dwell rates found in the data (rounded), all poses."""
    dwells: int = setting(ge=0)
    samples: int = setting(ge=0)
    reduced_chi2: float = setting(finite=False, check=_nan_or_finite)
    """Largest per-disc reduced chi-square of the window consistency test (1 for a stationary rig;
    NaN where no window could be tested)."""
    body_rate_rad_s: tuple[float, float, float] = setting()
    """Body rate about each disc axis seen by the DC level's odd-in-w term (0 at rest)."""
    attitudes_deg: tuple[tuple[float, float], ...] = setting()
    """Roll, pitch (degrees) of each pose: given, or fitted."""
    attitudes_sigma_deg: tuple[tuple[float, float], ...] = setting()
    """Their 1-sigma (0 for a given attitude)."""
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Calibration:
    """A complete, valid calibration of one rig (serial number), as written to a calibration file."""

    serial_number: str
    created_utc: str
    discs: tuple[DiscCalibration, DiscCalibration, DiscCalibration]
    fit: FitSummary
    nominal_radius_m: tuple[float, float, float]
    format_version: int = FORMAT_VERSION
    software_version: str = ""

    def to_dict(self) -> dict:
        """JSON/TOML-able content: discs as a table keyed x, y, z."""
        d = asdict(self)
        d["discs"] = {a: asdict(c) for a, c in zip(AXES, self.discs)}
        d["fit"] = _lists(d["fit"])
        d["nominal_radius_m"] = list(self.nominal_radius_m)
        return d

    @staticmethod
    def from_dict(d: dict) -> "Calibration":
        """The inverse of to_dict (no validation: daq.calfile validates files)."""
        fit = dict(d["fit"])
        fit["disc_rates_rad_s"] = tuple(fit["disc_rates_rad_s"])
        fit["body_rate_rad_s"] = tuple(fit["body_rate_rad_s"])
        fit["attitudes_deg"] = tuple(tuple(a) for a in fit["attitudes_deg"])
        fit["attitudes_sigma_deg"] = tuple(tuple(a) for a in fit["attitudes_sigma_deg"])
        fit["warnings"] = tuple(fit.get("warnings", ()))
        return Calibration(
            serial_number=d["serial_number"], created_utc=d["created_utc"],
            discs=tuple(DiscCalibration(**d["discs"][a]) for a in AXES),
            fit=FitSummary(**fit), nominal_radius_m=tuple(d["nominal_radius_m"]),
            format_version=d.get("format_version", FORMAT_VERSION), software_version=d.get("software_version", ""))


def _lists(v):
    if isinstance(v, dict):
        return {k: _lists(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_lists(x) for x in v]
    return v


@dataclass(frozen=True)
class FitLimits:
    """When a fit counts as reliable. The sigma limits keep 3 sigma inside the accuracy the
    calibration is meant to give (0.05 % radius and scale, 0.05 degree phase, 1 mg bias)."""

    min_speed_levels: int = 3
    """Distinct |rate| levels each disc needs (the DC line b - k w^2 + c w then has residual dof)."""
    min_rate_rad_s: float = 10.0
    """Dwells slower than this are not used (too few turns to separate gravity from the DC)."""
    min_dwell_turns: float = 4.0
    """Shortest usable dwell, in whole turns."""
    windows_per_dwell: int = 4
    """Each dwell is cut into this many windows for the stationarity test (at most one per turn)."""
    rate_tolerance: float = 0.02
    """A dwell is a run of samples whose measured rate stays within this fraction of its level."""
    settle_s: float = 0.05
    """A sample counts as steady when the rate is constant this long before and after it."""
    max_reduced_chi2: float = 25.0
    """Window-to-window scatter beyond this (in units of the noise) means the rig moved."""
    max_body_rate_rad_s: float = 1e-3
    """A body rotation faster than this (and 5 sigma) about a disc axis means the rig moved."""
    max_scale_sigma: float = 1.5e-4
    max_radius_sigma_rel: float = 1.5e-4
    max_phase_sigma_rad: float = math.radians(0.015)
    max_bias_sigma_m_s2: float = 3e-3


@dataclass(frozen=True)
class FitResult:
    """What a fit gives: the values (possibly unusable), why it is unreliable, and warnings."""

    discs: tuple[DiscCalibration, DiscCalibration, DiscCalibration] | None
    summary: FitSummary | None
    problems: tuple[str, ...] = ()
    """Reasons the fit is unreliable (empty: reliable)."""
    details: dict = field(default_factory=dict)
    """Per-disc diagnostics (chi-square parts, in-plane gravity, per-pose biases) for reports."""

    @property
    def reliable(self) -> bool:
        return not self.problems and self.discs is not None

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.summary.warnings if self.summary is not None else ()

    def calibration(self, serial_number: str, created_utc: str, nominal_radius_m,
                    software_version: str = "") -> Calibration:
        """The calibration to write; only for a reliable fit."""
        if not self.reliable:
            raise ValueError("an unreliable fit is not a calibration: " + "; ".join(self.problems))
        return Calibration(serial_number, created_utc, self.discs, self.summary,
                           tuple(float(r) for r in nominal_radius_m), software_version=software_version)
