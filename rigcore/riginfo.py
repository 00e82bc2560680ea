"""What a rig says about itself (the HELLO/INFO reply): nominal geometry, scaling and limits."""
from __future__ import annotations

from dataclasses import asdict, dataclass

from rigcore.config import ConfigError, Where, read_config, setting, show

DEFAULT_GAP_PERIODS = 2.5
"""A time step longer than this many sample periods counts as a gap (timing jitter stays below)."""
QUARTER_TURN_GAP_S = 0.5
"""The gap threshold with quarter-turn sampling, whose row period follows the disc."""
GAP_HELP = (f"time step between samples counted as a gap (none: {DEFAULT_GAP_PERIODS:g} sample periods, or "
            f"{QUARTER_TURN_GAP_S:g} s for quarter-turn sampling)")
"""The help text of every estimator's `max_gap_s` parameter."""


def _three_points(v: tuple) -> tuple:
    if len(v) != 3:
        raise ValueError(f"expected 3 points (x, y, z), got {show(v)}")
    return v


@dataclass(frozen=True)
class RigInfo:
    """Nominal properties of a rig, as its controller reports them. Tuples are per disc (X, Y, Z)."""

    serial_number: str = "SIM-0001"
    firmware_version: str = "0.1.0"
    protocol_version: int = setting(1, ge=0)
    disc_count: int = setting(3, ge=1)
    radius_m: tuple[float, float, float] = setting((0.005, 0.005, 0.005), gt=0)
    """Distance of each accelerometer from its disc's axis."""
    centre_m: tuple[tuple[float, float, float], ...] = setting(((0.0, 0.0, 0.0),) * 3, check=_three_points)
    """Position of each disc's centre in the body frame."""
    accel_lsb_m_s2: float = setting(1e-6, gt=0)
    """Scale factor of the raw accelerometer counts on the wire: m/s^2 per count."""
    accel_full_scale_m_s2: float = setting(8 * 9.80665, gt=0)
    """Accelerometer full-scale range (readings saturate at +-this)."""
    encoder_cpr: int = setting(65536, ge=1)
    """Encoder counts per revolution."""
    odr_hz: float = setting(4000.0, ge=0)
    """Output data rate (samples per second per disc); 0 for quarter-turn triggered sampling."""
    max_rate_rad_s: float = setting(200.0, gt=0)
    """Largest |spin rate| the rig accepts for any disc."""
    extra: dict = setting(default_factory=dict)
    """Anything else the firmware reports, as JSON-able values."""

    def to_dict(self) -> dict:
        return asdict(self)

    def default_gap_s(self) -> float:
        """The time step counted as a gap when a method's `max_gap_s` is none."""
        return DEFAULT_GAP_PERIODS / self.odr_hz if self.odr_hz > 0 else QUARTER_TURN_GAP_S

    @staticmethod
    def from_dict(d: dict, where: Where | None = None) -> "RigInfo":
        """The inverse of `to_dict`, checked: every field present with its type and a physical
        value (a description read from a file is data, not trusted); the error (`where.error`,
        ConfigError by default) names the key and the bound."""
        return read_config(RigInfo, d, where or Where("rig description", error=ConfigError), require_all=True)
