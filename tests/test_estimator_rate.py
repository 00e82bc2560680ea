"""Body rate without gyros from the DC level, against the simulator's truth on the rate-table
scenes (0, +1, -2 rad/s about X, then Y, then Z, 5 s each)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Invalid
from estimator_support import run, simulate, simulate_modified, steady_since, truth_at

WINDOW_TURNS = 4
HALF_WINDOW_S = WINDOW_TURNS * math.pi / 100.0


def _settled(rig, block, **params):
    """(estimates, rate errors, mask) for estimates 4 s after a step's start (3.8 s after its
    0.2 s transition) whose window does not reach the next step, from the second step on."""
    est = run("demod" if "method" not in params else params.pop("method"), rig, block.samples, **params)
    _, omega = truth_at(block, est.t_s)
    mask = steady_since(block, est.t_s, 3.8, HALF_WINDOW_S + 0.01) & (est.t_s > 9.0)
    return est, est.omega_rad_s - omega, mask


def _rms(err, mask):
    good = mask & np.isfinite(err).all(axis=1)
    assert good.sum() > 0.7 * mask.sum() > 500
    return np.sqrt(np.mean(err[good] ** 2, axis=0))


@pytest.mark.parametrize("scene", ["rate-steps", "rate-steps-bias"])
def test_spin_reversal_gives_the_rate_without_knowing_the_bias(scene):
    rig, block = simulate(scene)
    est, err, mask = _settled(rig, block)
    rms = _rms(err, mask)
    assert np.all(rms < 0.005), rms
    # the reversal transients are flagged and NaN
    rev = (est.reason & Invalid.REVERSING) != 0
    assert rev.any() and np.isnan(est.omega_rad_s[rev]).all()


def test_an_added_bias_changes_nothing_with_spin_reversal():
    _, block0 = simulate("rate-steps")
    rig, block1 = simulate("rate-steps-bias")
    e0, err0, mask = _settled(rig, block0)
    e1, err1, _ = _settled(rig, block1)
    assert np.array_equal(np.isnan(err0), np.isnan(err1))
    np.testing.assert_allclose(err1[mask], err0[mask], atol=1e-4, equal_nan=True)


def test_kalman_rate_with_spin_reversal():
    rig, block = simulate("rate-steps-bias")
    _, err, mask = _settled(rig, block, method="kalman", noise_var_m2_s4=1e-4)
    rms = _rms(err, mask)
    assert np.all(rms < 0.005), rms


def test_at_rest_calibration_with_a_constant_bias():
    rig, block = simulate("rate-steps-bias", reversal_s=0.0)
    est, err, mask = _settled(rig, block, calibration_s=4.0)
    assert (est.reason[est.t_s < 3.9] & Invalid.CALIBRATING).all()
    rms = _rms(err, mask)
    assert np.all(rms < 0.005), rms


def test_at_rest_calibration_turns_a_drifting_bias_into_rate():
    """DC = b - r (w + O)^2: a bias drifting at 0.005 m/s^3 reads as a rate error growing at
    -0.005 / (2 r w) = -0.005 rad/s per second after the calibration."""
    rig, block = simulate("rate-steps-drift")
    est, err, mask = _settled(rig, block, calibration_s=4.0)
    good = mask & np.isfinite(err).all(axis=1)
    t = est.t_s[good]
    for axis in range(3):
        slope, _ = np.polyfit(t, err[good, axis], 1)
        assert slope == pytest.approx(-0.005 / (2 * 0.005 * 100.0), rel=0.05)
    # ~0.2 rad/s wrong by the end: why spin reversal (or a bias model) is needed
    assert np.all(np.abs(err[good][-50:]).mean(axis=0) > 0.15)


def test_trend_terms_keep_the_turning_gravity_out_of_the_rate_at_two_turns():
    """The body turning at 1 and 2 rad/s rotates gravity at 10-20 m/s^3 across each window; without the
    trend terms that leaks into the DC level as about |dA/dt| / w (0.06 rad/s of rate). The gated trend
    terms (applied where the window resolves the trend) keep it out as well as the plain fit with them,
    here at the static scenes' white noise (sigma^2 = 0.01), where the gate has noise to judge."""
    rig, block = simulate_modified("rate-steps", 46.0, sensors={"noise_var_m2_s4": 0.01})
    rms = {name: _rms(*_settled(rig, block, window_turns=2, **params)[1:])
           for name, params in (("none", {"trend": False}), ("always", {"trend_sigmas": 0.0}), ("gated", {}))}
    assert np.all(rms["none"] > 0.04), rms
    assert np.all(rms["gated"] < 0.01) and np.all(rms["gated"] <= 1.1 * rms["always"]), rms
