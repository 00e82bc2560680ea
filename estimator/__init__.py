"""Streaming estimators of body acceleration (and rate from the DC level) for the rotating-
accelerometer IMU: `quarter-turn`, `strapdown`, `demod`, `kalman` (see docs/estimators.md)."""
from .base import Estimator
from .estimates import Estimates
from .flags import Invalid
from .params import EstimatorParamError, ParamInfo, parse_assignments
from .registry import (
    MethodInfo,
    list_methods,
    make_estimator,
    make_params,
    method_names,
    method_params,
    method_spec,
    method_specs,
    register,
)
from .spec import ChartStyle, Inputs, MethodSpec, Timing

__all__ = ["ChartStyle", "Estimator", "Estimates", "EstimatorParamError", "Inputs", "Invalid", "MethodInfo",
           "MethodSpec", "ParamInfo", "Timing", "list_methods", "make_estimator", "make_params", "method_names",
           "method_params", "method_spec", "method_specs", "parse_assignments", "register"]
