"""Scenes for benchmarks and sweeps, built in memory from the shipped scenes/*.toml with
overrides, and simulated whole: the rig's samples, the fixed (strapdown) twins and the truth.

The step scene (a 1 m/s^2 step of the specific force on every body axis, noise-free) is a
replay of a CSV written to a temporary folder: the model's replay spline through knots one
sample period (0.25 ms) apart makes the step sharp to within about a millisecond.
"""
from __future__ import annotations

import copy
import math
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mock_hw.model import Scene, Simulator
from mock_hw.model.scene_loader import scene_from_dict
from mock_hw.model.sources import make_motion
from rigcore.batch import SampleBatch
from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"
STEP_M_S2 = 1.0
STEP_AT_S = 1.5
"""The step scene: specific force (0, 0, g) until STEP_AT_S (longer than the longest window of the
benchmark, 16 turns), then STEP_M_S2 more on every axis."""
STEP_KNOT_S = 2.5e-4
STEP_DURATION_S = STEP_AT_S + 4.0


def merge(base: dict, overrides: dict) -> dict:
    """A deep copy of `base` with `overrides` merged in (tables recursively, other values replaced,
    None removes the key)."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def scene_toml(name: str) -> dict:
    """The parsed content of scenes/<name>.toml."""
    with open(SCENES_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def build_scene(name: str, *overrides: dict | None, motion: dict | None = None) -> Scene:
    """scenes/<name>.toml with each of `overrides` merged in turn; `motion` replaces [motion] whole."""
    data = scene_toml(name)
    for o in overrides:
        data = merge(data, o or {})
    if motion is not None:
        data["motion"] = dict(motion)
    return scene_from_dict(data, str(SCENES_DIR / f"{name}.toml"), SCENES_DIR)


def noise_var_m2_s4(scene: Scene) -> np.ndarray:
    """(3,) white-noise variance per sample of each disc's accelerometer."""
    return np.array([s.noise_var_m2_s4 for s in scene.sensors])


@dataclass(frozen=True)
class SimRun:
    """A whole simulated scene: what the rig measured, the fixed twins, and the truth."""

    name: str
    scene: Scene
    rig: RigInfo
    samples: SampleBatch
    fixed_accel_m_s2: np.ndarray
    motion: object
    """The scene's motion source: `motion.at(t).f0` is the true specific force at any time."""

    @property
    def duration_s(self) -> float:
        return self.scene.duration_s

    @property
    def fixed_samples(self) -> SampleBatch:
        """The batch with the fixed twins' readings in place of the disc readings (for strapdown)."""
        s = self.samples
        return SampleBatch(s.t_s, self.fixed_accel_m_s2, s.angle_rad, s.disc_rate_rad_s, s.seq)

    def truth_accel_m_s2(self, t_s: np.ndarray) -> np.ndarray:
        """(M, 3) true body specific force at the times t_s."""
        return np.ascontiguousarray(self.motion.at(np.asarray(t_s, float)).f0.T)

    def keep_rows(self, mask: np.ndarray) -> "SimRun":
        """The same run with only the rows where `mask` is true (lost samples leave seq gaps)."""
        s = self.samples
        batch = SampleBatch(s.t_s[mask], s.accel_m_s2[mask], s.angle_rad[mask], s.disc_rate_rad_s[mask],
                            s.seq[mask])
        return SimRun(self.name, self.scene, self.rig, batch, self.fixed_accel_m_s2[mask], self.motion)


def simulate(name: str, scene: Scene) -> SimRun:
    """Run the whole scene through the rig model."""
    sim = Simulator(scene)
    block = sim.next_until(scene.duration_s)
    return SimRun(name, scene, sim.rig_info(), block.samples, block.fixed_accel_m_s2,
                  make_motion(scene.motion, scene.seed))


def step_run(sampling, duration_s: float = STEP_DURATION_S) -> SimRun:
    """The noise-free 1 m/s^2 step scene (white-noise-4k's rig, noise off) with the given sampling."""
    g = STANDARD_GRAVITY_M_S2
    t = np.arange(0.0, duration_s + 2 * STEP_KNOT_S, STEP_KNOT_S)
    after = (t >= STEP_AT_S).astype(float) * STEP_M_S2
    rows = np.column_stack([t, after, -after, -(g + after), np.zeros((len(t), 3))])  # FRD columns
    quiet = {axis: {"noise_var_m2_s4": 0.0} for axis in "xyz"}
    name = "step-" + ("quarter-turn" if sampling == "quarter-turn" else f"{float(sampling):g}")
    with tempfile.TemporaryDirectory(prefix="rig-bench-step-") as tmp:
        csv = Path(tmp) / "step.csv"
        np.savetxt(csv, rows, delimiter=",", header="t_s,ax,ay,az,gx,gy,gz", comments="", fmt="%.9g")
        scene = build_scene("white-noise-4k", {"duration_s": duration_s, "rig": {"sampling": sampling},
                                               "sensor": quiet,
                                               "description": f"{STEP_M_S2:g} m/s^2 step at {STEP_AT_S:g} s"},
                            motion={"kind": "replay", "file": str(csv), "axes": "FRD"})
        return simulate(name, scene)


def turn_s(run: SimRun) -> float:
    """Length of one turn of the slowest spinning disc at its initial rate."""
    rates = [abs(r) for r in run.scene.rig.disc_rates_rad_s if r != 0.0]
    return 2.0 * math.pi / min(rates)


def samples_per_s(run: SimRun) -> float:
    """Mean sample rate of the run (quarter-turn sampling: four a turn of the reference disc)."""
    if run.rig.odr_hz > 0:
        return run.rig.odr_hz
    return 4.0 / turn_s(run)
