"""Helpers for the calibration tests: a rig whose true radius, scale factor and encoder offset
differ from its nominal ones, swept at rest through the Simulator."""
from __future__ import annotations

import math
from pathlib import Path

from daq.calsweep import SimulatorRig, record_sweep
from estimator.calibration import Sweep, default_disc_rates, schedule
from mock_hw.model import Simulator
from mock_hw.model.scene_loader import scene_from_dict

DIAGONAL_DEG = (45.0, -35.26)
"""Roll, pitch putting the body diagonal vertical: every disc plane sees about 0.82 g."""
TRUE_RADIUS_M = (0.00515, 0.0049, 0.00508)
SCALE_ERROR = (0.012, -0.008, 0.005)
OFFSET_ERROR_DEG = (1.5, -2.0, 0.7)
BIAS_M_S2 = (0.05, -0.03, 0.02)
ADXL355_DENSITY = 22.5e-6 * 9.80665
"""Noise density of an ADXL355-class accelerometer, m/s^2/sqrt(Hz)."""


def rig_table(*, odr_hz: float = 4000.0, seed: int = 5, attitude_deg=DIAGONAL_DEG, motion: dict | None = None,
              noise: dict | None = None, serial: str = "CAL-0001", sensor_extra: dict | None = None) -> dict:
    """A scene of the miscalibrated rig at rest (or in `motion`), discs stopped at t = 0."""
    noise = noise if noise is not None else {"noise_density_m_s2_rthz": ADXL355_DENSITY}
    return {
        "duration_s": 1e5, "seed": seed,
        "rig": {"serial_number": serial, "sampling": odr_hz, "radius_m": 0.005, "disc_rate_rad_s": 0.0,
                "spin_up_tau_s": 0.05, "encoder_offset_rad": [0.1, -0.2, 0.3]},
        "disc": {a: {"radius_m": r, "encoder_offset_rad": nom + math.radians(e), "initial_angle_rad": 0.4 * i}
                 for i, (a, r, nom, e) in enumerate(zip("xyz", TRUE_RADIUS_M, (0.1, -0.2, 0.3), OFFSET_ERROR_DEG))},
        "sensor": {a: {"bias_m_s2": b, "scale_error": s, **noise, **(sensor_extra or {})}
                   for a, b, s in zip("xyz", BIAS_M_S2, SCALE_ERROR)},
        "motion": motion or {"kind": "static", "roll_deg": attitude_deg[0], "pitch_deg": attitude_deg[1]},
    }


def scene(table: dict):
    return scene_from_dict(table, "test-scene", Path("."))


def simulated_sweep(table: dict, *, speeds=None, dwell_s: float = 1.0, attitude_deg="given"):
    """(scene, rig info, Sweep) of one at-rest sweep; attitude_deg "given" passes the scene's."""
    sc = scene(table)
    rig = SimulatorRig(Simulator(sc, unbounded=True))
    info = rig.identify()
    batch = record_sweep(rig, schedule(speeds or default_disc_rates(info)), dwell_s)
    if attitude_deg == "given":
        attitude_deg = (sc.motion.roll_deg, sc.motion.pitch_deg)
    return sc, info, Sweep(batch, attitude_deg)


def true_values(sc) -> list[dict]:
    """What a calibration of the scene's rig should find, per disc."""
    return [{"radius_m": sc.discs[d].radius_m, "scale_error": sc.sensors[d].scale_error,
             "bias_m_s2": sc.sensors[d].bias_m_s2,
             "phase_offset_rad": sc.discs[d].encoder_offset_rad - sc.rig.encoder_offset_rad[d]} for d in range(3)]


TOLERANCE = {"radius_m": ("rel", 5e-4), "scale_error": ("abs", 5e-4), "bias_m_s2": ("abs", 9.80665e-3),
             "phase_offset_rad": ("abs", math.radians(0.05))}
"""The accuracy a calibration must reach: 0.05 % radius and scale, 1 mg bias, 0.05 degree phase."""
SIGMA = {"radius_m": "radius_sigma_m", "scale_error": "scale_error_sigma", "bias_m_s2": "bias_sigma_m_s2",
         "phase_offset_rad": "phase_offset_sigma_rad"}


def check_against_truth(discs, sc) -> None:
    """Every fitted value within the target accuracy and within 4 of its sigmas of the truth, and
    every sigma small enough that 3 sigma is inside the target. (4 sigma: the 12 checks of a
    calibration would exceed 3 sigma in about 3 % of runs even when the sigmas are right, and a run
    over a link is not repeatable row for row.)"""
    for d, truth in enumerate(true_values(sc)):
        got = discs[d]
        for key, (kind, tol) in TOLERANCE.items():
            err = getattr(got, key) - truth[key]
            sigma = getattr(got, SIGMA[key])
            scale = truth[key] if kind == "rel" else 1.0
            assert abs(err) < tol * scale, (d, key, err)
            assert abs(err) < 4.0 * sigma, (d, key, err, sigma)
            assert 0 < sigma < tol * scale / 3.0, (d, key, sigma)
