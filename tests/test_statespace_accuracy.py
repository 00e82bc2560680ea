"""The state-space methods on real motion, with lever arms, and on rate steps: in-band error
against the paper's quarter-turn method on the same grid points (bench.inband), the lever arms
handled, and no valid estimate far wrong."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from bench.benchmark import latency
from bench.configs import config
from bench.inband import band_edge_hz, compare, filtered_error, grid
from bench.metrics import scored
from bench.realmotion import MotionScene
from bench.runner import run_config
from bench.scenes import build_scene, simulate, step_test

REAL_FLIGHT_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_flights"
CENTRES = [[0.03, -0.04, 0.05], [-0.02, 0.05, 0.03], [0.04, 0.03, -0.05]]


def _ratios(run):
    """(in-band ratio to quarter-turn, full-band ratio) per axis of smoother and kalman."""
    qt = run_config(config("quarter-turn"), run).estimates
    q_err, _ = scored(qt, run)
    out = {}
    for method in ("smoother", "kalman"):
        est = run_config(config(method), run, chunk_rows=2000).estimates
        inband = compare(run, est, qt)
        err, valid = scored(est, run)
        assert valid > 0.98 and inband.coverage > 0.9, (method, valid, inband.coverage)
        out[method] = (inband.ratio, np.sqrt(np.mean(err ** 2, 0)) / np.sqrt(np.mean(q_err ** 2, 0)))
    return out


@pytest.mark.parametrize("seed", [101, 7, 8])
def test_generated_flights_in_band_and_full_band_against_quarter_turn(seed):
    """Multicopter-like flights from a spectrum (rates ~1 rad/s RMS, energy to 50 Hz, vibration):
    smoother in band <= 0.33 x quarter-turn on every axis and <= 0.7 x full band; kalman at its
    default lag in band <= 0.5 x."""
    run = simulate(f"flight-{seed}", build_scene("flight", {"seed": seed, "duration_s": 30.0}))
    r = _ratios(run)
    assert np.all(r["smoother"][0] <= 0.33), r
    assert np.all(r["smoother"][1] <= 0.7), r
    assert np.all(r["kalman"][0] <= 0.5), r


@pytest.mark.skipif(not REAL_FLIGHT_DIR.is_dir(), reason=f"the real flight record is not here ({REAL_FLIGHT_DIR})")
def test_the_real_record_in_band_and_full_band_against_quarter_turn():
    """The PX4 record: handheld motion with a pick-up and a put-down (shocks, flagged
    INCONSISTENT), then still. Y and Z meet the flight bounds; X, which quarter-turn gets best,
    does not for smoother: 0.53 x in band (kalman is 0.48 x there). The handheld rate's content
    at 8-24 Hz sets that floor (docs/estimators.md, "When it fails")."""
    run = simulate("real-flight", build_scene("real-flight"))
    r = _ratios(run)
    assert np.all(r["smoother"][0][1:] <= 0.33) and r["smoother"][0][0] <= 0.6, r
    assert np.all(r["smoother"][1] <= 0.7), r
    assert np.all(r["kalman"][0] <= 0.5), r


def test_the_causal_filter_marks_its_estimates_past_the_last_block_valid():
    """At lag 0 every estimate is the filtered state carried past the last block; converged or
    not is judged on that block's posterior, not on the prediction's spread (which at the flight's
    jerk density exceeds the accel std limit within a few ms and used to leave only the estimates
    at a block's instant valid: 27 % of a flight)."""
    run = simulate("flight-101", build_scene("flight", {"seed": 101, "duration_s": 12.0}))
    est = run_config(config("kalman", lag_s=0.0), run, chunk_rows=2000).estimates
    tuned = est.t_s > 4.0  # after the first tuning (tune_span_s, 3 s)
    assert est.valid[tuned].mean() > 0.98, est.valid[tuned].mean()


def test_kalman_group_delay_at_its_defaults_is_within_one_turn():
    """The step test on a generated flight (1 m/s^2 added to its motion at 5 s; the difference of
    two runs with the same noise, each estimate timed when update() returns it): kalman at its
    defaults answers within one turn (62.8 ms at 100 rad/s), sooner than quarter-turn."""
    ms = MotionScene("flight", 101)
    test = step_test(ms.name, ms.scene())
    kalman, _ = latency(config("kalman"), test)
    quarter_turn, _ = latency(config("quarter-turn"), test)
    assert kalman <= 2 * math.pi / 100.0 and kalman < quarter_turn, (kalman, quarter_turn)


def test_lever_arms_are_modelled():
    """Disc centres 3-5 cm off the origin, body rates up to 3 rad/s, spin reversal every 2 s: the
    self-tuned smoother's in-band error stays below 0.01 m/s^2 per axis; the same data with the
    centres left out of the rig description is off by 0.1-0.3 m/s^2."""
    over = {"duration_s": 20.0, "rig": {"centre_m": CENTRES, "spin_reversal_period_s": 2.0, "spin_up_tau_s": 0.02},
            "disc": {a: {"centre_m": c} for a, c in zip("xyz", CENTRES)}}
    motion = {"kind": "sines", "accel_offset_m_s2": [0.3, -0.2, 9.80665], "accel_amp_m_s2": [0.5, 0.5, 0.5],
              "accel_freq_hz": [0.2, 0.3, 0.25], "omega_amp_rad_s": [3.0, 2.0, 2.5],
              "omega_freq_hz": [0.3, 0.5, 0.4], "omega_phase_rad": [0.0, 1.0, 2.0]}
    run = simulate("lever", build_scene("flight", over, motion=motion))
    fc, at = band_edge_hz(run), grid(run)

    def inband_rms(r):
        est = run_config(config("smoother"), r).estimates
        err = filtered_error(run, est.t_s, est.accel_m_s2, est.valid, fc, at)
        ok = np.isfinite(err).all(axis=1)
        return np.sqrt(np.mean(err[ok] ** 2, axis=0)), ok.mean()

    rms, coverage = inband_rms(run)
    assert np.all(rms < 0.01) and coverage > 0.8, (rms, coverage)
    blind = dataclasses.replace(run, rig=dataclasses.replace(run.rig, centre_m=((0.0, 0.0, 0.0),) * 3))
    rms, coverage = inband_rms(blind)  # the misfit flags much of it; what is left is still far off
    assert np.all(rms > 0.1), rms


@pytest.mark.parametrize("steps", [(0.0, 1.0, -2.0), (0.0, 3.0, -5.0, 10.0)])
@pytest.mark.parametrize("method", ["smoother", "kalman"])
def test_no_valid_estimate_is_far_wrong_on_rate_steps(method, steps):
    """Rate-table steps about each axis in turn with spin reversal: no valid estimate off by more
    than max(0.15 m/s^2, 6 x the method's own RMS error)."""
    run = simulate("rate-steps", build_scene("rate-steps", {"motion": {"steps_rad_s": list(steps)},
                                                            "duration_s": 15.0 * len(steps)}))
    est = run_config(config(method), run, chunk_rows=2000).estimates
    err, valid = scored(est, run)
    assert valid > 0.8
    own = float(np.sqrt(np.mean(err ** 2)))
    assert np.abs(err).max() <= max(0.15, 6.0 * own), (np.abs(err).max(), own)
    assert math.isfinite(own)
