"""`load_scene`: read a scene TOML file into a `Scene`, strictly (unknown keys and wrong types
are errors naming the file and the key). The format is documented in docs/scenes.md."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from rigcore.constants import AXES
from rigcore.errors import SceneError
from rigcore.tomlfile import read_toml

from .replay import read_replay_csv
from .scene import (
    MAX_DURATION_S,
    MAX_ODR_HZ,
    MIN_REVERSAL_PERIOD_S,
    QUARTER_TURN,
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


def _show(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "a table"
    return repr(v)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Table:
    """One TOML table being read: typed getters that remember which keys were used."""

    used: set[str]

    def __init__(self, file: str, name: str, data: dict):
        self.file, self.name, self.data, self.used = file, name, data, set()

    def error(self, key: str, what: str) -> SceneError:
        where = f"[{self.name}] {key}" if self.name else key
        return SceneError(f"{self.file}: {where}: {what}")

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str):
        self.used.add(key)
        return self.data[key]

    def number(self, key: str, default: float | None = None, *, minimum: float | None = None,
               positive: bool = False, below: float | None = None, maximum: float | None = None) -> float:
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing (required)")
            return float(default)
        v = self._get(key)
        if not _is_number(v):
            raise self.error(key, f"expected a number, got {_show(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"expected a finite number, got {v}")
        self._check_range(key, v, minimum, positive, below)
        if maximum is not None and v > maximum:
            raise self.error(key, f"must be <= {maximum:.4g}, got {v:g}")
        return v

    def _check_range(self, key, v, minimum, positive, below) -> None:
        if positive and not v > 0:
            raise self.error(key, f"must be > 0, got {v:g}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum:g}, got {v:g}")
        if below is not None and not v < below:
            raise self.error(key, f"must be < {below:g}, got {v:g}")

    def integer(self, key: str, default: int, *, minimum: int | None = None) -> int:
        if key not in self.data:
            return default
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {_show(v)}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v}")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        if key not in self.data:
            return default
        v = self._get(key)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {_show(v)}")
        return v

    def string(self, key: str, default: str | None, choices: tuple[str, ...] | None = None) -> str:
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing (required)")
            return default
        v = self._get(key)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {_show(v)}")
        return v

    def vec3(self, key: str, default, **rng) -> tuple[float, float, float]:
        if key not in self.data:
            return tuple(float(x) for x in default)
        v = self._get(key)
        if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v)):
            raise self.error(key, f"expected a list of 3 numbers, got {_show(v)}")
        out = tuple(float(x) for x in v)
        for x in out:
            if not math.isfinite(x):
                raise self.error(key, f"expected finite numbers, got {_show(v)}")
            self._check_range(key, x, rng.get("minimum"), rng.get("positive", False), rng.get("below"))
        return out

    def per_disc(self, key: str, default, **rng) -> tuple[float, float, float]:
        """A number (the same for all three discs) or a list [x, y, z]."""
        if key in self.data and _is_number(self.data[key]):
            v = self.number(key, **rng)
            return (v, v, v)
        if key in self.data and not isinstance(self.data[key], list):
            raise self.error(key, f"expected a number or a list of 3 numbers, got {_show(self.data[key])}")
        return self.vec3(key, default, **rng)

    def table(self, key: str) -> "_Table":
        name = f"{self.name}.{key}" if self.name else key
        if key not in self.data:
            return _Table(self.file, name, {})
        v = self._get(key)
        if not isinstance(v, dict):
            raise self.error(key, f"expected a table, got {_show(v)}")
        return _Table(self.file, name, v)

    def finish(self) -> None:
        """Any key not read by now is unknown."""
        for key in self.data:
            if key not in self.used:
                raise self.error(key, "unknown key")


def read_scene_toml(path) -> dict:
    """The parsed TOML of a scene file; SceneError naming the file if it cannot be read."""
    return read_toml(path, SceneError, "scene")


def load_scene(path) -> Scene:
    """Read and validate a scene file; raise SceneError naming the file and the key."""
    return scene_from_dict(read_scene_toml(path), str(path), Path(path).resolve().parent)


def scene_from_dict(data: dict, file: str, base_dir: Path) -> Scene:
    """Build a Scene from parsed TOML content (file names the source in messages)."""
    top = _Table(file, "", data)
    duration_s = top.number("duration_s", positive=True, maximum=MAX_DURATION_S)
    seed = top.integer("seed", 0, minimum=0)
    description = top.string("description", "")
    rig = _read_rig(top.table("rig"))
    discs = _read_discs(top.table("disc"), rig)
    sensors = _read_sensors(top.table("sensor"), rig)
    temperature = _read_temperature(top.table("temperature"))
    motion = _read_motion(top.table("motion"), base_dir)
    top.finish()
    check_replay_span(file, motion, duration_s)
    return Scene(path=file, duration_s=duration_s, seed=seed, rig=rig, motion=motion,
                 discs=discs, sensors=sensors, temperature=temperature, description=description)


def _read_rig(t: _Table) -> RigConfig:
    d = RigConfig()
    if t.has("disc_rate_rad_s") and t.has("disc_rates_rad_s"):
        raise t.error("disc_rates_rad_s", "give either disc_rate_rad_s or disc_rates_rad_s, not both")
    if t.has("disc_rates_rad_s"):
        rates = t.vec3("disc_rates_rad_s", d.disc_rates_rad_s)
        rates_key = "disc_rates_rad_s"
    else:
        r = t.number("disc_rate_rad_s", d.disc_rates_rad_s[0])
        rates, rates_key = (r, r, r), "disc_rate_rad_s"
    sampling = d.sampling
    if t.has("sampling"):
        v = t.data["sampling"]
        if isinstance(v, str):
            sampling = t.string("sampling", None, choices=(QUARTER_TURN,))
        elif _is_number(v):
            sampling = t.number("sampling", positive=True, maximum=MAX_ODR_HZ)
        else:
            raise t.error("sampling", f'expected a number (samples/s) or "{QUARTER_TURN}", got {_show(v)}')
    centre = d.centre_m
    if t.has("centre_m"):
        v = t._get("centre_m")
        if not (isinstance(v, list) and len(v) == 3 and all(
                isinstance(c, list) and len(c) == 3 and all(_is_number(x) for x in c) for c in v)):
            raise t.error("centre_m", f"expected 3 lists of 3 numbers (x, y, z per disc), got {_show(v)}")
        centre = tuple(tuple(float(x) for x in c) for c in v)
    rig = RigConfig(
        serial_number=t.string("serial_number", d.serial_number),
        sampling=sampling,
        disc_rates_rad_s=rates,
        radius_m=t.per_disc("radius_m", d.radius_m, positive=True),
        centre_m=centre,
        encoder_offset_rad=t.per_disc("encoder_offset_rad", d.encoder_offset_rad),
        encoder_cpr=t.integer("encoder_cpr", d.encoder_cpr, minimum=1),
        encoder_quantise=t.boolean("encoder_quantise", d.encoder_quantise),
        accel_lsb_m_s2=t.number("accel_lsb_m_s2", d.accel_lsb_m_s2, positive=True),
        accel_full_scale_m_s2=t.number("accel_full_scale_m_s2", d.accel_full_scale_m_s2, positive=True),
        max_rate_rad_s=t.number("max_rate_rad_s", d.max_rate_rad_s, positive=True),
        spin_up_tau_s=t.number("spin_up_tau_s", d.spin_up_tau_s, minimum=0.0),
        spin_reversal_period_s=t.number("spin_reversal_period_s", d.spin_reversal_period_s, minimum=0.0),
        start_from_rest=t.boolean("start_from_rest", d.start_from_rest),
    )
    t.finish()
    if 0.0 < rig.spin_reversal_period_s < MIN_REVERSAL_PERIOD_S:
        raise t.error("spin_reversal_period_s", f"must be 0 (off) or at least {MIN_REVERSAL_PERIOD_S:g} s, "
                                                f"got {rig.spin_reversal_period_s:g}")
    if any(abs(r) > rig.max_rate_rad_s for r in rates):
        raise t.error(rates_key, f"|rate| must not exceed max_rate_rad_s = {rig.max_rate_rad_s:g}")
    if rig.quarter_turn:
        if rates[0] == 0.0:
            raise t.error(rates_key, "quarter-turn sampling needs the disc about X (the reference) to spin")
        if rig.encoder_cpr % 4:
            raise t.error("encoder_cpr", f"quarter-turn sampling needs a multiple of 4, got {rig.encoder_cpr}")
    return rig


def _subtables(t: _Table) -> list[_Table]:
    """The [<t>.x], [<t>.y], [<t>.z] tables (missing ones empty); any other sub-key is unknown."""
    subs = [t.table(axis) for axis in AXES]
    t.finish()
    return subs


def _read_discs(t: _Table, rig: RigConfig) -> tuple[DiscConfig, DiscConfig, DiscConfig]:
    out = []
    for i, s in enumerate(_subtables(t)):
        out.append(DiscConfig(
            radius_m=s.number("radius_m", rig.radius_m[i], positive=True),
            centre_m=s.vec3("centre_m", rig.centre_m[i]),
            encoder_offset_rad=s.number("encoder_offset_rad", rig.encoder_offset_rad[i]),
            initial_angle_rad=s.number("initial_angle_rad", 0.0),
            spin_up_tau_s=s.number("spin_up_tau_s", rig.spin_up_tau_s, minimum=0.0),
            ripple_fraction=s.number("ripple_fraction", 0.0, minimum=0.0, below=1.0),
            ripple_freq_hz=s.number("ripple_freq_hz", 0.0, minimum=0.0),
            ripple_phase_rad=s.number("ripple_phase_rad", 0.0),
        ))
        s.finish()
    return tuple(out)


def _read_sensors(t: _Table, rig: RigConfig) -> tuple[SensorConfig, SensorConfig, SensorConfig]:
    out = []
    for s in _subtables(t):
        nonneg = dict(minimum=0.0)
        if s.has("noise_var_m2_s4") and s.has("noise_density_m_s2_rthz"):
            raise s.error("noise_density_m_s2_rthz", "give either noise_var_m2_s4 or noise_density_m_s2_rthz, not both")
        density = s.number("noise_density_m_s2_rthz", 0.0, **nonneg)
        if density > 0.0 and rig.quarter_turn:
            raise s.error("noise_density_m_s2_rthz",
                          "needs a numeric sampling rate; with quarter-turn sampling give noise_var_m2_s4")
        var = s.number("noise_var_m2_s4", 0.0, **nonneg)
        if density > 0.0:
            var = density * density * rig.odr_hz / 2.0
        out.append(SensorConfig(
            bias_m_s2=s.number("bias_m_s2", 0.0),
            drift_m_s3=s.number("drift_m_s3", 0.0),
            bias_walk_m_s2_rts=s.number("bias_walk_m_s2_rts", 0.0, **nonneg),
            noise_var_m2_s4=var,
            noise_density_m_s2_rthz=density,
            scale_error=s.number("scale_error", 0.0, minimum=-0.5, below=0.5),
            cross_tangential=s.number("cross_tangential", 0.0),
            cross_normal=s.number("cross_normal", 0.0),
            lsb_m_s2=s.number("lsb_m_s2", 0.0, **nonneg),
            full_scale_m_s2=s.number("full_scale_m_s2", 0.0, **nonneg),
            jitter_s=s.number("jitter_s", 0.0, **nonneg),
            temp_coeff_m_s2_degc=s.number("temp_coeff_m_s2_degc", 0.0),
        ))
        s.finish()
    return tuple(out)


def _read_temperature(t: _Table) -> TemperatureConfig:
    start = t.number("start_degc", 25.0)
    temp = TemperatureConfig(start_degc=start, end_degc=t.number("end_degc", start),
                             ramp_s=t.number("ramp_s", 0.0, minimum=0.0))
    t.finish()
    if temp.end_degc != temp.start_degc and temp.ramp_s == 0.0:
        raise t.error("ramp_s", "must be > 0 when end_degc differs from start_degc")
    return temp


def _read_motion(t: _Table, base_dir: Path):
    kind = t.string("kind", "static", choices=tuple(_MOTIONS))
    if kind == "replay":
        return _read_replay(t, base_dir)
    if kind == "rate-table":
        return _read_rate_table(t)
    proto = _MOTIONS[kind]
    values = {}
    for f in dataclasses.fields(proto):
        if f.name == "kind":
            continue
        default = getattr(proto, f.name)
        if isinstance(default, tuple):
            values[f.name] = t.vec3(f.name, default)
        elif isinstance(default, int):
            values[f.name] = t.integer(f.name, default, minimum=0 if f.name.startswith("gust") else 1)
        else:
            nonneg = kind in ("quadcopter", "flight") or f.name.endswith("_freq_hz")
            values[f.name] = t.number(f.name, default, minimum=0.0 if nonneg else None)
    if kind == "sines":
        for key in ("accel_freq_hz", "omega_freq_hz"):
            if any(x < 0 for x in values[key]):
                raise t.error(key, "frequencies must be >= 0")
    if kind == "flight":
        if any(x < 0 for x in values["accel_rms_m_s2"] + values["rate_rms_rad_s"]):
            raise t.error("accel_rms_m_s2" if min(values["accel_rms_m_s2"]) < 0 else "rate_rms_rad_s",
                          "RMS values must be >= 0")
        for key in ("accel_corner_hz", "rate_corner_hz"):
            if not 0 < values[key] < values["max_freq_hz"] <= 1000.0:
                raise t.error(key, f"need 0 < {key} < max_freq_hz <= 1000")
        if not 0 < values["vibration_low_hz"] < values["max_freq_hz"]:
            raise t.error("vibration_low_hz", "need 0 < vibration_low_hz < max_freq_hz")
        if values["components"] > 2000:
            raise t.error("components", f"at most 2000, got {values['components']}")
    if kind == "quadcopter":
        for key in ("path_freq_hz", "gust_freq_hz"):
            if values[key] <= 0:
                raise t.error(key, f"must be > 0, got {values[key]:g}")
    t.finish()
    return type(proto)(**values)


def _read_rate_table(t: _Table) -> RateTableMotion:
    d = RateTableMotion()
    steps = d.steps_rad_s
    if t.has("steps_rad_s"):
        v = t._get("steps_rad_s")
        if not (isinstance(v, list) and v and all(_is_number(x) for x in v)):
            raise t.error("steps_rad_s", f"expected a non-empty list of numbers, got {_show(v)}")
        steps = tuple(float(x) for x in v)
    axes = t.string("axes", d.axes)
    if not axes or any(a not in AXES for a in axes):
        raise t.error("axes", f'expected letters from "xyz", e.g. "xyz" or "zx", got {_show(axes)}')
    cfg = RateTableMotion(steps_rad_s=steps, axes=axes, step_s=t.number("step_s", d.step_s, positive=True),
                          transition_s=t.number("transition_s", d.transition_s, positive=True),
                          roll_deg=t.number("roll_deg", 0.0), pitch_deg=t.number("pitch_deg", 0.0),
                          yaw_deg=t.number("yaw_deg", 0.0))
    t.finish()
    return cfg


def _read_replay(t: _Table, base_dir: Path) -> ReplayMotion:
    file = t.string("file", None)
    axes = t.string("axes", "FLU", choices=("FLU", "FRD"))
    start_s = t.number("start_s", 0.0, minimum=0.0)
    t.finish()
    path = (base_dir / file).resolve()
    if not path.is_file():
        raise t.error("file", f"no such file: {path}")
    try:
        t_s, _, _ = read_replay_csv(path)
    except ValueError as e:
        raise t.error("file", f"{path}: {e}") from None
    span = float(t_s[-1] - t_s[0]) - start_s
    if span <= 0.0:
        raise t.error("start_s", f"must be less than the file's length {float(t_s[-1] - t_s[0]):g} s")
    return ReplayMotion(file=file, path=str(path), axes=axes, start_s=start_s, span_s=span)
