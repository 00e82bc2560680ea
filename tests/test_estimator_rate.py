"""Body rate without gyros from the DC level, against the simulator's truth on the rate-table
scenes (0, +1, -2 rad/s about X, then Y, then Z, 5 s each)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Invalid
from estimator_support import run, simulate, simulate_modified, steady_since, truth_at
from rigcore.batch import SampleBatch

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


@pytest.mark.parametrize("method", ["smoother", "kalman"])
def test_state_space_rate_with_spin_reversal(method):
    """The state-space model needs no reversal bookkeeping: DC = b - r (w + O)^2 with b shared by
    both spin directions separates the bias from the rate by itself. The live filter, which sees
    each reversal only from one side until it is past, needs its robust update for that: the
    rate steps start on reversal instants, and without it the misfit there goes into the bias
    (0.006 rad/s on X; 0.0043 / 0.0025 / 0.0020 with it, docs/estimators.md)."""
    rig, block = simulate("rate-steps-bias")
    _, err, mask = _settled(rig, block, method=method)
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


def _calm(block, est):
    """True where the true rate was steady over the estimate's window and 20 ms either side."""
    return steady_since(block, est.t_s, HALF_WINDOW_S + 0.02, HALF_WINDOW_S + 0.02)


def _drifting(drift_m_s3: float, transition_s: float):
    return simulate_modified("rate-steps", 46.0, sensors={"drift_m_s3": drift_m_s3},
                             motion={"transition_s": transition_s})


@pytest.mark.parametrize("transition_s", [0.2, 0.01])
@pytest.mark.parametrize("drift_m_s3", [0.0, 0.01, 0.025, 0.05, 0.1])
def test_spin_reversal_follows_a_drifting_bias(drift_m_s3, transition_s):
    """Every sensor drifting: at 0.05 m/s^3 the bias moves 0.0625 m/s^2 per reversal period, more than
    `reversal_reject_m_s2`, so a single calibration's model cannot predict the next one; the trend of the
    pending ones restarts the model. With 0.01 s transitions every rate step falls inside a reversal
    transient (the steps start on reversal instants), so those reversals must still be rejected."""
    rig, block = _drifting(drift_m_s3, transition_s)
    est, err, mask = _settled(rig, block)
    rms = _rms(err, mask)
    assert np.all(rms < 0.005), rms
    calm = _calm(block, est)
    assert calm.sum() > 2500 and np.nanmax(np.abs(err[calm])) < 0.03  # no rate far off is given
    withheld = est.valid & ~((est.reason & Invalid.REVERSING) != 0) & np.isnan(est.omega_rad_s).any(axis=1)
    assert (est.reason[withheld] & Invalid.UNCALIBRATED).all()


def test_a_rate_step_hidden_in_a_reversal_transient_is_rejected():
    """The same steps hidden in reversals, drift 0.05 m/s^3: a hidden step of dO puts r w dO into that
    reversal's bias (0.5 m/s^2 per rad/s); taking it (a rejection threshold nothing reaches) leaves
    rates off by up to a rad/s until later reversals dilute it."""
    rig, block = _drifting(0.05, 0.01)
    kept = run("demod", rig, block.samples)
    taken = run("demod", rig, block.samples, reversal_reject_m_s2=100.0)
    for est, bound in ((kept, 0.03), (taken, None)):
        _, omega = truth_at(block, est.t_s)
        worst = np.nanmax(np.abs(est.omega_rad_s - omega)[_calm(block, est)])
        assert worst < 0.03 if bound else worst > 0.3, worst


def test_a_bias_jump_is_taken_once_the_next_reversal_confirms_it():
    """0.3 m/s^2 added to the disc-Y sensor from t = 21.9 s: no reversal can tell it from a rate step
    until a second one confirms it (it reads as 0.3 / (2 r w) = 0.3 rad/s on Y meanwhile); the first
    usable reversal after it disagrees with the model, the next agrees with that one and the model
    restarts from the two."""
    rig, block = simulate("rate-steps")
    s = block.samples
    accel = s.accel_m_s2.copy()
    accel[s.t_s >= 21.9, 1] += 0.3
    est = run("demod", rig, SampleBatch(s.t_s, accel, s.angle_rad, s.disc_rate_rad_s, s.seq))
    _, omega = truth_at(block, est.t_s)
    err = est.omega_rad_s[:, 1] - omega[:, 1]
    calm = _calm(block, est) & np.isfinite(err)
    assert np.max(np.abs(err[calm & (est.t_s < 21.8)])) < 0.03
    assert np.min(np.abs(err[calm & (est.t_s > 22.2) & (est.t_s < 24.0)])) > 0.25
    late = calm & (est.t_s > 27.5)
    assert late.sum() > 1000 and np.max(np.abs(err[late])) < 0.03
