"""The settings of an acquisition session: one table of options that builds the `rig acquire`
command line and validates a session file (TOML), the merge of the two (command line over file),
and the typed `SessionSettings` a session runs from."""
from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rigcore.config import Where, argument, field_argument, read_config, setting, show
from rigcore.errors import UserError
from rigcore.tomlfile import read_toml


class SessionError(UserError):
    """A bad session file or option: the message names the file (or option) and the key."""


def _text(v: str) -> str:
    if not v.strip():
        raise ValueError(f"expected a non-empty string, got {v!r}")
    return v.strip()


def _can(v: str) -> str:
    s = _text(v)
    interface, sep, channel = s.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"expected INTERFACE:CHANNEL (e.g. socketcan:can0), got {v!r}")
    return s


def _framing(v: str) -> str:
    from wire.links import byte_framing

    name = _text(v)
    byte_framing(name)  # ValueError naming the known ones
    return name


def _bitrate(v: float) -> int:
    if not v.is_integer():
        raise ValueError(f"must be a positive whole number of bit/s, got {v:g}")
    return int(v)


def _three(v: list[float]) -> list[float]:
    if len(v) != 3:
        raise ValueError(f"expected three rates X,Y,Z in rad/s, got {show(v)}")
    return v


def _methods(v: str | list[str]) -> list[str]:
    items = [v] if isinstance(v, str) else v
    if not items:
        raise ValueError("expected a method name or a list of them, got none")
    return [_text(m) for m in items]


def _params(v: Any) -> dict[str, str]:
    """Estimator parameters: a TOML table {name = value}, or NAME=VALUE strings."""
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            if isinstance(x, (dict, list)):
                raise ValueError(f"parameter {k!r}: expected a single value, got {x!r}")
            out[str(k).replace("-", "_")] = str(x).lower() if isinstance(x, bool) else str(x)
        return out
    items = [v] if isinstance(v, str) else v
    out = {}
    for item in items:
        key, sep, value = _text(item).partition("=")
        if not sep or not key.strip():
            raise ValueError(f"expected NAME=VALUE, got {item!r}")
        out[key.strip().replace("-", "_")] = value.strip()
    return out


DEFAULT_LIVE_METHOD = "kalman"


def _option(flags: tuple[str, ...], help: str, metavar: str | None = None, kind: str = "value", **bounds: Any):
    """A session-file key that is also a command-line option; None: not given."""
    return setting(None, help, flags=flags, metavar=metavar, kind=kind, **bounds)


@dataclass(frozen=True)
class SessionFile:
    """The keys of a session file, each with its command-line option, in the order `rig acquire
    --help` lists them (docs/acquisition.md)."""

    port: str | None = _option(("--port",), "serial link: device, pty path or pyserial URL (socket://host:port)",
                               "URL", check=_text)
    can: str | None = _option(("--can",), "CAN link through python-can, e.g. socketcan:can0, virtual:rig, "
                              "slcan:/dev/ttyACM0?sleep_after_open=0", "INTERFACE:CHANNEL", check=_can)
    bitrate: float | None = _option(("--bitrate",), "CAN bit rate in bit/s (default 1000000)", "B", gt=0,
                                    check=_bitrate)
    framing: str | None = _option(("--framing",), "byte framing of a serial link: cobs-crc (default) or rs-fec "
                                  "(Reed-Solomon protected frames for a line with bit errors; the rig must use the "
                                  "same)", "NAME", check=_framing)
    speed: float | None = _option(("--speed",), "the same signed spin rate for every disc, rad/s", "RAD_S")
    speeds: list[float] | None = _option(("--speeds",), "signed spin rate of the discs about X, Y, Z, rad/s", "X,Y,Z",
                                         check=_three)
    duration: float | None = _option(("--duration",), "seconds to record once every disc is at speed (the rig's "
                                     "clock)", "S", gt=0)
    output: str | None = _option(("-o", "--output"), "output HDF5 log", "RUN.h5", check=_text)
    method: str | list[str] | None = _option(
        ("--method",), "run this estimator live into /estimates/<method> (repeatable; "
        f"default {DEFAULT_LIVE_METHOD}; none: no live estimate)", "M", "append", check=_methods)
    param: dict | list[str] | str | None = _option(("--param",), "estimator parameter NAME=VALUE (repeatable)",
                                                   "NAME=VALUE", "append", check=_params)
    overwrite: bool | None = _option(("--overwrite",), "replace an existing output file (only once the new one is "
                                     "complete)", kind="flag")
    reversal_period: float | None = _option(("--reversal-period",), "reverse every disc's direction every S seconds "
                                            "of recording", "S", gt=0)
    can_log: str | None = _option(("--can-log",), "also keep every CAN frame in FILE (.blf, .asc, .log: python-can's "
                                  "writers)", "FILE", check=_text)
    tolerance: float | None = _option(("--tolerance",), "a disc is at speed within this fraction of its target (at "
                                      "least 1 rad/s; default 0.02)", "F", gt=0, lt=1)
    spin_up_timeout: float | None = _option(("--spin-up-timeout",), "give up if the discs are not at speed after S "
                                            "seconds (default 30)", "S", gt=0)
    reconnect_s: float | None = _option(("--reconnect-s",), "after a lost link, try to reconnect for up to S seconds "
                                        "(default 0: end the run)", "S", ge=0)
    max_loss: float | None = _option(("--max-loss",), "a session that loses more than this fraction of its rows "
                                     "(gaps, reconnections) exits with status 3 (default 0: any loss)", "FRACTION",
                                     ge=0, le=1)
    progress: bool | None = _option(("--progress",), "status line even when stderr is not a terminal (one line per "
                                    "update)", kind="flag")
    quiet: bool | None = _option(("--quiet",), "no status line", kind="flag")
    plot: bool | None = _option(("--plot",), "show the channels, disc speeds and estimates live in a window",
                                kind="flag")
    cal: str | None = _option(("--cal",), "apply this calibration (rig calibrate) to the live estimators; it is "
                              "stored in the log (attribute calibration), the samples stay raw", "CAL.toml",
                              check=_text)


@dataclass(frozen=True)
class Option:
    """One setting: its session-file key, its command-line flags and help (from `SessionFile`)."""

    key: str
    flags: tuple[str, ...]
    help: str
    metavar: str | None = None
    kind: str = "value"
    """'value', 'flag' (--x / --no-x), or 'append' (repeatable)."""


OPTIONS: tuple[Option, ...] = tuple(
    Option(f.name, f.metadata["flags"], f.metadata["help"], f.metadata["metavar"], f.metadata["kind"])
    for f in dataclasses.fields(SessionFile))
OPTION_BY_KEY = {o.key: o for o in OPTIONS}
EXCLUSIVE = (("port", "can"), ("speed", "speeds"))
"""Pairs of keys of which one is given; one given on the command line replaces both from a file."""
_SESSION_WHERE = Where("", error=SessionError, label=lambda key: f"key {key!r}")


def _argparse_type(option: Option):
    """The option's value from one command-line word: the field's type and bounds (an element of
    a repeatable option is one non-empty string)."""
    if option.kind == "append":
        return argument(str, option.key, check=_text)
    return field_argument(SessionFile, option.key)


def add_session_arguments(p: argparse.ArgumentParser) -> None:
    """Every option of the table, with no defaults, so that the merge knows what was given."""
    p.add_argument("--config", type=Path, metavar="SESSION.toml", default=argparse.SUPPRESS,
                   help="read the settings from a session file; options given here override it")
    groups = {pair: p.add_mutually_exclusive_group() for pair in EXCLUSIVE}
    for o in OPTIONS:
        target = next((g for pair, g in groups.items() if o.key in pair), p)
        common = {"dest": o.key, "help": o.help, "default": argparse.SUPPRESS}
        if o.kind == "flag":
            target.add_argument(*o.flags, action=argparse.BooleanOptionalAction, **common)
        elif o.kind == "append":
            target.add_argument(*o.flags, action="append", type=_argparse_type(o), metavar=o.metavar, **common)
        else:
            target.add_argument(*o.flags, type=_argparse_type(o), metavar=o.metavar, **common)


def read_session_file(path: Path) -> dict[str, Any]:
    """The session file's settings, checked key by key (unknown key, bad value: SessionError)."""
    data = read_toml(path, SessionError, "session file")
    settings = read_config(SessionFile, data, dataclasses.replace(_SESSION_WHERE, file=str(path)))
    out = {key: getattr(settings, key) for key in data}
    for a, b in EXCLUSIVE:
        if a in out and b in out:
            raise SessionError(f"{path}: keys {a!r} and {b!r} exclude each other")
    return out


def merge(command_line: dict[str, Any], file_settings: dict[str, Any]) -> dict[str, Any]:
    """Command line over session file. A link or speed given on the command line replaces the
    file's link or speed of either form. Values are in session-file form (JSON-able)."""
    merged = dict(file_settings)
    for pair in EXCLUSIVE:
        if any(k in command_line for k in pair):
            for k in pair:
                merged.pop(k, None)
    if "can" in command_line and "framing" not in command_line:
        merged.pop("framing", None)  # the file's serial link, and its framing, are replaced
    for key, value in command_line.items():
        if key == "param":
            try:
                value = _params(value)
            except ValueError as exc:
                raise SessionError(f"--param: {exc}") from None
        merged[key] = value
    return merged


@dataclass(frozen=True)
class SessionSettings:
    """What one acquisition does (see docs/acquisition.md)."""

    link: str
    """`drivers.open_rig` spec: a serial path or URL, or can:INTERFACE:CHANNEL."""
    disc_rates_rad_s: tuple[float, float, float]
    duration_s: float
    output: Path
    bitrate: int | None = None
    framing: str | None = None
    """A byte framing of `wire.links.BYTE_FRAMINGS` for a serial link (None: COBS/CRC)."""
    methods: tuple[str, ...] = ()
    estimator_params: dict[str, str] = field(default_factory=dict)
    overwrite: bool = False
    reversal_period_s: float | None = None
    can_log: Path | None = None
    tolerance: float = 0.02
    spin_up_timeout_s: float = 30.0
    reconnect_s: float = 0.0
    max_loss: float = 0.0
    """The share of rows a session may lose and still exit 0."""
    progress: bool = False
    quiet: bool = False
    plot: bool = False
    calibration: Path | None = None
    """A calibration file of the rig, for the live estimators."""
    session: dict[str, Any] = field(default_factory=dict)
    """The merged settings as given (session-file keys), stored in the log."""

    @property
    def is_can(self) -> bool:
        return self.link.startswith("can:")


def _origin(key: str, config: Path | None, command_line: dict) -> str:
    if key in command_line or config is None:
        return OPTION_BY_KEY[key].flags[-1]
    return f"{config}: key {key!r}"


def settings_from(merged: dict[str, Any], command_line: dict[str, Any], config: Path | None) -> SessionSettings:
    """Typed settings from merged values; missing or inconsistent settings raise SessionError
    naming the option (or the file and key) they came from."""
    def need(*keys: str) -> str:
        if not any(k in merged for k in keys):
            names = " or ".join(OPTION_BY_KEY[k].flags[-1] for k in keys)
            where = f" (or {' / '.join(repr(k) for k in keys)} in {config})" if config else ""
            raise SessionError(f"missing {names}{where}")
        return next(k for k in keys if k in merged)

    link_key = need("port", "can")
    rate_key = need("speed", "speeds")
    need("duration")
    need("output")
    if "bitrate" in merged and link_key != "can":
        raise SessionError(f"{_origin('bitrate', config, command_line)}: a bit rate applies to a CAN link (--can) only")
    if "framing" in merged and link_key != "port":
        raise SessionError(f"{_origin('framing', config, command_line)}: a byte framing applies to a serial link "
                           "(--port) only")
    if "can_log" in merged and link_key != "can":
        raise SessionError(f"{_origin('can_log', config, command_line)}: a CAN frame log needs a CAN link (--can)")
    rates = merged[rate_key]
    rates = tuple(rates) if rate_key == "speeds" else (rates,) * 3
    if not any(rates):
        raise SessionError(f"{_origin(rate_key, config, command_line)}: at least one disc must spin")
    methods = tuple(dict.fromkeys(merged.get("method", (DEFAULT_LIVE_METHOD,))))
    if "none" in methods:
        if len(methods) > 1:
            raise SessionError(f"{_origin('method', config, command_line)}: none cannot go with other methods")
        methods = ()
    return SessionSettings(
        link=merged["port"] if link_key == "port" else "can:" + merged["can"],
        disc_rates_rad_s=tuple(float(s) for s in rates),
        duration_s=merged["duration"],
        output=Path(merged["output"]),
        bitrate=merged.get("bitrate"),
        framing=merged.get("framing"),
        methods=methods,
        estimator_params=dict(merged.get("param", {})),
        overwrite=merged.get("overwrite", False),
        reversal_period_s=merged.get("reversal_period"),
        can_log=Path(merged["can_log"]) if "can_log" in merged else None,
        tolerance=merged.get("tolerance", 0.02),
        spin_up_timeout_s=merged.get("spin_up_timeout", 30.0),
        reconnect_s=merged.get("reconnect_s", 0.0),
        max_loss=merged.get("max_loss", 0.0),
        progress=merged.get("progress", False),
        quiet=merged.get("quiet", False),
        plot=merged.get("plot", False),
        calibration=Path(merged["cal"]) if "cal" in merged else None,
        session=dict(merged),
    )


def load_settings(command_line: dict[str, Any]) -> SessionSettings:
    """Settings from parsed command-line values (only those given) and their --config file."""
    command_line = dict(command_line)
    config = command_line.pop("config", None)
    file_settings = read_session_file(config) if config is not None else {}
    return settings_from(merge(command_line, file_settings), command_line, config)
