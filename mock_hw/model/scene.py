"""Typed, frozen description of a simulated run (a scene): rig, discs, sensors, motion.

`load_scene` (scene_loader.py) builds these from TOML; everything downstream reads only these.
Per-disc tuples are ordered like every (N, 3) array: the discs about body X, Y, Z.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from rigcore.config import Where, read_field, setting
from rigcore.errors import SceneError

Vec3 = tuple[float, float, float]

QUARTER_TURN = "quarter-turn"

MAX_DURATION_S = 2.0**53 / 1e6
"""Longest scene (285 years): seconds in a float64 keep the device clock's microseconds exact."""
MAX_ODR_HZ = 1e6
"""Highest output data rate: the device clock counts microseconds, so rows are at least 1 us apart."""
MIN_REVERSAL_PERIOD_S = 1e-3
"""Shortest spin-reversal period (the disc model adds a segment at every reversal)."""


def _non_empty(v: tuple) -> tuple:
    if not v:
        raise ValueError("expected a non-empty list of numbers, got []")
    return v


def _axes(v: str) -> str:
    if not v or any(a not in "xyz" for a in v):
        raise ValueError(f'expected letters from "xyz", e.g. "xyz" or "zx", got "{v}"')
    return v


@dataclass(frozen=True)
class RigConfig:
    """What the rig is and reports about itself (nominal values), plus rig-wide settings."""

    serial_number: str = "SIM-0001"
    sampling: Union[float, str] = setting(4000.0, gt=0, le=MAX_ODR_HZ, choices=(QUARTER_TURN,),
                                          expect=f'a number (samples/s) or "{QUARTER_TURN}"')
    """Output data rate in samples/s, or "quarter-turn" (triggered by the disc about X)."""
    disc_rates_rad_s: Vec3 = setting((100.0, 100.0, 100.0), broadcast=True)
    """Initial target spin rate of each disc relative to the body (signed)."""
    radius_m: Vec3 = setting((0.005, 0.005, 0.005), gt=0, broadcast=True)
    """Nominal sensor radius of each disc (reported by rig_info)."""
    centre_m: tuple[Vec3, Vec3, Vec3] = setting(((0.0, 0.0, 0.0),) * 3,
                                                expect="3 lists of 3 numbers (x, y, z per disc)")
    """Nominal disc centre positions in the body frame (reported by rig_info)."""
    encoder_offset_rad: Vec3 = setting((0.0, 0.0, 0.0), broadcast=True)
    """Nominal angle from encoder zero to the sensitive axis (the firmware corrects by it)."""
    encoder_cpr: int = setting(65536, ge=1)
    encoder_quantise: bool = False
    accel_lsb_m_s2: float = setting(1e-6, gt=0)
    accel_full_scale_m_s2: float = setting(8 * 9.80665, gt=0)
    max_rate_rad_s: float = setting(200.0, gt=0)
    spin_up_tau_s: float = setting(0.0, ge=0)
    spin_reversal_period_s: float = setting(0.0, ge=0)
    start_from_rest: bool = False

    @property
    def quarter_turn(self) -> bool:
        return self.sampling == QUARTER_TURN

    @property
    def odr_hz(self) -> float:
        """Samples per second, or 0 for quarter-turn sampling."""
        return 0.0 if self.quarter_turn else float(self.sampling)


@dataclass(frozen=True)
class DiscConfig:
    """The TRUE properties of one disc (they may differ from the rig's nominal ones)."""

    radius_m: float = setting(0.005, gt=0)
    centre_m: Vec3 = (0.0, 0.0, 0.0)
    encoder_offset_rad: float = 0.0
    initial_angle_rad: float = 0.0
    spin_up_tau_s: float = setting(0.0, ge=0)
    ripple_fraction: float = setting(0.0, ge=0, lt=1)
    ripple_freq_hz: float = setting(0.0, ge=0)
    """Frequency of the speed ripple; 0 means once per revolution."""
    ripple_phase_rad: float = 0.0


@dataclass(frozen=True)
class SensorConfig:
    """Error model of one accelerometer (also used for its fixed strapdown twin). All off by default."""

    bias_m_s2: float = 0.0
    drift_m_s3: float = 0.0
    bias_walk_m_s2_rts: float = setting(0.0, ge=0)
    """Bias random walk: the bias changes by N(0, (this)^2 * dt) over dt seconds."""
    noise_var_m2_s4: float = setting(0.0, ge=0)
    """White-noise variance per sample (resolved from noise_density_m_s2_rthz if that was given)."""
    noise_density_m_s2_rthz: float = setting(0.0, ge=0)
    scale_error: float = setting(0.0, ge=-0.5, lt=0.5)
    cross_tangential: float = 0.0
    cross_normal: float = 0.0
    lsb_m_s2: float = setting(0.0, ge=0)
    full_scale_m_s2: float = setting(0.0, ge=0)
    jitter_s: float = setting(0.0, ge=0)
    temp_coeff_m_s2_degc: float = 0.0


@dataclass(frozen=True)
class TemperatureConfig:
    """Sensor temperature: linear ramp from start to end over ramp_s, then held."""

    start_degc: float = 25.0
    end_degc: float = 25.0
    ramp_s: float = setting(0.0, ge=0)

    def at(self, t_s):
        """Temperature (degC) at time(s) t_s."""
        if self.ramp_s <= 0.0:
            return np.full_like(np.asarray(t_s, dtype=float), self.start_degc)
        frac = np.clip(np.asarray(t_s, dtype=float) / self.ramp_s, 0.0, 1.0)
        return self.start_degc + (self.end_degc - self.start_degc) * frac


@dataclass(frozen=True)
class StaticMotion:
    """Body at rest at a fixed attitude (ZYX Euler angles, body FLU, world Z up)."""

    kind: str = "static"
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class ConstantMotion:
    """Constant body specific force and body rate (a kinematic test input)."""

    kind: str = "constant"
    accel_m_s2: Vec3 = (0.0, 0.0, 9.80665)
    omega_rad_s: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SinesMotion:
    """Per-axis offset + sinusoid for the body specific force and the body rate."""

    kind: str = "sines"
    accel_offset_m_s2: Vec3 = (0.0, 0.0, 9.80665)
    accel_amp_m_s2: Vec3 = (0.0, 0.0, 0.0)
    accel_freq_hz: Vec3 = setting((0.0, 0.0, 0.0), ge=0)
    accel_phase_rad: Vec3 = (0.0, 0.0, 0.0)
    omega_offset_rad_s: Vec3 = (0.0, 0.0, 0.0)
    omega_amp_rad_s: Vec3 = (0.0, 0.0, 0.0)
    omega_freq_hz: Vec3 = setting((0.0, 0.0, 0.0), ge=0)
    omega_phase_rad: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class QuadcopterMotion:
    """A smooth flight: attitude and world acceleration as random sums of sinusoids."""

    kind: str = "quadcopter"
    intensity: float = setting(1.0, ge=0)
    """Scales every amplitude below."""
    path_freq_hz: float = setting(0.5, gt=0)
    """Highest frequency of the smooth path (attitude and acceleration)."""
    gust_freq_hz: float = setting(4.0, gt=0)
    """Highest frequency of the gust content."""
    tilt_rad: float = setting(0.3, ge=0)
    yaw_rad: float = setting(1.0, ge=0)
    accel_m_s2: float = setting(2.0, ge=0)
    vertical_accel_m_s2: float = setting(1.0, ge=0)
    gust_m_s2: float = setting(1.0, ge=0)
    gust_tilt_rad: float = setting(0.06, ge=0)
    components: int = setting(4, ge=1)
    gust_components: int = setting(3, ge=0)


@dataclass(frozen=True)
class FlightMotion:
    """A multicopter-like flight from a spectrum: the body specific force is thrust along body Z
    (gravity's magnitude on average) plus fluctuations, and the body rate a random process, each
    channel a seeded random-phase multisine up to max_freq_hz whose power falls as
    1 / (1 + (f / accel_corner_hz)^2) (forces) or 1 / (1 + (f / rate_corner_hz)^2)^2 (rates: the
    airframe's inertia integrates the torques once more), plus flat vibration of the specific
    force between vibration_low_hz and max_freq_hz."""

    kind: str = "flight"
    accel_rms_m_s2: Vec3 = setting((0.7, 0.7, 1.0), ge=0)
    """RMS of each body axis' specific force about its mean (0, 0, g), vibration excluded."""
    rate_rms_rad_s: Vec3 = setting((1.0, 1.0, 0.6), ge=0)
    accel_corner_hz: float = setting(1.5, ge=0)
    rate_corner_hz: float = setting(2.0, ge=0)
    max_freq_hz: float = setting(50.0, ge=0)
    vibration_rms_m_s2: float = setting(0.2, ge=0)
    """RMS of the flat vibration band, per axis."""
    vibration_low_hz: float = setting(20.0, ge=0)
    components: int = setting(120, ge=1, le=2000)
    """Sinusoids per channel (spectrum and vibration each)."""


@dataclass(frozen=True)
class RateTableMotion:
    """Constant-rate steps about one body axis at a time (smooth transitions), gravity only."""

    kind: str = "rate-table"
    steps_rad_s: tuple[float, ...] = setting((0.0, 1.0, -2.0), check=_non_empty)
    """The rates held in turn about each axis."""
    axes: str = setting("xyz", check=_axes)
    """The body axes, in order, that the steps are applied about."""
    step_s: float = setting(5.0, gt=0)
    transition_s: float = setting(0.2, gt=0)
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0

    @property
    def length_s(self) -> float:
        return len(self.axes) * len(self.steps_rad_s) * self.step_s


@dataclass(frozen=True)
class ReplayMotion:
    """A logged IMU record (specific force and rate) replayed through a smooth interpolant."""

    kind: str = "replay"
    file: str = ""
    """As written in the scene (relative to the scene file's folder)."""
    path: str = ""
    """The resolved file path."""
    axes: str = "FLU"
    start_s: float = 0.0
    """Scene t=0 is this many seconds after the file's first sample."""
    span_s: float = 0.0
    """Time covered by the file after start_s."""


MotionConfig = Union[StaticMotion, ConstantMotion, SinesMotion, QuadcopterMotion, FlightMotion, RateTableMotion,
                     ReplayMotion]


@dataclass(frozen=True)
class Scene:
    """One simulated run: duration, seed, rig, per-disc truth, sensor errors, motion."""

    path: str
    duration_s: float = setting(gt=0, le=MAX_DURATION_S)
    seed: int = setting(ge=0)
    rig: RigConfig = setting()
    motion: MotionConfig = setting()
    discs: tuple[DiscConfig, DiscConfig, DiscConfig] = setting()
    sensors: tuple[SensorConfig, SensorConfig, SensorConfig] = setting()
    temperature: TemperatureConfig = field(default_factory=TemperatureConfig)
    description: str = ""

    def to_dict(self) -> dict:
        """JSON-able content (tuples become lists), e.g. for HDF5 attributes."""
        return _jsonable(dataclasses.asdict(self))

    def identity(self) -> str:
        """What makes two runs give the same rows, as 16 hex digits: the scene's content and seed,
        not its file's name, description or duration (an emulator runs past it)."""
        d = self.to_dict()
        for key in ("path", "description", "duration_s"):
            d.pop(key)
        d["motion"].pop("path", None)  # a replay's resolved path: where the file is, not what it holds
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def with_overrides(self, duration_s: float | None = None, seed: int | None = None) -> "Scene":
        """The same scene with a different duration and/or seed (None keeps the scene's)."""
        new = self
        where = Where(self.path, error=SceneError)
        if duration_s is not None:
            duration_s = read_field(Scene, "duration_s", {"duration_s": float(duration_s)}, where)
            check_replay_span(self.path, self.motion, duration_s)
            new = dataclasses.replace(new, duration_s=duration_s)
        if seed is not None:
            new = dataclasses.replace(new, seed=read_field(Scene, "seed", {"seed": seed}, where))
        return new


def check_replay_span(path: str, motion: MotionConfig, duration_s: float) -> None:
    """A replay cannot run past the end of its file."""
    if isinstance(motion, ReplayMotion) and duration_s > motion.span_s + 1e-9:
        raise SceneError(
            f"{path}: [motion] file: {motion.file} covers {motion.span_s:g} s after start_s, "
            f"shorter than duration_s = {duration_s:g}"
        )


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v
