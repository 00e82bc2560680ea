"""Calibration files (TOML, `format = "rig-calibration"`, `format_version = 1`; docs/calibration.md):
writing, strict reading, and the JSON form stored in logs (attribute `calibration`)."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from estimator.calibration import Calibration, check_rig
from estimator.calibration.model import FORMAT_VERSION, DiscCalibration, FitSummary
from rigcore.config import Where, read_config, setting
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo
from rigcore.tomlfile import read_toml

FORMAT_NAME = "rig-calibration"


def _format(v: str) -> str:
    if v != FORMAT_NAME:
        raise ValueError(f"expected {FORMAT_NAME!r}, got {v!r}")
    return v


def _version(v: int) -> int:
    if v != FORMAT_VERSION:
        raise ValueError(f"version {v!r} is not supported (this is {FORMAT_VERSION})")
    return v


@dataclass(frozen=True)
class _Discs:
    """The file's [disc.x], [disc.y], [disc.z] tables."""

    x: DiscCalibration
    y: DiscCalibration
    z: DiscCalibration


@dataclass(frozen=True)
class _CalibrationFile:
    """A calibration file's content, in file order (docs/calibration.md)."""

    format: str = setting(check=_format)
    format_version: int = setting(check=_version)
    serial_number: str = setting()
    created_utc: str = setting()
    software_version: str = setting()
    nominal_radius_m: tuple[float, float, float] = setting()
    disc: _Discs = setting()
    fit: FitSummary = setting()


FORMER_FIT_KEY = "speeds_rad_s"
"""What files written before the rename call [fit] disc_rates_rad_s: still read, never written."""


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
    """Validate parsed file content (or the log attribute's JSON) into a Calibration: every key
    given, typed and within its bound (`DiscCalibration`, `FitSummary`)."""
    fit = data.get("fit")
    if isinstance(fit, dict) and FORMER_FIT_KEY in fit and "disc_rates_rad_s" not in fit:
        data = {**data, "fit": {("disc_rates_rad_s" if k == FORMER_FIT_KEY else k): v for k, v in fit.items()}}
    f = read_config(_CalibrationFile, data, Where(file, error=CalibrationFileError), require_all=True)
    return Calibration(serial_number=f.serial_number, created_utc=f.created_utc, discs=(f.disc.x, f.disc.y, f.disc.z),
                       fit=f.fit, nominal_radius_m=f.nominal_radius_m, format_version=f.format_version,
                       software_version=f.software_version)


def calibration_json(cal: Calibration) -> dict:
    """The JSON-able form stored in a log's `calibration` attribute (the file's content)."""
    return to_toml_dict(cal)


def load_for_rig(path: str | os.PathLike, rig: RigInfo) -> Calibration:
    """Read `path` and refuse it unless it calibrates `rig`: what `--cal` does."""
    cal = read_calibration(path)
    check_rig(cal, rig, str(path))
    return cal
