"""The one config reader: a mapping (a TOML table, JSON, HDF5 attributes, command-line strings)
into a typed frozen dataclass. Field types come from the annotations, bounds from each field's
`setting(...)`; unknown keys (with a close-match suggestion), missing keys, wrong types and
out-of-bound values raise one `UserError` whose message is one line: "<file>: <key>: <what>"."""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from rigcore.errors import UserError

T = TypeVar("T")
MISSING: Any = dataclasses.MISSING


class ConfigError(UserError):
    """A bad value, key or table in a configuration mapping (the default error of `read_config`)."""


@dataclass(frozen=True)
class Bounds:
    """What a field's value must satisfy beyond its type; numbers are checked element-wise in lists."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple | None = None
    """The allowed strings or integers (a number of a field that may also be a string is bounded instead)."""
    check: Callable[[Any], Any] | None = None
    """Called with the typed value; returns the value to keep or raises ValueError saying what is wrong."""
    finite: bool = True
    """False: NaN and infinity are accepted (e.g. a statistic that could not be computed)."""

    def describe(self) -> str:
        """'> 0', 'in [0, 1]', '' (no numeric bound)."""
        low = ("[", self.ge) if self.ge is not None else ("(", self.gt) if self.gt is not None else None
        high = ("]", self.le) if self.le is not None else (")", self.lt) if self.lt is not None else None
        if low and high:
            return f"in {low[0]}{low[1]:g}, {high[1]:g}{high[0]}"
        if low:
            return f"{'>=' if low[0] == '[' else '>'} {low[1]:g}"
        if high:
            return f"{'<=' if high[0] == ']' else '<'} {high[1]:g}"
        return ""

    def violated(self, v: float) -> bool:
        return ((self.ge is not None and not v >= self.ge) or (self.gt is not None and not v > self.gt)
                or (self.le is not None and not v <= self.le) or (self.lt is not None and not v < self.lt))


NO_BOUNDS = Bounds()


def setting(default: Any = MISSING, help: str = "", *, default_factory: Any = MISSING, ge: float | None = None,
            gt: float | None = None, le: float | None = None, lt: float | None = None, choices=None,
            check: Callable[[Any], Any] | None = None, finite: bool = True, **extra: Any) -> Any:
    """A dataclass field with its help text and bounds. `extra`: more metadata: `expect` (what a
    value looks like, for messages), `broadcast` (one number for every element), command-line flags."""
    bounds = Bounds(ge, gt, le, lt, tuple(choices) if choices is not None else None, check, finite)
    metadata = {"help": help, "bounds": bounds, **extra}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def like(cls, name: str, default: Any = MISSING) -> Any:
    """A field with the help and bounds of the field `name` of `cls` (one key read in two shapes)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return dataclasses.field(default=default, metadata=f.metadata)


def bounds_of(f: dataclasses.Field) -> Bounds:
    return f.metadata.get("bounds", NO_BOUNDS)


def show(v: Any) -> str:
    """A value as the user wrote it (TOML style): strings quoted, booleans lower case."""
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(show(x) for x in v) + "]"
    return repr(v)


@dataclass(frozen=True)
class Where:
    """Where values come from, for messages: the file (or command, or '' for the command line),
    the table inside it, and how a key is named (default: "[table] key")."""

    file: str
    table: str = ""
    error: type[UserError] = ConfigError
    label: Callable[[str], str] | None = None

    def name(self, key: str) -> str:
        if self.label is not None:
            return self.label(key)
        return f"[{self.table}] {key}" if self.table else key

    def whole(self) -> str:
        """How the table itself is named (as given, with a label of its own)."""
        if not self.table:
            return "content"
        return self.table if self.label is not None else f"[{self.table}]"

    def fail(self, key: str, what: str) -> UserError:
        """The one-line error about `key`."""
        return self.error(f"{self.file}: {self.name(key)}: {what}" if self.file else f"{self.name(key)}: {what}")

    def sub(self, key: str) -> "Where":
        """The place of the table `key` inside this one."""
        return Where(self.file, f"{self.table}.{key}" if self.table else key, self.error)


class _Mismatch(ValueError):
    """A value of the wrong type: the message says what was expected."""


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _members(typ) -> tuple:
    if typing.get_origin(typ) in (typing.Union, types.UnionType):
        return typing.get_args(typ)
    return ()


def expected(typ) -> str:
    """What a value of `typ` looks like, for 'expected ...' messages."""
    members = _members(typ)
    if members:
        return " or ".join(expected(m) for m in members if m is not type(None))
    origin, args = typing.get_origin(typ), typing.get_args(typ)
    if origin in (tuple, list):
        item = args[0] if args else Any
        count = str(len(args)) if origin is tuple and args and args[-1] is not Ellipsis else "some"
        return f"a list of {count} {_plural(item)}"
    if dataclasses.is_dataclass(typ) or typ is dict or origin is dict:
        return "a table"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string",
            Path: "a path"}.get(typ, getattr(typ, "__name__", str(typ)))


def _plural(typ) -> str:
    if typing.get_origin(typ) in (tuple, list):
        return "lists" + expected(typ).removeprefix("a list")
    return {float: "numbers", int: "integers", str: "strings", bool: "true/false values",
            Any: "values"}.get(typ, expected(typ).split(" ", 1)[-1] + "s")


def _scalar(typ, v: Any, text: bool) -> Any:
    if typ is bool:
        if isinstance(v, bool):
            return v
        if text and isinstance(v, str) and v.strip().lower() in _TRUE | _FALSE:
            return v.strip().lower() in _TRUE
    elif typ is int:
        if isinstance(v, int) and not isinstance(v, bool):
            return v
        if text and isinstance(v, str):
            try:
                return int(v)
            except ValueError:
                pass
        if text and isinstance(v, float) and v.is_integer():
            return int(v)
    elif typ is float:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            try:
                return float(v)
            except OverflowError:
                raise _Mismatch(f"expected a number, got an integer of {len(str(abs(v)))} digits") from None
        if text and isinstance(v, str):
            try:
                return float(v)
            except ValueError:
                pass
    elif typ is str:
        if isinstance(v, str):
            return v
    elif typ is Path:
        if isinstance(v, (str, Path)):
            return Path(v)
    else:
        raise TypeError(f"the config reader has no rule for {typ!r}")
    raise _Mismatch(f"expected {expected(typ)}")


def convert(typ, v: Any, where: Where, key: str, text: bool = False, require_all: bool = False) -> Any:
    """`v` as a value of `typ` (no bounds; a table is read with `read_config`); _Mismatch if it is not one."""
    members = _members(typ)
    if members:
        if type(None) in members and (v is None or (text and isinstance(v, str) and v.strip().lower() == "none")):
            return None
        for m in members:
            if m is type(None):
                continue
            try:
                return convert(m, v, where, key, text, require_all)
            except _Mismatch:
                pass
        raise _Mismatch(f"expected {expected(typ)}")
    origin, args = typing.get_origin(typ), typing.get_args(typ)
    if origin in (tuple, list):
        if text and isinstance(v, str):
            v = [p.strip() for p in v.split(",")]
        fixed = origin is tuple and args and args[-1] is not Ellipsis
        if not isinstance(v, (list, tuple)) or (fixed and len(v) != len(args)):
            raise _Mismatch(f"expected {expected(typ)}")
        item_types = args if fixed else [args[0] if args else Any] * len(v)
        try:
            items = [x if t is Any else convert(t, x, where, key, text, require_all) for t, x in zip(item_types, v)]
        except _Mismatch:
            raise _Mismatch(f"expected {expected(typ)}") from None
        return tuple(items) if origin is tuple else items
    if typ is dict or origin is dict:
        if not isinstance(v, Mapping):
            raise _Mismatch("expected a table")
        return dict(v)
    if dataclasses.is_dataclass(typ):
        if not isinstance(v, Mapping):
            raise _Mismatch("expected a table")
        return read_config(typing.cast(type, typ), v, where.sub(key), text=text, require_all=require_all)
    if typ is Any:
        return v
    return _scalar(typ, v, text)


def _numbers_in(v: Any):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        yield v
    elif isinstance(v, (list, tuple)):
        for x in v:
            yield from _numbers_in(x)


def _shown_number(x: int | float) -> str:
    """x as %g, or its digit count for an integer too large for a float (TOML allows any)."""
    try:
        return f"{x:g}"
    except OverflowError:
        return f"an integer of {len(str(abs(x)))} digits"


def check_bounds(b: Bounds, v: Any) -> Any:
    """`v` if it satisfies `b` (or what `b.check` makes of it); ValueError saying what is wrong."""
    if v is None:
        return v
    for x in _numbers_in(v):
        if isinstance(x, float) and not math.isfinite(x):
            if b.finite:
                raise ValueError(" ".join(filter(None, ("expected a finite number", b.describe()))) + f", got {x}")
            continue
        if b.violated(x):
            raise ValueError(f"must be {b.describe()}, got {_shown_number(x)}")
    if b.choices is not None and isinstance(v, (str, int)) and not isinstance(v, bool) and v not in b.choices:
        raise ValueError(f"must be one of {', '.join(map(str, b.choices))}, got {show(v)}")
    return b.check(v) if b.check is not None else v


def field_value(f: dataclasses.Field, typ, raw: Any, where: Where, text: bool = False,
                require_all: bool = False) -> Any:
    """One field's typed, bound-checked value from `raw`; the error names the key. A field with
    `broadcast=True` takes one number for every element of its fixed-length tuple (per disc)."""
    value = raw
    if f.metadata.get("broadcast") and isinstance(raw, (int, float)) and not isinstance(raw, bool):
        value = [raw] * len(typing.get_args(_members(typ)[0] if _members(typ) else typ))
    try:
        v = convert(typ, value, where, f.name, text, require_all)
    except _Mismatch as exc:
        what = f"expected {f.metadata['expect']}" if "expect" in f.metadata else str(exc)
        if f.metadata.get("broadcast") and "expect" not in f.metadata:
            what = what.replace("expected ", "expected a number or ", 1)
        raise where.fail(f.name, f"{what}, got {show(raw)}") from None
    try:
        return check_bounds(bounds_of(f), v)
    except ValueError as exc:
        raise where.fail(f.name, str(exc)) from None


def read_field(cls, name: str, data: Mapping[str, Any], where: Where, text: bool = False) -> Any:
    """The field `name` of `cls` from `data` (its default if absent), checked as `read_config` would:
    for a key that decides how the rest of a table is read (a motion's kind)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if name in data:
        return field_value(f, typing.get_type_hints(cls)[name], data[name], where, text)
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()  # type: ignore[operator]  # a field with a factory: callable
    raise where.fail(name, "missing (required)")


def unknown_key(where: Where, key: str, known) -> UserError:
    """'unknown key (did you mean ...?)', or the known keys when none is close."""
    known = list(known)
    close = difflib.get_close_matches(str(key), known, n=1)
    hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known) or 'none'}"
    return where.fail(str(key), f"unknown key ({hint})")


def read_config(cls: type[T], data: Any, where: Where, *, text: bool = False,
                defaults: Mapping[str, Any] | None = None, require_all: bool = False) -> T:
    """An instance of the dataclass `cls` from `data`: every key known, every value typed and in its
    bounds. `text`: strings are parsed too (command-line values). `defaults` replace the class's
    defaults for this read (e.g. a disc inherits the rig's radius); `require_all`: every field must
    be given (a complete description written by a program)."""
    if not isinstance(data, Mapping):
        raise where.error(f"{where.file}: {where.whole()}: expected a table, got {show(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in data:
        if key not in fields:
            raise unknown_key(where, key, fields)
    hints = typing.get_type_hints(cls)
    defaults = defaults or {}
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = field_value(f, hints[name], data[name], where, text, require_all)
        elif name in defaults:
            values[name] = defaults[name]
        elif require_all or (f.default is MISSING and f.default_factory is MISSING):
            raise where.fail(name, "missing (required)")
    return cls(**values)


def type_of(cls, name: str) -> tuple[Any, bool]:
    """The field's type without None, and whether None is allowed."""
    hint = typing.get_type_hints(cls)[name]
    members = _members(hint)
    if type(None) in members:
        rest = [m for m in members if m is not type(None)]
        return (rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]), True
    return hint, False


def argument(typ, name: str = "value", **bounds: Any) -> Callable[[str], Any]:
    """An argparse `type=`: the text as `typ` within `bounds` (those of `setting`), or an
    ArgumentTypeError saying what is wrong and the bound."""
    b = Bounds(**bounds)

    def parse(s: str) -> Any:
        try:
            v = convert(typ, s, Where(""), name, text=True)
        except _Mismatch as exc:
            raise argparse.ArgumentTypeError(f"{exc}, got {s!r}") from None
        try:
            return check_bounds(b, v)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = name
    return parse


def field_argument(cls, name: str) -> Callable[[str], Any]:
    """An argparse `type=` for the field `name` of `cls`: its type and bounds."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    typ, _ = type_of(cls, name)
    b = bounds_of(f)
    return argument(typ, name, ge=b.ge, gt=b.gt, le=b.le, lt=b.lt, choices=b.choices, check=b.check, finite=b.finite)


positive = argument(float, "positive", gt=0)
"""argparse `type=` of a finite number > 0 (durations, periods, gravity)."""
