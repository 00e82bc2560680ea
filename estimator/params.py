"""Typed method parameters: dataclass fields with help text and range limits, built from
keyword values or from the strings a command line gives ("window_turns=4")."""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

from rigcore.errors import UserError


class EstimatorParamError(UserError):
    """An unknown estimator, an unknown parameter, or a parameter value out of range."""


def param(default, help: str, *, ge=None, gt=None, le=None, lt=None, choices=None):
    """A dataclass field carrying its help text and its allowed range."""
    return dataclasses.field(default=default, metadata={
        "help": help, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices})


@dataclass(frozen=True)
class ParamInfo:
    """One parameter of a method, for help texts and for `rig bench`."""

    name: str
    type_name: str
    default: object
    help: str


def _type_of(cls, name: str):
    hint = typing.get_type_hints(cls)[name]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = len(args) < len(typing.get_args(hint))
    return (args[0] if optional else hint), optional


def param_infos(cls) -> tuple[ParamInfo, ...]:
    out = []
    for f in dataclasses.fields(cls):
        typ, optional = _type_of(cls, f.name)
        name = typ.__name__ + (" or none" if optional else "")
        out.append(ParamInfo(f.name, name, f.default, f.metadata.get("help", "")))
    return tuple(out)


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _coerce(method: str, name: str, typ, optional: bool, value):
    where = f"estimator {method!r}: parameter {name}={value!r}"
    if optional and (value is None or (isinstance(value, str) and value.strip().lower() == "none")):
        return None
    if typ is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
            return value.strip().lower() in _TRUE
        raise EstimatorParamError(f"{where}: expected true or false")
    if typ is int:
        if isinstance(value, bool):
            raise EstimatorParamError(f"{where}: expected an integer")
        try:
            v = int(value) if isinstance(value, str) else value
        except ValueError:
            raise EstimatorParamError(f"{where}: expected an integer") from None
        if not isinstance(v, int) and not (isinstance(v, float) and v.is_integer()):
            raise EstimatorParamError(f"{where}: expected an integer")
        return int(v)
    if typ is float:
        if isinstance(value, bool):
            raise EstimatorParamError(f"{where}: expected a number")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise EstimatorParamError(f"{where}: expected a number") from None
        if v != v or v in (float("inf"), float("-inf")):
            raise EstimatorParamError(f"{where}: expected a finite number")
        return v
    if typ is str:
        return str(value)
    raise TypeError(f"unsupported parameter type {typ!r}")


def _check_range(method: str, f: dataclasses.Field, v) -> None:
    if v is None:
        return
    m = f.metadata
    where = f"estimator {method!r}: parameter {f.name}={v!r}"
    if m.get("choices") is not None and v not in m["choices"]:
        raise EstimatorParamError(f"{where}: must be one of {', '.join(map(str, m['choices']))}")
    for key, ok, word in (("ge", lambda a, b: a >= b, ">="), ("gt", lambda a, b: a > b, ">"),
                          ("le", lambda a, b: a <= b, "<="), ("lt", lambda a, b: a < b, "<")):
        bound = m.get(key)
        if bound is not None and not isinstance(v, bool) and not ok(v, bound):
            raise EstimatorParamError(f"{where}: must be {word} {bound:g}")


def build_params(method: str, cls, values: dict):
    """An instance of `cls` from `values` (typed values or strings); UserError on any mistake."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise EstimatorParamError(
            f"estimator {method!r}: unknown parameter {unknown[0]!r} (known: {', '.join(fields) or 'none'})")
    typed = {}
    for name, value in values.items():
        typ, optional = _type_of(cls, name)
        v = _coerce(method, name, typ, optional, value)
        _check_range(method, fields[name], v)
        typed[name] = v
    return cls(**typed)


def parse_assignments(items: list[str]) -> dict[str, str]:
    """{'window_turns': '4'} from ['window_turns=4']; UserError for an item without '='."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise EstimatorParamError(f"estimator parameter {item!r}: expected NAME=VALUE")
        out[key.strip().replace("-", "_")] = value.strip()
    return out
