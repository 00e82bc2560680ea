"""Helpers for the estimator tests: simulated scenes (cached per process), runs, truth lookup."""
from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from estimator import Estimates, make_estimator
from mock_hw.model import Simulator, load_scene
from rigcore.batch import SampleBatch

SCENES = Path(__file__).resolve().parent.parent / "scenes"


@functools.lru_cache(maxsize=8)
def simulate(name: str, duration_s: float | None = None, reversal_s: float | None = None):
    """(rig_info, SimBlock) of a shipped scene, optionally shortened or with another reversal period."""
    scene = load_scene(SCENES / f"{name}.toml")
    if duration_s is not None:
        scene = scene.with_overrides(duration_s=duration_s)
    if reversal_s is not None:
        scene = dataclasses.replace(scene, rig=dataclasses.replace(scene.rig, spin_reversal_period_s=reversal_s))
    sim = Simulator(scene)
    return sim.rig_info(), sim.next_until(scene.duration_s)


def fixed_batch(block) -> SampleBatch:
    """The strapdown input: the fixed accelerometers as the batch's accel columns."""
    s = block.samples
    return SampleBatch(s.t_s, block.fixed_accel_m_s2, s.angle_rad, s.disc_rate_rad_s, s.seq)


def run(method: str, rig, batch: SampleBatch, **params) -> Estimates:
    est = make_estimator(method, rig, **params)
    return Estimates.concat([est.update(batch), est.finish()])


def run_chunked(method: str, rig, batch: SampleBatch, sizes, rest: int | None = None, **params) -> Estimates:
    """The same run fed in chunks of the given sizes, then of `rest` rows (None: cycle `sizes`)."""
    est = make_estimator(method, rig, **params)
    parts, i, k = [], 0, 0
    while i < len(batch):
        n = int(sizes[k % len(sizes)]) if rest is None or k < len(sizes) else rest
        parts.append(est.update(batch.slice(i, min(len(batch), i + n))))
        i += n
        k += 1
    parts.append(est.finish())
    return Estimates.concat(parts)


def truth_at(block, t_s):
    """(accel (M, 3), omega (M, 3)) truth interpolated at the estimate times."""
    tt = block.samples.t_s
    a = np.stack([np.interp(t_s, tt, block.truth_accel_m_s2[:, k]) for k in range(3)], axis=1)
    w = np.stack([np.interp(t_s, tt, block.truth_omega_rad_s[:, k]) for k in range(3)], axis=1)
    return a, w


def steady_since(block, t_s, hold_s: float, ahead_s: float) -> np.ndarray:
    """True where the true body rate has not changed over [t - hold_s, t + ahead_s]."""
    tt, om = block.samples.t_s, block.truth_omega_rad_s
    changes = tt[1:][np.any(np.diff(om, axis=0) != 0.0, axis=1)]
    return np.searchsorted(changes, t_s - hold_s, side="right") == np.searchsorted(changes, t_s + ahead_s,
                                                                                   side="right")


def simulate_modified(name: str, duration_s: float, rig: dict | None = None, sensors: dict | None = None,
                      discs: dict | None = None, motion: dict | None = None):
    """(rig_info, SimBlock) of a shipped scene with some [rig] and [motion] keys and every sensor's and
    disc's keys replaced."""
    scene = load_scene(SCENES / f"{name}.toml").with_overrides(duration_s=duration_s)
    if motion:
        scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **motion))
    if discs:
        scene = dataclasses.replace(scene, discs=tuple(dataclasses.replace(d, **discs) for d in scene.discs))
    if rig:
        scene = dataclasses.replace(scene, rig=dataclasses.replace(scene.rig, **rig))
    if sensors:
        scene = dataclasses.replace(scene, sensors=tuple(dataclasses.replace(s, **sensors) for s in scene.sensors))
    sim = Simulator(scene)
    return sim.rig_info(), sim.next_until(scene.duration_s)
