"""Scenes for benchmarks and sweeps, built in memory from the shipped scenes/*.toml with
overrides, and simulated whole: the rig's samples, the fixed (strapdown) twins and the truth.

The step test runs a scene twice with the same noise draws, once as it is and once with a
1 m/s^2 step added to its motion's specific force: the difference of a method's estimates is
its response to the step alone, with the tuning that scene's own data give a self-tuned method.
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mock_hw.model import Scene, Simulator
from mock_hw.model.motion import Motion, MotionState
from mock_hw.model.scene_loader import scene_from_dict
from mock_hw.model.sources import make_motion
from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"
STEP_M_S2 = 1.0
STEP_AT_S = 5.0
"""The step test: STEP_M_S2 more specific force on every body axis from STEP_AT_S, after every
method's warm-up (kalman estimates its noise and tunes on the first 3 s) and the longest window of
the benchmark (16 turns)."""
STEP_AFTER_S = 4.0
"""The step test's runs end this long after the step."""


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


def simulate(name: str, scene: Scene, motion: Motion | None = None) -> SimRun:
    """Run the whole scene through the rig model (with `motion` in place of the scene's own)."""
    sim = Simulator(scene, motion=motion)
    block = sim.next_until(scene.duration_s)
    return SimRun(name, scene, sim.rig_info(), block.samples, block.fixed_accel_m_s2,
                  motion or make_motion(scene.motion, scene.seed))


class StepAdded(Motion):
    """A motion with `step_m_s2` more specific force on every body axis from `at_s` on."""

    def __init__(self, base: Motion, at_s: float, step_m_s2: float = STEP_M_S2):
        self.base, self.at_s, self.step_m_s2 = base, at_s, step_m_s2

    def _add(self, state: MotionState, t_s: np.ndarray) -> MotionState:
        step = self.step_m_s2 * (np.atleast_1d(t_s) >= self.at_s)
        return MotionState(state.f0 + step[None, :], state.omega, state.alpha)

    def at(self, t_s):
        return self._add(self.base.at(t_s), t_s)

    def on_grid(self, first, n, rate_hz):
        return self._add(self.base.on_grid(first, n, rate_hz), (first + np.arange(n)) / rate_hz)


@dataclass(frozen=True)
class StepTest:
    """A scene's first at_s + STEP_AFTER_S seconds as they are (`background`) and with the step
    added to the motion (`stepped`): the same samples but for the step."""

    background: SimRun
    stepped: SimRun
    at_s: float

    @property
    def duration_s(self) -> float:
        return self.background.duration_s


def step_test(name: str, scene: Scene, at_s: float = STEP_AT_S) -> StepTest:
    """The step test on `scene` (its length cut to at_s + STEP_AFTER_S)."""
    scene = scene.with_overrides(duration_s=at_s + STEP_AFTER_S)
    base = make_motion(scene.motion, scene.seed)
    return StepTest(simulate(name, scene, base), simulate(f"{name}+step", scene, StepAdded(base, at_s)), at_s)


def standard_step_test(sampling) -> StepTest:
    """The step test on white-noise-4k (level, at rest, white noise) with the given sampling."""
    return step_test("white-noise-4k", build_scene("white-noise-4k", {"rig": {"sampling": sampling}}))


def turn_s(run: SimRun) -> float:
    """Length of one turn of the slowest spinning disc at its initial rate."""
    rates = [abs(r) for r in run.scene.rig.disc_rates_rad_s if r != 0.0]
    return 2.0 * math.pi / min(rates)


def samples_per_s(run: SimRun) -> float:
    """Mean sample rate of the run (quarter-turn sampling: four a turn of the reference disc)."""
    if run.rig.odr_hz > 0:
        return run.rig.odr_hz
    return 4.0 / turn_s(run)
