"""At each flagged boundary of the stability sweeps: valid, accurate estimates before it, invalid
estimates that say why past it; stopped discs make exactly the axes they carried unobservable.

The boundaries come from physics, not from the code: the discs about X and Y read -r w^2 +- g, so
they enter the 0.98 full-scale margin at r w^2 / FS = 0.98 - g / FS; a disc below min_rate_rad_s
(10 rad/s) is stopped; body axis X is seen only by the discs about Z and Y. (The covariance of
the kalman filter over 10^6 steps is tests/test_estimator_kalman.py.)"""
from __future__ import annotations

import math

import numpy as np
import pytest

from bench.conditions import FULL_SCALE_M_S2, conditions
from bench.configs import config
from bench.metrics import rms, scored
from bench.runner import run_config
from bench.scenes import build_scene, simulate
from bench.stability import SWEEP_METHODS
from estimator import Inputs, Invalid, method_spec
from rigcore.constants import STANDARD_GRAVITY_M_S2

DISC_METHODS = [m for m in SWEEP_METHODS if method_spec(m).inputs is Inputs.DISCS]
"""Every registered method that reads the discs."""
CONDITION = {c.name: c for c in conditions()}
ONSET = 0.98 - STANDARD_GRAVITY_M_S2 / FULL_SCALE_M_S2
FLOOR = {"quarter-turn": 0.06, "demod": 0.005, "kalman": 0.02}
"""Generous bounds on each method's error at the base scene's noise (sigma^2 = 0.01): sigma/2 for
quarter-turn (and any method not named), about sigma/sqrt(N) for demod, kalman's default
bandwidth in between."""


def _floor(method: str) -> float:
    return FLOOR.get(method, FLOOR["quarter-turn"])


def _run(method: str, cond: str, value, duration_s: float = 3.0):
    cfg, sampling = SWEEP_METHODS[method]
    run = CONDITION[cond].run(value, sampling, duration_s)
    est = run_config(cfg, run).estimates
    late = est.t_s > 1.0
    return run, est, late


@pytest.mark.parametrize("method", DISC_METHODS)
def test_below_the_saturation_margin_every_estimate_is_valid(method):
    run, est, late = _run(method, "saturation", ONSET - 0.03)
    assert not np.any(est.reason & Invalid.SATURATED)
    err, valid = scored(est, run)
    assert valid == 1.0 and rms(err) < _floor(method)


@pytest.mark.parametrize("method", ["quarter-turn", "demod"])
def test_past_the_margin_the_axis_the_saturated_discs_carry_is_nan(method):
    """Discs X and Y saturated: Z (seen only by them) is NaN and the estimate invalid; X and Y
    stay finite from the disc about Z, which reads no gravity."""
    _, est, late = _run(method, "saturation", ONSET + 0.04)
    assert (est.reason[late] & Invalid.SATURATED).all() and not est.valid[late].any()
    assert np.isnan(est.accel_m_s2[late, 2]).all() and np.isfinite(est.accel_m_s2[late, :2]).all()


def test_kalman_skips_only_the_saturated_samples_and_stays_accurate():
    run, est, late = _run("kalman", "saturation", ONSET + 0.04)
    assert (est.reason[late] & Invalid.SATURATED).any()
    err, valid = scored(est, run)
    assert valid > 0.9 and rms(err) < FLOOR["kalman"]


@pytest.mark.parametrize("method", DISC_METHODS)
def test_beyond_full_scale_nothing_is_valid(method):
    """r w^2 above the full scale: every disc reading clips, no estimate may be offered."""
    _, est, late = _run(method, "saturation", 1.1)
    assert late.any() and not est.valid[late].any()
    assert (est.reason[late] & Invalid.SATURATED).all()


def _stopped(rates, sampling=4000.0):
    scene = build_scene("white-noise-4k", {"duration_s": 3.0, "rig": {"disc_rate_rad_s": None,
                                                                      "disc_rates_rad_s": rates,
                                                                      "sampling": sampling}})
    return simulate("stopped", scene)


@pytest.mark.parametrize("method", DISC_METHODS)
@pytest.mark.parametrize("spinning", [0, 1, 2])
def test_two_discs_stopped_leave_only_the_axis_they_alone_see_unobservable(method, spinning):
    """Only the disc about axis `spinning` turns: it sees the two other axes; that axis is NaN."""
    rates = [0.0, 0.0, 0.0]
    rates[spinning] = 100.0
    run = _stopped(rates)
    est = run_config(config(method), run).estimates
    late = est.t_s > 1.0
    assert late.sum() > 10
    assert (est.reason[late] & Invalid.DISC_STOPPED).all() and not est.valid[late].any()
    assert np.isnan(est.accel_m_s2[late, spinning]).all()
    seen = [a for a in range(3) if a != spinning]
    assert np.isfinite(est.accel_m_s2[late][:, seen]).all()
    err = est.accel_m_s2[late][:, seen] - run.truth_accel_m_s2(est.t_s[late])[:, seen]
    assert rms(err) < 2 * _floor(method)


@pytest.mark.parametrize("method", ["demod", "kalman"])
def test_all_discs_stopped_is_said_on_every_estimate(method):
    est = run_config(config(method), _stopped([0.0, 0.0, 0.0])).estimates
    assert len(est) > 100 and not est.valid.any() and np.isnan(est.accel_m_s2).all()
    assert (est.reason & Invalid.DISC_STOPPED).any() and (est.reason != 0).all()


def test_quarter_turn_says_all_discs_stopped():
    """No disc completes a turn: an estimate flagged DISC_STOPPED (all NaN) every turn at the
    slowest usable rate, 2 pi / min_rate_rad_s = 0.628 s, at the instants k x 0.628 s of the run."""
    run = _stopped([0.0, 0.0, 0.0])
    est = run_config(config("quarter-turn"), run).estimates
    period = 2 * math.pi / 10.0
    expected = period * np.arange(1, int(run.samples.t_s[-1] / period) + 1)
    assert len(expected) == 4 and len(est) == len(expected)
    np.testing.assert_allclose(est.t_s, expected, rtol=0, atol=1e-12)
    assert (est.reason == Invalid.DISC_STOPPED).all() and not est.valid.any()
    assert np.isnan(est.accel_m_s2).all() and np.isnan(est.omega_rad_s).all()


@pytest.mark.parametrize("method", DISC_METHODS)
def test_a_slow_disc_is_used_above_min_rate_and_stopped_below_it(method):
    """At 12 rad/s the disc about Z still counts; at 8 rad/s it is DISC_STOPPED and X, Y come from
    one disc each: still valid, the error at most sqrt(2) x larger on those axes. quarter-turn's
    rows between two turns of the 12 rad/s disc (one in 8 has one) say NO_TURN, not DISC_STOPPED."""
    _, fast, late_f = _run(method, "disc_z_rate", 12.0)
    settled = late_f & (fast.t_s > 2.5)
    assert not np.any(fast.reason[settled] & Invalid.DISC_STOPPED)
    if method == "quarter-turn":
        no_turn = (fast.reason[settled] & Invalid.NO_TURN) != 0
        assert 0.75 < no_turn.mean() < 1.0 and fast.valid[settled].all()
    run, slow, late = _run(method, "disc_z_rate", 8.0)
    assert (slow.reason[late & (slow.t_s > 2.0)] & Invalid.DISC_STOPPED).all()
    err, valid = scored(slow, run)
    assert valid > 0.95 and rms(err) < 1.5 * _floor(method)


@pytest.mark.parametrize("cond, flagged_at", [("drops", 0.1), ("hidden_drops", 0.3)])
def test_demod_keeps_windows_with_a_few_lost_samples_and_kalman_predicts_across(cond, flagged_at):
    """Random losses (seq gaps, or only the timestamps showing them): the least-squares fit needs no
    evenly spaced samples, so with up to 5 % of a window's samples lost (default max_lost_fraction)
    demod stays valid at the accuracy of the whole data, its N = 4 turns x 251 samples less the lost
    ones (at p = 3e-3 a window of 1005 samples is whole only 5 % of the time). At p = 0.1 every
    window has lost more than 5 % (GAP); a single sample lost without a seq gap leaves a step of two
    sample periods, within max_gap_s (2.5 periods, as timing jitter), so hidden losses are counted
    only from two in a row: GAP at p = 0.3. kalman stays valid and accurate."""
    run, whole, _ = _run("demod", cond, 0.0)
    floor = rms(scored(whole, run)[0])
    for p in (1e-5, 7e-4, 3e-3, 1e-2, 3e-2):
        run, est, late = _run("demod", cond, p)
        err, valid = scored(est, run)
        assert valid == 1.0 and rms(err) < floor / math.sqrt(1.0 - p) * 1.05, (p, valid, rms(err), floor)
        assert not (est.reason[late] & Invalid.GAP).any()
    _, est, late = _run("demod", cond, flagged_at)
    assert not est.valid[late].any() and (est.reason[late] & Invalid.GAP).all()
    run, est, late = _run("kalman", cond, 0.1)
    err, valid = scored(est, run)
    assert (est.reason[late] & Invalid.GAP).any() and valid > 0.95 and rms(err) < FLOOR["kalman"]


def test_kalman_cancels_ripple_and_flags_it_beyond_its_rate_tolerance():
    """kalman subtracts r w_measured^2 per sample: 1 % ripple changes nothing; 5 % exceeds the 2 %
    rate tolerance and the samples are skipped as NOT_AT_SPEED."""
    run, est, _ = _run("kalman", "ripple", 0.01)
    err, valid = scored(est, run)
    assert valid == 1.0 and rms(err) < FLOOR["kalman"]
    _, est, late = _run("kalman", "ripple", 0.05)
    assert (est.reason[late] & Invalid.NOT_AT_SPEED).any()


def test_quarter_turn_flags_ripple_that_moves_its_dc_level():
    _, est, late = _run("quarter-turn", "ripple", 0.01)
    assert not est.valid[late].any() and (est.reason[late] & Invalid.NOT_AT_SPEED).all()


@pytest.mark.parametrize("eps", [1e-4, 3e-3, 0.01])
def test_demod_cancels_disc_speed_ripple(eps):
    """Ripple eps of the disc rate adds -2 eps r w^2 sin theta to each reading (eps r w^2 per axis,
    as much as the floor at eps = 1e-4); demod removes r w^2 with each sample's measured rate, so
    the error stays at the ripple-free floor."""
    run, est, _ = _run("demod", "ripple", 0.0)
    floor = rms(scored(est, run)[0])
    run, est, _ = _run("demod", "ripple", eps)
    err, valid = scored(est, run)
    assert valid == 1.0 and rms(err) < 1.05 * floor and rms(err) < FLOOR["demod"], (rms(err), floor)
