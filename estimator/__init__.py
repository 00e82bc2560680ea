"""Streaming estimators of body acceleration (and rate from the DC level) for the rotating-
accelerometer IMU: `quarter-turn`, `strapdown`, `demod`, `kalman` (see docs/estimators.md)."""
from .base import Estimator
from .estimates import Estimates
from .flags import Invalid
from .params import EstimatorParamError, ParamInfo, parse_assignments
from .registry import MethodInfo, list_methods, make_estimator, method_names, method_params

__all__ = ["Estimator", "Estimates", "EstimatorParamError", "Invalid", "MethodInfo", "ParamInfo",
           "list_methods", "make_estimator", "method_names", "method_params", "parse_assignments"]
