"""`load_scene`: read a scene TOML file into a `Scene`, strictly (unknown keys and wrong types
are errors naming the file and the key). The format is documented in docs/scenes.md."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from rigcore.config import Where, like, read_config, read_field, setting
from rigcore.constants import AXES
from rigcore.errors import SceneError
from rigcore.tomlfile import read_toml

from .replay import read_replay_csv
from .scene import (
    MIN_REVERSAL_PERIOD_S,
    ConstantMotion,
    DiscConfig,
    FlightMotion,
    QuadcopterMotion,
    RateTableMotion,
    ReplayMotion,
    RigConfig,
    Scene,
    SensorConfig,
    SinesMotion,
    StaticMotion,
    TemperatureConfig,
    check_replay_span,
)

_MOTIONS = {m.kind: m for m in (StaticMotion(), ConstantMotion(), SinesMotion(), QuadcopterMotion(), FlightMotion(),
                                RateTableMotion(), ReplayMotion())}


@dataclass(frozen=True)
class _SceneFile:
    """The top level of a scene file (docs/scenes.md); the tables are read once the rig is known."""

    duration_s: float = like(Scene, "duration_s")
    seed: int = like(Scene, "seed", 0)
    description: str = ""
    rig: dict = setting(default_factory=dict)
    disc: dict = setting(default_factory=dict)
    sensor: dict = setting(default_factory=dict)
    temperature: dict = setting(default_factory=dict)
    motion: dict = setting(default_factory=dict)


@dataclass(frozen=True)
class _PerAxis:
    """[<table>.x], [<table>.y], [<table>.z]: one table per disc (missing ones empty)."""

    x: dict = setting(default_factory=dict)
    y: dict = setting(default_factory=dict)
    z: dict = setting(default_factory=dict)


@dataclass(frozen=True)
class _OneRate:
    """`disc_rate_rad_s`: the same rate for every disc (instead of `disc_rates_rad_s`)."""

    disc_rate_rad_s: float = 100.0


@dataclass(frozen=True)
class _Kind:
    kind: str = setting("static", choices=tuple(_MOTIONS))


@dataclass(frozen=True)
class _ReplayTable:
    """[motion] of kind "replay": the file's own keys (the rest of ReplayMotion comes from the file)."""

    file: str = setting()
    kind: str = "replay"
    axes: str = setting("FLU", choices=("FLU", "FRD"))
    start_s: float = setting(0.0, ge=0)


def read_scene_toml(path) -> dict:
    """The parsed TOML of a scene file; SceneError naming the file if it cannot be read."""
    return read_toml(path, SceneError, "scene")


def load_scene(path) -> Scene:
    """Read and validate a scene file; raise SceneError naming the file and the key."""
    return scene_from_dict(read_scene_toml(path), str(path), Path(path).resolve().parent)


def scene_from_dict(data: dict, file: str, base_dir: Path) -> Scene:
    """Build a Scene from parsed TOML content (file names the source in messages)."""
    top = Where(file, error=SceneError)
    f = read_config(_SceneFile, data, top)
    rig = _read_rig(f.rig, top.sub("rig"))
    discs = _read_discs(f.disc, top.sub("disc"), rig)
    sensors = _read_sensors(f.sensor, top.sub("sensor"), rig)
    temperature = _read_temperature(f.temperature, top.sub("temperature"))
    motion = _read_motion(f.motion, top.sub("motion"), base_dir)
    check_replay_span(file, motion, f.duration_s)
    return Scene(path=file, duration_s=f.duration_s, seed=f.seed, rig=rig, motion=motion,
                 discs=discs, sensors=sensors, temperature=temperature, description=f.description)


def _read_rig(t: dict, where: Where) -> RigConfig:
    t = dict(t)
    rates_key = "disc_rates_rad_s"
    if "disc_rate_rad_s" in t:
        if "disc_rates_rad_s" in t:
            raise where.fail("disc_rates_rad_s", "give either disc_rate_rad_s or disc_rates_rad_s, not both")
        t["disc_rates_rad_s"] = read_field(_OneRate, "disc_rate_rad_s", t, where)
        del t["disc_rate_rad_s"]
        rates_key = "disc_rate_rad_s"
    rig = read_config(RigConfig, t, where)
    rates = rig.disc_rates_rad_s
    if 0.0 < rig.spin_reversal_period_s < MIN_REVERSAL_PERIOD_S:
        raise where.fail("spin_reversal_period_s", f"must be 0 (off) or at least {MIN_REVERSAL_PERIOD_S:g} s, "
                                                   f"got {rig.spin_reversal_period_s:g}")
    if any(abs(r) > rig.max_rate_rad_s for r in rates):
        raise where.fail(rates_key, f"|rate| must not exceed max_rate_rad_s = {rig.max_rate_rad_s:g}")
    if rig.quarter_turn:
        if rates[0] == 0.0:
            raise where.fail(rates_key, "quarter-turn sampling needs the disc about X (the reference) to spin")
        if rig.encoder_cpr % 4:
            raise where.fail("encoder_cpr", f"quarter-turn sampling needs a multiple of 4, got {rig.encoder_cpr}")
    return rig


def _per_axis(t: dict, where: Where) -> list[tuple[dict, Where]]:
    """The [<t>.x], [<t>.y], [<t>.z] tables (missing ones empty); any other sub-key is unknown."""
    axes = read_config(_PerAxis, t, where)
    return [(getattr(axes, axis), where.sub(axis)) for axis in AXES]


def _read_discs(t: dict, where: Where, rig: RigConfig) -> tuple[DiscConfig, DiscConfig, DiscConfig]:
    out = []
    for i, (s, w) in enumerate(_per_axis(t, where)):
        out.append(read_config(DiscConfig, s, w, defaults={
            "radius_m": rig.radius_m[i], "centre_m": rig.centre_m[i], "encoder_offset_rad": rig.encoder_offset_rad[i],
            "spin_up_tau_s": rig.spin_up_tau_s}))
    return tuple(out)


def _read_sensors(t: dict, where: Where, rig: RigConfig) -> tuple[SensorConfig, SensorConfig, SensorConfig]:
    out = []
    for s, w in _per_axis(t, where):
        if "noise_var_m2_s4" in s and "noise_density_m_s2_rthz" in s:
            raise w.fail("noise_density_m_s2_rthz", "give either noise_var_m2_s4 or noise_density_m_s2_rthz, not both")
        sensor = read_config(SensorConfig, s, w)
        density = sensor.noise_density_m_s2_rthz
        if density > 0.0 and rig.quarter_turn:
            raise w.fail("noise_density_m_s2_rthz",
                         "needs a numeric sampling rate; with quarter-turn sampling give noise_var_m2_s4")
        if density > 0.0:
            sensor = dataclasses.replace(sensor, noise_var_m2_s4=density * density * rig.odr_hz / 2.0)
        out.append(sensor)
    return tuple(out)


def _read_temperature(t: dict, where: Where) -> TemperatureConfig:
    start = read_field(TemperatureConfig, "start_degc", t, where)
    temp = read_config(TemperatureConfig, t, where, defaults={"end_degc": start})
    if temp.end_degc != temp.start_degc and temp.ramp_s == 0.0:
        raise where.fail("ramp_s", "must be > 0 when end_degc differs from start_degc")
    return temp


def _read_motion(t: dict, where: Where, base_dir: Path):
    kind = read_field(_Kind, "kind", t, where)
    if kind == "replay":
        return _read_replay(t, where, base_dir)
    values = read_config(type(_MOTIONS[kind]), t, where)
    if isinstance(values, FlightMotion):
        for key in ("accel_corner_hz", "rate_corner_hz"):
            if not 0 < getattr(values, key) < values.max_freq_hz <= 1000.0:
                raise where.fail(key, f"need 0 < {key} < max_freq_hz <= 1000")
        if not 0 < values.vibration_low_hz < values.max_freq_hz:
            raise where.fail("vibration_low_hz", "need 0 < vibration_low_hz < max_freq_hz")
    return values


def _read_replay(t: dict, where: Where, base_dir: Path) -> ReplayMotion:
    r = read_config(_ReplayTable, t, where)
    path = (base_dir / r.file).resolve()
    if not path.is_file():
        raise where.fail("file", f"no such file: {path}")
    try:
        t_s, _, _ = read_replay_csv(path)
    except ValueError as e:
        raise where.fail("file", f"{path}: {e}") from None
    span = float(t_s[-1] - t_s[0]) - r.start_s
    if span <= 0.0:
        raise where.fail("start_s", f"must be less than the file's length {float(t_s[-1] - t_s[0]):g} s")
    return ReplayMotion(file=r.file, path=str(path), axes=r.axes, start_s=r.start_s, span_s=span)
