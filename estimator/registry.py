"""The methods by name: `make_estimator`, their names, and their parameters for help texts."""
from __future__ import annotations

import math
from dataclasses import dataclass

from rigcore.riginfo import RigInfo

from .base import Estimator
from .demod import DemodEstimator, DemodParams
from .quarter_turn import QuarterTurnEstimator, QuarterTurnParams
from .kalman import KalmanEstimator, KalmanParams
from .strapdown import StrapdownEstimator, StrapdownParams
from .params import EstimatorParamError, ParamInfo, build_params, param_infos


@dataclass(frozen=True)
class MethodInfo:
    name: str
    summary: str
    params: tuple[ParamInfo, ...]


_METHODS = {
    "quarter-turn": (QuarterTurnEstimator, QuarterTurnParams,
                     "the paper's method: samples at the four quarter angles of each turn, half-differences, "
                     "two discs averaged; one estimate per turn"),
    "strapdown": (StrapdownEstimator, StrapdownParams,
                  "the paper's baseline: accelerometers fixed along X, Y, Z read directly (feed the fixed "
                  "accelerometers as the batch's accel columns)"),
    "demod": (DemodEstimator, DemodParams,
              "least-squares fit of cos, sin, 1 over a sliding window of whole turns, two discs fused"),
    "kalman": (KalmanEstimator, KalmanParams,
               "state-space filter over every sample: body acceleration and each disc's DC level as "
               "random walks, Joseph-form updates"),
}


def method_names() -> list[str]:
    return list(_METHODS)


def list_methods() -> list[MethodInfo]:
    """Every method with its one-line summary and its parameters (name, type, default, help)."""
    return [MethodInfo(name, summary, param_infos(pcls)) for name, (_, pcls, summary) in _METHODS.items()]


def method_params(name: str) -> tuple[ParamInfo, ...]:
    """The parameters of one method; EstimatorParamError for an unknown method."""
    return param_infos(_entry(name)[1])


def _entry(name: str):
    try:
        return _METHODS[name]
    except KeyError:
        raise EstimatorParamError(
            f"unknown estimator {name!r} (known: {', '.join(_METHODS)})") from None


def make_estimator(name: str, rig: RigInfo, **params) -> Estimator:
    """A new estimator `name` for a rig; parameters as typed values or strings (from a command line)."""
    cls, pcls, _ = _entry(name)
    p = build_params(name, pcls, params)
    _check_output_rate(name, rig, getattr(p, "rate_hz", None))
    return cls(rig, p)


def _check_output_rate(name: str, rig: RigInfo, rate_hz: float | None) -> None:
    """More estimates per second than samples would repeat each estimate (and a rate of 1e12
    would try to allocate terabytes): at most the rig's sample rate (quarter-turn sampling:
    four samples per turn of the reference disc at its fastest)."""
    if rate_hz is None:
        return
    limit = rig.odr_hz if rig.odr_hz > 0 else 4.0 * rig.max_rate_rad_s / (2.0 * math.pi)
    if rate_hz > limit:
        raise EstimatorParamError(f"estimator {name!r}: parameter rate_hz={rate_hz:g}: more estimates than "
                                  f"samples: must be <= the rig's {limit:g} samples/s")
