"""The methods by name: their specs (`MethodSpec`), `make_estimator`, and their parameters for
help texts. Adding a method: a module that ends with `SPEC = MethodSpec(...)`, and its name in
METHOD_MODULES (docs/architecture.md, "Adding an estimator method")."""
from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass

from rigcore.riginfo import RigInfo

from .base import Estimator
from .params import EstimatorParamError, ParamInfo, build_params, param_infos
from .spec import MethodSpec

_METHODS: dict[str, MethodSpec] = {}


def register(spec: MethodSpec) -> None:
    """Make a method known by its name (new, and with a chart style no other method has)."""
    if not spec.name or spec.name in _METHODS:
        raise ValueError(f"estimator method {spec.name!r}: empty or already registered")
    if not dataclasses.is_dataclass(spec.params):
        raise TypeError(f"estimator method {spec.name!r}: params must be a dataclass")
    if any(s.style == spec.style for s in _METHODS.values()):
        raise ValueError(f"estimator method {spec.name!r}: chart style {spec.style} already taken")
    _METHODS[spec.name] = spec


METHOD_MODULES = ("quarter_turn", "strapdown", "demod", "kalman", "smoother")
"""The method modules of this package, each ending with `SPEC = MethodSpec(...)`, in the order
of `method_names()`."""

for _module in METHOD_MODULES:
    register(importlib.import_module(f"{__package__}.{_module}").SPEC)


@dataclass(frozen=True)
class MethodInfo:
    name: str
    summary: str
    params: tuple[ParamInfo, ...]


def method_specs() -> list[MethodSpec]:
    """Every registered method, in registration order."""
    return list(_METHODS.values())


def method_names() -> list[str]:
    return list(_METHODS)


def method_spec(name: str) -> MethodSpec:
    """The spec of one method; EstimatorParamError for an unknown method."""
    try:
        return _METHODS[name]
    except KeyError:
        raise EstimatorParamError(
            f"unknown estimator {name!r} (known: {', '.join(_METHODS)})") from None


def list_methods() -> list[MethodInfo]:
    """Every method with its one-line summary and its parameters (name, type, default, help)."""
    return [MethodInfo(s.name, s.summary, param_infos(s.params)) for s in _METHODS.values()]


def method_params(name: str) -> tuple[ParamInfo, ...]:
    """The parameters of one method; EstimatorParamError for an unknown method."""
    return param_infos(method_spec(name).params)


def make_params(name: str, **params):
    """The typed parameter dataclass of method `name` (defaults for what `params` leaves out)."""
    return build_params(name, method_spec(name).params, params)


def make_estimator(name: str, rig: RigInfo, **params) -> Estimator:
    """A new estimator `name` for a rig; parameters as typed values or strings (from a command line)."""
    p = make_params(name, **params)
    _check_output_rate(name, rig, getattr(p, "rate_hz", None))
    return method_spec(name).estimator(rig, p)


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
