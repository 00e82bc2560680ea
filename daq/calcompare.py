"""Estimates with a calibration applied against without, on simulated scenes whose rig differs
from its nominal description (true radius, scale factor and encoder phase per disc): what
`scripts/calibration_table` tabulates and the calibration tests check.

A scene's rig is calibrated the way `rig calibrate` does it (a sweep of speeds at rest, in a
tilted pose, through `record_sweep`), then the scene is run through an estimator three ways:
raw, calibrated (`apply_calibration` + `calibrated_rig_info`), and on the ideal rig (the same
scene and noise with the true values equal to the nominal ones)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from daq.calsweep import SimulatorRig, record_sweep
from estimator import Estimates, make_estimator
from estimator.calibration import (
    Calibration,
    FitLimits,
    FitResult,
    Sweep,
    apply_calibration,
    calibrated_rig_info,
    default_disc_rates,
    fit_calibration,
    schedule,
)
from mock_hw.model import Scene, Simulator
from mock_hw.model.scene import StaticMotion
from rigcore.constants import STANDARD_GRAVITY_M_S2

CALIBRATION_ATTITUDE_DEG = (45.0, -35.26)
"""Roll, pitch that put the body diagonal vertical: every disc plane sees 0.82 g."""
BLOCK_ROWS = 20000


@dataclass(frozen=True)
class RigErrors:
    """True per-disc values that differ from the rig's nominal ones (discs X, Y, Z)."""

    radius_m: tuple[float, float, float] | None = None
    """None: the nominal radius."""
    scale_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase_error_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """True minus nominal encoder offset."""


def with_rig_errors(scene: Scene, errors: RigErrors) -> Scene:
    """The scene with its discs' and sensors' true values set from `errors`."""
    rig = scene.rig
    radius = errors.radius_m or rig.radius_m
    discs = tuple(dataclasses.replace(d, radius_m=radius[i], encoder_offset_rad=rig.encoder_offset_rad[i]
                                      + errors.phase_error_rad[i]) for i, d in enumerate(scene.discs))
    sensors = tuple(dataclasses.replace(s, scale_error=errors.scale_error[i]) for i, s in enumerate(scene.sensors))
    return dataclasses.replace(scene, discs=discs, sensors=sensors)


def ideal_scene(scene: Scene) -> Scene:
    """The same scene on a rig whose true radius, scale and encoder offset are the nominal ones."""
    return with_rig_errors(scene, RigErrors())


def calibration_scene(scene: Scene, seed: int, attitude_deg=CALIBRATION_ATTITUDE_DEG) -> Scene:
    """The scene's rig (true values, sensor errors) at rest in the calibration pose."""
    rig = dataclasses.replace(scene.rig, spin_reversal_period_s=0.0, disc_rates_rad_s=(0.0, 0.0, 0.0))
    motion = StaticMotion(roll_deg=attitude_deg[0], pitch_deg=attitude_deg[1])
    return dataclasses.replace(scene, rig=rig, motion=motion, seed=seed)


def calibrate_simulated(scene: Scene, dwell_s: float, *, seed: int, speeds=None,
                        attitude_deg=CALIBRATION_ATTITUDE_DEG,
                        gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
                        limits: FitLimits = FitLimits()) -> FitResult:
    """Sweep the scene's rig at rest in `attitude_deg` (given to the fit) and fit it."""
    rig = SimulatorRig(Simulator(calibration_scene(scene, seed, attitude_deg), unbounded=True))
    info = rig.identify()
    batch = record_sweep(rig, schedule(speeds or default_disc_rates(info, gravity_m_s2)), dwell_s)
    return fit_calibration([Sweep(batch, attitude_deg)], info, gravity_m_s2, limits)


@dataclass(frozen=True)
class Run:
    estimates: Estimates
    truth_t_s: np.ndarray
    truth_accel_m_s2: np.ndarray
    truth_omega_rad_s: np.ndarray


def run_estimator(scene: Scene, method: str, cal: Calibration | None = None, **params) -> Run:
    """The whole scene through `method`, with `cal` applied to samples and rig description if given."""
    sim = Simulator(scene)
    rig = sim.rig_info() if cal is None else calibrated_rig_info(sim.rig_info(), cal)
    est = make_estimator(method, rig, **params)
    parts, t, acc, om = [], [], [], []
    while len(block := sim.next_block(BLOCK_ROWS)):
        batch = block.samples if cal is None else apply_calibration(block.samples, cal)
        parts.append(est.update(batch))
        t.append(block.samples.t_s)
        acc.append(block.truth_accel_m_s2)
        om.append(block.truth_omega_rad_s)
    parts.append(est.finish())
    return Run(Estimates.concat(parts), np.concatenate(t), np.concatenate(acc), np.concatenate(om))


def _at(t_s: np.ndarray, t_ref: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_s, t_ref, v_ref[:, k], left=np.nan, right=np.nan) for k in range(3)])


def rms_norm(err: np.ndarray) -> float:
    """RMS over rows of the vector norm, rows with a NaN left out (NaN if none is left)."""
    ok = np.all(np.isfinite(err), axis=1)
    return float(np.sqrt(np.mean(np.sum(err[ok] ** 2, axis=1)))) if ok.any() else math.nan


@dataclass(frozen=True)
class Comparison:
    """RMS errors (vector norm) of one method on one scene, for accel (m/s^2) or omega (rad/s)."""

    method: str
    quantity: str
    vs_truth_raw: float
    vs_truth_calibrated: float
    vs_truth_ideal: float
    """The floor: the same estimator on the ideal rig."""
    vs_ideal_raw: float
    """The part of the error due to the rig's calibration errors: against the ideal rig's estimates."""
    vs_ideal_calibrated: float

    @property
    def ratio(self) -> float:
        """How much the calibration lowers the error due to the rig errors."""
        return self.vs_ideal_raw / self.vs_ideal_calibrated if self.vs_ideal_calibrated > 0 else math.inf


def compare(scene: Scene, cal: Calibration, method: str, **params) -> list[Comparison]:
    """One Comparison per estimated quantity (accel, and omega if the method gives it)."""
    raw = run_estimator(scene, method, None, **params)
    calibrated = run_estimator(scene, method, cal, **params)
    ideal = run_estimator(ideal_scene(scene), method, None, **params)
    out = []
    for q, truth in (("accel", "truth_accel_m_s2"), ("omega", "truth_omega_rad_s")):
        def est(run: Run) -> np.ndarray:
            return getattr(run.estimates, f"{q}_m_s2" if q == "accel" else f"{q}_rad_s")

        def vs_truth(run: Run) -> float:
            return rms_norm(est(run) - _at(run.estimates.t_s, run.truth_t_s, getattr(run, truth)))

        def vs_ideal(run: Run) -> float:
            return rms_norm(est(run) - _at(run.estimates.t_s, ideal.estimates.t_s, est(ideal)))

        if not np.isfinite(est(ideal)).all(axis=1).any():
            continue
        out.append(Comparison(method, q, vs_truth(raw), vs_truth(calibrated), vs_truth(ideal), vs_ideal(raw),
                              vs_ideal(calibrated)))
    return out
