"""Calibration fit against the Simulator's truth: accuracy and honest uncertainties, what is and
is not observable, sweeps that must be refused (rig moving, too few speeds), dwell finding, and
applying a calibration (against the ideal rig's samples, and on estimator error)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from calibration_support import (
    DIAGONAL_DEG,
    OFFSET_ERROR_DEG,
    SCALE_ERROR,
    SIGMA,
    TOLERANCE,
    TRUE_RADIUS_M,
    check_against_truth,
    rig_table,
    scene,
    simulated_sweep,
    true_values,
)
from daq.calcompare import RigErrors, calibrate_simulated, compare, with_rig_errors
from daq.calsweep import SimulatorRig, record_sweep
from estimator.calibration import (
    FitLimits,
    apply_calibration,
    calibrated_rig_info,
    find_dwells,
    fit_calibration,
    schedule,
)
from estimator.calibration.gravity import attitude_to_force
from mock_hw.model import Simulator, load_scene
from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.errors import UserError

NO_LIMITS = FitLimits(max_scale_sigma=1.0, max_radius_sigma_rel=1.0, max_phase_sigma_rad=1.0, max_bias_sigma_m_s2=1.0)
REPO = Path(__file__).resolve().parents[1]


def test_fit_recovers_the_true_values_within_the_targets_and_3_sigma():
    sc, info, sweep = simulated_sweep(rig_table())
    result = fit_calibration([sweep], info)
    assert result.reliable, result.problems
    check_against_truth(result.discs, sc)
    assert result.summary.attitude_known and result.summary.poses == 1
    assert len(result.summary.disc_rates_rad_s) == 10 and result.summary.dwells == 10


def test_two_poses_of_unknown_attitude_give_everything():
    sc, info, a = simulated_sweep(rig_table(seed=1), attitude_deg=None)
    _, _, b = simulated_sweep(rig_table(seed=2, attitude_deg=(-30.0, 50.0)), attitude_deg=None)
    result = fit_calibration([a, b], info)
    assert result.reliable, result.problems
    check_against_truth(result.discs, sc)
    for (roll, pitch), sigma, want in zip(result.summary.attitudes_deg, result.summary.attitudes_sigma_deg,
                                          (DIAGONAL_DEG, (-30.0, 50.0))):
        assert abs(roll - want[0]) < 0.01 and abs(pitch - want[1]) < 0.01
        assert abs(roll - want[0]) < 3 * sigma[0] and abs(pitch - want[1]) < 3 * sigma[1], sigma


def test_uncertainties_match_the_scatter_over_seeds():
    """Normalised errors (error / reported sigma) of 12 fitted values over 8 seeds have RMS near 1."""
    z = {k: [] for k in TOLERANCE}
    for seed in range(8):
        table = rig_table(odr_hz=1000.0, seed=seed, noise={"noise_var_m2_s4": 1e-4})
        sc, info, sweep = simulated_sweep(table, dwell_s=0.5)
        result = fit_calibration([sweep], info, limits=NO_LIMITS)
        assert result.reliable, result.problems
        for d, truth in enumerate(true_values(sc)):
            for key in z:
                z[key].append((getattr(result.discs[d], key) - truth[key]) / getattr(result.discs[d], SIGMA[key]))
    for key, values in z.items():
        rms = float(np.sqrt(np.mean(np.square(values))))
        assert 0.65 < rms < 1.45, (key, rms, values)


def test_one_pose_of_unknown_attitude_is_not_observable():
    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0), dwell_s=0.5, attitude_deg=None)
    result = fit_calibration([sweep], info)
    assert not result.reliable
    [problem] = [p for p in result.problems if "not observable" in p]
    for name in ("scale x", "scale y", "scale z", "phase x", "phase y", "phase z"):
        assert name in problem
    assert "two or more poses" in problem


def test_level_rig_cannot_calibrate_the_disc_about_z():
    """Level, gravity lies along Z: the plane of the disc about Z sees none of it."""
    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0, attitude_deg=(0.0, 0.0)), dwell_s=0.5)
    result = fit_calibration([sweep], info)
    assert not result.reliable
    text = " ".join(result.problems)
    assert "scale z" in text and "phase z" in text and "scale x" not in text and "tilt the rig" in text


@pytest.mark.parametrize("motion, needle", [
    ({"kind": "sines", "accel_offset_m_s2": list(attitude_to_force(*map(math.radians, DIAGONAL_DEG),
                                                                    STANDARD_GRAVITY_M_S2)),
      "accel_amp_m_s2": [0.03, 0.0, 0.0], "accel_freq_hz": [0.2, 0.0, 0.0]}, "the rig moved"),
    ({"kind": "rate-table", "steps_rad_s": [0.01], "axes": "z", "step_s": 1e4, "transition_s": 0.01,
      "roll_deg": DIAGONAL_DEG[0], "pitch_deg": DIAGONAL_DEG[1]}, "rig moved"),
    ({"kind": "constant", "accel_m_s2": [0.0, 0.0, 9.80665], "omega_rad_s": [0.0, 0.0, 0.003]},
     "body turned at 0.003"),
])
def test_a_rig_moving_during_the_sweep_is_unreliable(motion, needle):
    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0, motion=motion), dwell_s=0.5, attitude_deg=DIAGONAL_DEG)
    result = fit_calibration([sweep], info)
    assert not result.reliable
    assert any(needle in p for p in result.problems), result.problems


def test_too_few_speeds_is_unreliable():
    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0), speeds=[50.0, 80.0], dwell_s=0.5)
    result = fit_calibration([sweep], info)
    assert not result.reliable and result.discs is None
    assert all("too few speeds: 2 distinct" in p for p in result.problems) and len(result.problems) == 3


def test_short_dwells_with_noisy_sensors_are_poorly_determined():
    table = rig_table(odr_hz=1000.0, noise={"noise_var_m2_s4": 0.01})
    _, info, sweep = simulated_sweep(table, dwell_s=0.3)
    result = fit_calibration([sweep], info)
    assert not result.reliable
    assert all("poorly determined" in p and "--dwell-s" in p for p in result.problems)


def test_dwells_follow_the_commanded_schedule():
    sc = scene(rig_table(odr_hz=1000.0))
    rig = SimulatorRig(Simulator(sc, unbounded=True))
    rates = schedule([30.0, 60.0, 90.0])
    commands = []
    batch = record_sweep(rig, rates, 0.5, on_command=lambda t, r: commands.append(t))
    # commands[i] is the time of the last row before command i (NaN for the first)
    starts = commands[1:-1]
    for disc in range(3):
        dwells = find_dwells(batch, disc)
        assert [round(d.rate_rad_s, 6) for d in dwells] == pytest.approx(rates, rel=0.02)
        for k, dw in enumerate(dwells):
            t0, t1 = batch.t_s[dw.start], batch.t_s[dw.stop - 1]
            assert k == 0 or t0 > starts[k - 1]  # never spans a speed command
            assert k == len(dwells) - 1 or t1 <= starts[k]
            assert t1 - t0 > 0.4  # the settled part of a 0.5 s dwell is kept
            assert np.all(np.abs(batch.disc_rate_rad_s[dw.start:dw.stop, disc] - rates[k]) <= 0.02 * abs(rates[k]))


def test_applying_the_true_calibration_gives_the_ideal_rigs_samples():
    """Noise-free: the miscalibrated rig's samples, calibrated with its true values, equal the
    samples of a rig whose scale, bias and encoder offset are ideal (same true radius)."""
    table = rig_table(odr_hz=1000.0, noise={})
    sc = scene(table)
    ideal_table = rig_table(odr_hz=1000.0, noise={})
    for axis in "xyz":
        ideal_table["sensor"][axis].update(bias_m_s2=0.0, scale_error=0.0)
        ideal_table["disc"][axis]["encoder_offset_rad"] = ideal_table["rig"]["encoder_offset_rad"]["xyz".index(axis)]
    rates = (80.0, -60.0, 40.0)
    raw, ideal = Simulator(sc), Simulator(scene(ideal_table))
    for sim in (raw, ideal):
        sim.set_target_rates(rates)
    a, b = raw.next_block(3000).samples, ideal.next_block(3000).samples
    truth = true_values(sc)
    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0), dwell_s=0.5)
    fitted = fit_calibration([sweep], info)
    cal = fitted.calibration(info.serial_number, "2000-01-01T00:00:00Z", info.radius_m)
    exact = dataclasses.replace(cal, discs=tuple(
        dataclasses.replace(c, **{k: truth[d][k] for k in TOLERANCE}) for d, c in enumerate(cal.discs)))
    c = apply_calibration(a, exact)
    assert np.max(np.abs(c.accel_m_s2 - b.accel_m_s2)) < 1e-9
    d_angle = np.angle(np.exp(1j * (c.angle_rad - b.angle_rad)))
    assert np.max(np.abs(d_angle)) < 1e-9 and np.all((c.angle_rad >= 0) & (c.angle_rad < 2 * math.pi))
    assert np.array_equal(c.t_s, a.t_s) and np.array_equal(c.seq, a.seq)
    rig = calibrated_rig_info(info, exact)
    assert rig.radius_m == TRUE_RADIUS_M and rig.serial_number == info.serial_number
    fs = min((info.accel_full_scale_m_s2 - abs(t["bias_m_s2"])) / (1 + t["scale_error"]) for t in truth)
    assert rig.accel_full_scale_m_s2 == pytest.approx(fs)


def test_calibration_for_another_rig_is_refused():
    from estimator.calibration import check_rig

    _, info, sweep = simulated_sweep(rig_table(odr_hz=1000.0), dwell_s=0.5)
    cal = fit_calibration([sweep], info).calibration("OTHER-7", "2000-01-01T00:00:00Z", info.radius_m)
    with pytest.raises(UserError, match="cal.toml: calibration is for rig 'OTHER-7', this rig is 'CAL-0001'"):
        check_rig(cal, info, "cal.toml")


ERRORS = RigErrors(radius_m=TRUE_RADIUS_M, scale_error=SCALE_ERROR,
                   phase_error_rad=tuple(math.radians(v) for v in OFFSET_ERROR_DEG))


@pytest.mark.parametrize("scene_name, duration_s, dwell_s, errors, methods, quantities", [
    ("rate-steps", 15.0, 1.0, ERRORS, ("demod", "quarter-turn", "kalman"), {"accel", "omega"}),
    # the body rate here is limited by the sensors' unknown drift (about 0.1 rad/s over 20 s at
    # 2 r w = 1 m/s^2 per rad/s), which no rig calibration removes: only the accel is compared
    ("paper-table1", 20.0, 40.0, dataclasses.replace(ERRORS, radius_m=None), ("demod", "kalman"), {"accel"}),
])
def test_calibration_lowers_the_estimators_error_tenfold(scene_name, duration_s, dwell_s, errors, methods,
                                                         quantities):
    """Against the same estimator on the ideal rig (same scene and noise, true values = nominal)."""
    base = load_scene(REPO / "scenes" / f"{scene_name}.toml").with_overrides(duration_s=duration_s)
    sc = with_rig_errors(base, errors)
    fit = calibrate_simulated(sc, dwell_s, seed=99)
    cal = fit.calibration(sc.rig.serial_number, "2000-01-01T00:00:00Z", sc.rig.radius_m)
    rows = [c for m in methods for c in compare(sc, cal, m)]
    assert quantities <= {c.quantity for c in rows}
    rows = [c for c in rows if c.quantity in quantities]
    for c in rows:
        assert c.vs_ideal_raw > 10.0 * c.vs_ideal_calibrated, c
        assert abs(c.vs_truth_calibrated - c.vs_truth_ideal) < 0.05 * c.vs_truth_ideal, c  # down to the floor
