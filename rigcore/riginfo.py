"""What a rig says about itself (the HELLO/INFO reply): nominal geometry, scaling and limits."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field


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
        d = dict(d)
        d["radius_m"] = tuple(float(v) for v in d["radius_m"])
        d["centre_m"] = tuple(tuple(float(v) for v in c) for c in d["centre_m"])
        return RigInfo(**d)
