"""Calibration files (TOML, `format = "rig-calibration"`, `format_version = 1`; docs/calibration.md):
writing, strict reading, and the JSON form stored in logs (attribute `calibration`)."""
from __future__ import annotations

import math
import os
from pathlib import Path

import tomli_w

from estimator.calibration import Calibration, check_rig
from estimator.calibration.model import DISC_KEYS, FORMAT_VERSION
from rigcore.constants import AXES
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo
from rigcore.tomlfile import read_toml

FORMAT_NAME = "rig-calibration"
_TOP_KEYS = ("format", "format_version", "serial_number", "created_utc", "software_version", "nominal_radius_m",
             "disc", "fit")
_FIT_KEYS = {"gravity_m_s2": "number", "poses": "integer", "attitude_known": "bool", "speeds_rad_s": "numbers",
             "dwells": "integer", "samples": "integer", "reduced_chi2": "number", "body_rate_rad_s": "numbers",
             "attitudes_deg": "pairs", "attitudes_sigma_deg": "pairs", "warnings": "strings"}
_SIGMA_KEYS = {k for k in DISC_KEYS if "sigma" in k} | {"residual_rms_m_s2"}


class CalibrationFileError(UserError):
    """A calibration file that cannot be read or is not valid; the message names file and key."""


def to_toml_dict(cal: Calibration) -> dict:
    d = cal.to_dict()
    out = {"format": FORMAT_NAME, "format_version": cal.format_version, "serial_number": cal.serial_number,
           "created_utc": cal.created_utc, "software_version": cal.software_version,
           "nominal_radius_m": d["nominal_radius_m"], "disc": d["discs"], "fit": d["fit"]}
    return out


def write_calibration(path: str | os.PathLike, cal: Calibration, *, overwrite: bool = False) -> None:
    """Write `cal` to `path` (complete or not at all: a temporary file renamed into place)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise UserError(f"{path}: file exists (use --overwrite to replace it)")
    text = tomli_w.dumps(to_toml_dict(cal))
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{path}: cannot write the calibration ({exc.strerror or exc})") from None


def read_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration file; CalibrationFileError names the file and the key."""
    return calibration_from_dict(read_toml(path, CalibrationFileError, "calibration"), str(path))


def calibration_from_dict(data: dict, file: str) -> Calibration:
    """Validate parsed file content (or the log attribute's JSON) into a Calibration."""
    def fail(key: str, what: str):
        raise CalibrationFileError(f"{file}: {key}: {what}")

    _no_unknown(data, _TOP_KEYS, "", fail)
    if data.get("format") != FORMAT_NAME:
        fail("format", f"expected {FORMAT_NAME!r}, got {data.get('format')!r}")
    version = data.get("format_version")
    if version != FORMAT_VERSION:
        fail("format_version", f"version {version!r} is not supported (this is {FORMAT_VERSION})")
    for key in ("serial_number", "created_utc", "software_version"):
        if not isinstance(data.get(key), str):
            fail(key, "missing, or not a string")
    radii = _numbers(data.get("nominal_radius_m"), "nominal_radius_m", fail, n=3)
    discs = data.get("disc")
    if not isinstance(discs, dict):
        fail("[disc]", "missing, or not a table")
    _no_unknown(discs, AXES, "disc", fail)
    out_discs = {}
    for axis in AXES:
        table = discs.get(axis)
        where = f"[disc.{axis}]"
        if not isinstance(table, dict):
            fail(where, "missing, or not a table")
        _no_unknown(table, DISC_KEYS, f"disc.{axis}", fail)
        values = {k: _number(table.get(k), f"{where} {k}", fail) for k in DISC_KEYS}
        for k in _SIGMA_KEYS:
            if values[k] < 0:
                fail(f"{where} {k}", f"must be >= 0, got {values[k]:g}")
        if not values["radius_m"] > 0:
            fail(f"{where} radius_m", f"must be > 0, got {values['radius_m']:g}")
        if not -0.5 <= values["scale_error"] < 0.5:
            fail(f"{where} scale_error", f"must be in [-0.5, 0.5), got {values['scale_error']:g}")
        if not -math.pi <= values["phase_offset_rad"] <= math.pi:
            fail(f"{where} phase_offset_rad", f"must be in [-pi, pi], got {values['phase_offset_rad']:g}")
        out_discs[axis] = values
    fit = data.get("fit")
    if not isinstance(fit, dict):
        fail("[fit]", "missing, or not a table")
    _no_unknown(fit, _FIT_KEYS, "fit", fail)
    checked_fit = {k: _typed(fit.get(k), kind, f"[fit] {k}", fail) for k, kind in _FIT_KEYS.items()}
    return Calibration.from_dict({"serial_number": data["serial_number"], "created_utc": data["created_utc"],
                                  "software_version": data["software_version"], "format_version": version,
                                  "nominal_radius_m": radii, "discs": out_discs, "fit": checked_fit})


def calibration_json(cal: Calibration) -> dict:
    """The JSON-able form stored in a log's `calibration` attribute (the file's content)."""
    return to_toml_dict(cal)


def _no_unknown(table: dict, known, name: str, fail) -> None:
    for key in table:
        if key not in known:
            fail(f"[{name}] {key}" if name else key, "unknown key")


def _number(v, where: str, fail) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        fail(where, "missing, or not a number")
    if not math.isfinite(v):
        fail(where, f"expected a finite number, got {v}")
    return float(v)


def _numbers(v, where: str, fail, n: int | None = None) -> list[float]:
    if not isinstance(v, list) or (n is not None and len(v) != n):
        fail(where, f"expected a list of {n or 'some'} numbers")
    return [_number(x, where, fail) for x in v]


def _typed(v, kind: str, where: str, fail):
    if kind == "number":
        if isinstance(v, float) and math.isnan(v):
            return v  # a consistency statistic that could not be computed
        return _number(v, where, fail)
    if kind == "integer":
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            fail(where, "missing, or not a non-negative integer")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            fail(where, "missing, or not true/false")
        return v
    if kind == "numbers":
        return _numbers(v, where, fail)
    if kind == "pairs":
        if not isinstance(v, list):
            fail(where, "expected a list of [roll, pitch] pairs")
        return [_numbers(x, where, fail, n=2) for x in v]
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        fail(where, "expected a list of strings")
    return v


def load_for_rig(path: str | os.PathLike, rig: RigInfo) -> Calibration:
    """Read `path` and refuse it unless it calibrates `rig`: what `--cal` does."""
    cal = read_calibration(path)
    check_rig(cal, rig, str(path))
    return cal
