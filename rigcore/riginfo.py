"""What a rig says about itself (the HELLO/INFO reply): nominal geometry, scaling and limits."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields


@dataclass(frozen=True)
class RigInfo:
    """Nominal properties of a rig, as its controller reports them. Tuples are per disc (X, Y, Z)."""

    serial_number: str = "SIM-0001"
    firmware_version: str = "0.1.0"
    protocol_version: int = 1
    disc_count: int = 3
    radius_m: tuple[float, float, float] = (0.005, 0.005, 0.005)
    """Distance of each accelerometer from its disc's axis."""
    centre_m: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),) * 3
    """Position of each disc's centre in the body frame."""
    accel_lsb_m_s2: float = 1e-6
    """Scale factor of the raw accelerometer counts on the wire: m/s^2 per count."""
    accel_full_scale_m_s2: float = 8 * 9.80665
    """Accelerometer full-scale range (readings saturate at +-this)."""
    encoder_cpr: int = 65536
    """Encoder counts per revolution."""
    odr_hz: float = 4000.0
    """Output data rate (samples per second per disc); 0 for quarter-turn triggered sampling."""
    max_rate_rad_s: float = 200.0
    """Largest |spin rate| the rig accepts for any disc."""
    extra: dict = field(default_factory=dict)
    """Anything else the firmware reports, as JSON-able values."""

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "RigInfo":
        """The inverse of `to_dict`, checked: every field present with its type and a physical
        value (a description read from a file is data, not trusted); ValueError names the key."""
        if not isinstance(d, dict):
            raise ValueError(f"expected an object of rig fields, got {type(d).__name__}")
        names = [f.name for f in fields(RigInfo)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"unknown key {unknown[0]!r}")
        missing = [n for n in names if n not in d]
        if missing:
            raise ValueError(f"missing key {missing[0]!r}")
        for key in ("serial_number", "firmware_version"):
            if not isinstance(d[key], str):
                raise ValueError(f"{key}: expected a string, got {d[key]!r}")
        for key, least in (("protocol_version", 0), ("disc_count", 1), ("encoder_cpr", 1)):
            if not (_is_int(d[key]) and d[key] >= least):
                raise ValueError(f"{key}: expected a whole number >= {least}, got {d[key]!r}")
        for key, positive in (("odr_hz", False), ("accel_lsb_m_s2", True), ("accel_full_scale_m_s2", True),
                              ("max_rate_rad_s", True)):
            _check_number(key, d[key], positive)
        radius = _numbers("radius_m", d["radius_m"], 3)
        for r in radius:
            _check_number("radius_m", r, positive=True)
        centre = d["centre_m"]
        if not (isinstance(centre, (list, tuple)) and len(centre) == 3):
            raise ValueError(f"centre_m: expected 3 points (x, y, z), got {centre!r}")
        centre = tuple(_numbers("centre_m", c, 3) for c in centre)
        if not isinstance(d["extra"], dict):
            raise ValueError(f"extra: expected an object, got {d['extra']!r}")
        return RigInfo(**{**d, "radius_m": radius, "centre_m": centre, "odr_hz": float(d["odr_hz"]),
                          "accel_lsb_m_s2": float(d["accel_lsb_m_s2"]),
                          "accel_full_scale_m_s2": float(d["accel_full_scale_m_s2"]),
                          "max_rate_rad_s": float(d["max_rate_rad_s"])})


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_number(key: str, v, positive: bool) -> None:
    ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
          and (v > 0 if positive else v >= 0))
    if not ok:
        raise ValueError(f"{key}: expected a finite number {'> 0' if positive else '>= 0'}, got {v!r}")


def _numbers(key: str, v, n: int) -> tuple[float, ...]:
    if not (isinstance(v, (list, tuple)) and len(v) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise ValueError(f"{key}: expected {n} finite numbers, got {v!r}")
    return tuple(float(x) for x in v)
