"""Rig self-calibration (docs/calibration.md): from at-rest speed sweeps to per-disc radius, scale
error, bias and encoder phase offset with uncertainties, and applying a calibration to samples
and to the rig description. Pure numpy/scipy, no I/O."""
from .apply import CalibrationMismatch, apply_calibration, calibrated_rig_info, check_rig
from .dwells import Dwell, find_dwells
from .fit import Sweep, fit_calibration
from .gravity import attitude_to_force
from .model import Calibration, DiscCalibration, FitLimits, FitResult, FitSummary
from .schedule import default_disc_rates, schedule

__all__ = ["Calibration", "CalibrationMismatch", "DiscCalibration", "Dwell", "FitLimits", "FitResult",
           "FitSummary", "Sweep", "apply_calibration", "attitude_to_force", "calibrated_rig_info", "check_rig",
           "default_disc_rates", "find_dwells", "fit_calibration", "schedule"]
