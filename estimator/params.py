"""Typed method parameters: dataclass fields with help text and range limits (`rigcore.config`),
built from keyword values or from the strings a command line gives ("window_turns=4")."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rigcore.config import Where, read_config, setting, type_of
from rigcore.errors import UserError


class EstimatorParamError(UserError):
    """An unknown estimator, an unknown parameter, or a parameter value out of range."""


def param(default, help: str, *, ge=None, gt=None, le=None, lt=None, choices=None):
    """A dataclass field carrying its help text and its allowed range."""
    return setting(default, help, ge=ge, gt=gt, le=le, lt=lt, choices=choices)


@dataclass(frozen=True)
class ParamInfo:
    """One parameter of a method, for help texts and for `rig bench`."""

    name: str
    type_name: str
    default: object
    help: str


def param_infos(cls) -> tuple[ParamInfo, ...]:
    out = []
    for f in dataclasses.fields(cls):
        typ, optional = type_of(cls, f.name)
        name = typ.__name__ + (" or none" if optional else "")
        out.append(ParamInfo(f.name, name, f.default, f.metadata.get("help", "")))
    return tuple(out)


def build_params(method: str, cls, values: dict):
    """An instance of `cls` from `values` (typed values or strings); UserError on any mistake."""
    where = Where(f"estimator {method!r}", error=EstimatorParamError, label=lambda k: f"parameter {k}")
    return read_config(cls, values, where, text=True)


def parse_assignments(items: list[str]) -> dict[str, str]:
    """{'window_turns': '4'} from ['window_turns=4']; UserError for an item without '='."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise EstimatorParamError(f"estimator parameter {item!r}: expected NAME=VALUE")
        out[key.strip().replace("-", "_")] = value.strip()
    return out
