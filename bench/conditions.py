"""The conditions a stability sweep varies, one at a time, on a base scene: white-noise-4k (level,
at rest, 100 rad/s, r = 5 mm, sigma^2 = 0.01 (m/s^2)^2) with an 8 g full scale that clips.

Each condition builds the simulated run for one value; values are ordered from benign to severe,
and `baseline` (if not None) is the benign reference the floor is measured at.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.constants import STANDARD_GRAVITY_M_S2

from .scenes import SimRun, build_scene, simulate

BASE_SCENE = "white-noise-4k"
FULL_SCALE_M_S2 = 8 * STANDARD_GRAVITY_M_S2
DISC_RATE_RAD_S = 100.0
RADIUS_M = 0.005
BASE_NOISE_VAR = 0.01
DISC_HZ = DISC_RATE_RAD_S / (2 * math.pi)
DROP_SEED = 99


def _sensors(**keys) -> dict:
    return {"sensor": {axis: dict(keys) for axis in "xyz"}}


def _discs(**keys) -> dict:
    return {"disc": {axis: dict(keys) for axis in "xyz"}}


@dataclass(frozen=True)
class Condition:
    """One swept condition."""

    name: str
    title: str
    unit: str
    values: tuple
    overrides: Callable[[float], dict] = field(repr=False)
    """Scene overrides (merged into the base) for a value."""
    baseline: float | None = None
    """Benign reference value (the floor is measured there); None: the first of `values`."""
    motion: Callable[[float], dict] | None = field(default=None, repr=False)
    rows: Callable[[SimRun, float], SimRun] | None = field(default=None, repr=False)
    """Post-processing of the simulated rows (lost samples)."""
    log_x: bool = True
    normalised: bool = False
    """Score the error in units of the Cramer-Rao bound (the noise sweep: the raw error just
    follows the noise)."""

    @property
    def points(self) -> tuple:
        """The baseline (if any) then the swept values."""
        return ((self.baseline,) if self.baseline is not None else ()) + tuple(self.values)

    def run(self, value, sampling, duration_s: float, seed: int = 5) -> SimRun:
        base = {"duration_s": duration_s, "seed": seed, "rig": {"sampling": sampling,
                "accel_full_scale_m_s2": FULL_SCALE_M_S2}}
        base.update(_sensors(full_scale_m_s2=FULL_SCALE_M_S2, noise_var_m2_s4=BASE_NOISE_VAR))
        scene = build_scene(BASE_SCENE, base, self.overrides(value), motion=self.motion(value) if self.motion else None)
        run = simulate(f"{self.name}={value:g}", scene)
        return self.rows(run, value) if self.rows else run


def _drop(run: SimRun, fraction: float) -> SimRun:
    """Lose each row with probability `fraction` (the seq numbers of the lost rows are missing)."""
    keep = np.random.default_rng(DROP_SEED).random(len(run.samples)) >= fraction
    return run.keep_rows(keep)


def _drop_hidden(run: SimRun, fraction: float) -> SimRun:
    """Lose rows as _drop, and renumber seq so the loss shows only in the timestamps."""
    lost = _drop(run, fraction)
    s = lost.samples
    batch = SampleBatch(s.t_s, s.accel_m_s2, s.angle_rad, s.disc_rate_rad_s, np.arange(len(s.t_s), dtype=np.int64))
    return SimRun(lost.name, lost.scene, lost.rig, batch, lost.fixed_accel_m_s2, lost.motion)


def _sines(freq_hz: float) -> dict:
    g = STANDARD_GRAVITY_M_S2
    return {"kind": "sines", "accel_offset_m_s2": [0.0, 0.0, g], "accel_amp_m_s2": [1.0, 1.0, 1.0],
            "accel_freq_hz": [freq_hz] * 3, "accel_phase_rad": [0.0, 2.1, 4.2]}


def _radius_for(ratio: float) -> dict:
    r = ratio * FULL_SCALE_M_S2 / DISC_RATE_RAD_S ** 2
    return {"rig": {"radius_m": r}}


def _body_rate(rate: float) -> dict:
    om = rate / math.sqrt(3.0)
    return {"kind": "constant", "accel_m_s2": [0.0, 0.0, STANDARD_GRAVITY_M_S2], "omega_rad_s": [om, om, om]}


def conditions(quick: bool = False) -> list[Condition]:
    """Every swept condition (`quick`: fewer values)."""
    def pick(full: tuple) -> tuple:
        """Quick: every other value, always with the most severe one."""
        if not quick:
            return full
        return tuple(full[::2]) + ((full[-1],) if len(full) % 2 == 0 else ())

    return [
        Condition("accel_freq", "vehicle acceleration frequency (1 m/s^2 sines on every axis)", "Hz",
                  pick((0.1, 0.3, 1.0, 2.0, 4.0, DISC_HZ / 2, 10.0, DISC_HZ, 2 * DISC_HZ, 50.0)),
                  overrides=lambda v: {}, motion=_sines),
        Condition("ripple", "disc speed ripple, once per revolution (fraction of the rate)", "",
                  pick((1e-5, 1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.02, 0.05)), baseline=0.0,
                  overrides=lambda v: _discs(ripple_fraction=v)),
        Condition("jitter", "sample timing jitter (RMS)", "s",
                  pick((1e-7, 1e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3)), baseline=0.0,
                  overrides=lambda v: _sensors(jitter_s=v)),
        Condition("encoder_cpr", "encoder resolution (counts per revolution, rounded to the nearest count)", "counts",
                  pick((16384, 8192, 4096, 2048, 1024, 512, 256)), baseline=65536,
                  overrides=lambda v: {"rig": {"encoder_cpr": int(v), "encoder_quantise": v != 65536}}),
        Condition("body_rate", "body rate about (1, 1, 1)/sqrt(3): cross-axis rates on every disc", "rad/s",
                  pick((0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0)), baseline=0.0,
                  overrides=lambda v: {}, motion=_body_rate),
        Condition("drift", "bias drift rate (every sensor)", "m/s^3",
                  pick((1e-4, 1e-3, 1e-2, 0.1, 0.3, 1.0, 3.0, 10.0)), baseline=0.0,
                  overrides=lambda v: _sensors(drift_m_s3=v)),
        Condition("noise", "accelerometer white-noise variance", "(m/s^2)^2",
                  pick((1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 3.0, 10.0)),
                  overrides=lambda v: _sensors(noise_var_m2_s4=v), normalised=True),
        Condition("saturation", "centripetal r w^2 against the accelerometer's full scale (8 g)", "r w^2 / FS",
                  pick((0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.1)),
                  overrides=_radius_for, log_x=False),
        Condition("drops", "lost samples (random rows; seq numbers show the gaps)", "fraction",
                  pick((1e-5, 1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.3)), baseline=0.0,
                  overrides=lambda v: {}, rows=_drop),
        Condition("hidden_drops", "lost samples (random rows; seq renumbered, only timestamps show them)",
                  "fraction", pick((1e-5, 1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.3)), baseline=0.0,
                  overrides=lambda v: {}, rows=_drop_hidden),
        Condition("disc_z_rate", "rate of the disc about Z (the others at 100 rad/s)", "rad/s",
                  pick((50.0, 30.0, 20.0, 15.0, 12.0, 10.0, 8.0, 5.0, 0.0)), baseline=100.0,
                  overrides=lambda v: {"rig": {"disc_rate_rad_s": None,
                                               "disc_rates_rad_s": [DISC_RATE_RAD_S, DISC_RATE_RAD_S, v]}},
                  log_x=False),
    ]
