"""Accuracy claims against the simulator's truth: the paper's Table 1, the Cramer-Rao bound,
demod against quarter-turn on the same raw data, a large bias with drift over 600 s."""
from __future__ import annotations

import math

import numpy as np
import pytest

from estimator_support import fixed_batch, run, simulate, simulate_modified, truth_at
from rigcore.constants import STANDARD_GRAVITY_M_S2

SIGMA2 = 0.01  # the scenes' white-noise variance per sample (Table 1)


def _errors(est, block):
    accel, _ = truth_at(block, est.t_s)
    return (est.accel_m_s2 - accel)[est.valid]


def test_table1_quarter_turn_reaches_sigma2_over_4_and_strapdown_carries_the_bias():
    rig, block = simulate("paper-table1")
    est = run("quarter-turn", rig, block.samples)
    assert len(est) > 900 and est.valid.all()
    err = _errors(est, block)
    var = err.var(axis=0)
    assert np.all(np.abs(var / (SIGMA2 / 4) - 1) < 0.15), var
    assert np.all(np.abs(err.mean(axis=0)) < 0.01), err.mean(axis=0)
    strap = run("strapdown", rig, fixed_batch(block))
    assert np.all(np.abs(_errors(strap, block)).mean(axis=0) >= 0.2)


@pytest.fixture(scope="module")
def white():
    return simulate("white-noise-4k", duration_s=240.0)


def _window_samples(rig, turns):
    rate = float(rig.extra["disc_rates_rad_s"][0])
    return turns * 2 * math.pi / rate * rig.odr_hz


@pytest.fixture(scope="module")
def tilted():
    """white-noise-4k at a constant tilt, so gravity lies on every disc's plane."""
    return simulate_modified("white-noise-4k", 240.0, motion={"roll_deg": 20.0, "pitch_deg": -30.0})


def _bound_ratio(scene, turns, **params):
    """(error variance / (sigma^2 / N) per axis, mean error / its standard error) with one output per
    window, so the errors are independent: ~3800 windows of one turn, 1900 of two, 950 of four."""
    rig, block = scene
    n = _window_samples(rig, turns)
    period_s = turns * 2 * math.pi / 100.0
    est = run("demod", rig, block.samples, window_turns=turns, rate_hz=1.0 / period_s, **params)
    err = _errors(est, block)
    assert len(err) > 0.98 * 240.0 / period_s
    bound = SIGMA2 / n  # two discs of variance 2 sigma^2 / N per component, averaged
    return err.var(axis=0) / bound, err.mean(axis=0) / math.sqrt(bound / len(err))


@pytest.mark.parametrize("turns, params", [(1, {"trend": False}), (2, {}), (4, {"trend": False}), (4, {})])
def test_demod_reaches_the_cramer_rao_bound(tilted, turns, params):
    """The fit of cos, sin, 1 reaches sigma^2 / N; so does the default (trend terms from 2 turns on),
    whose trend terms correct the fit only where the window resolves a trend: none on a steady scene."""
    ratio, mean_z = _bound_ratio(tilted, turns, **params)
    assert np.all(np.abs(ratio - 1) < 0.10), ratio
    assert np.all(np.abs(mean_z) < 4), mean_z


def test_trend_terms_applied_always_cost_variance_at_two_turns(tilted):
    """What the gate saves: the plain least-squares fit with the trend terms at 2 turns is several
    percent above the bound (tau correlates with cos and sin over a short window)."""
    always, _ = _bound_ratio(tilted, 2, trend_sigmas=0.0)
    gated, _ = _bound_ratio(tilted, 2)
    assert always.mean() > 1.05 and np.all(always > gated), (always, gated)


def test_demod_beats_quarter_turn_tenfold_on_the_same_raw_data_at_equal_latency(white):
    rig, block = white
    qt = _errors(run("quarter-turn", rig, block.samples), block)  # one turn per estimate
    dm = _errors(run("demod", rig, block.samples, window_turns=1, rate_hz=100.0 / (2 * math.pi)), block)
    ratio = qt.var(axis=0) / dm.var(axis=0)
    assert np.all(ratio >= 10.0), ratio


@pytest.fixture(scope="module")
def drift():
    return simulate("bias-drift-600s")


@pytest.mark.parametrize("method", ["demod", "kalman"])
def test_bias_and_drift_do_not_reach_the_rotating_estimates(drift, method):
    rig, block = drift
    est = run(method, rig, block.samples)
    err = _errors(est, block)
    assert est.valid.mean() > 0.99 and len(err) > 50000
    assert np.all(np.abs(err.mean(axis=0)) < 1e-3), err.mean(axis=0)


def test_the_strapdown_twins_drift_away_meanwhile(drift):
    rig, block = drift
    strap = run("strapdown", rig, fixed_batch(block), rate_hz=1.0)
    err = _errors(strap, block)
    # bias 0.5 + drift 0.005 t: 0.5 at the start, 3.5 at the end
    np.testing.assert_allclose(err[0], 0.5, atol=0.03)
    np.testing.assert_allclose(err[-1], 3.5, atol=0.03)


@pytest.mark.parametrize("method", ["demod", "kalman"])
def test_quantised_encoder_angles_leave_no_bias(method):
    """A count's reported angle is the centre of its interval: angle errors average to zero, so
    gravity does not leak into X and Y. (Counts floored to the interval's start would rotate every
    disc by pi / cpr on average: g pi / (2 cpr) = 0.015 m/s^2 of bias on X and Y at 1024 counts.)"""
    cpr = 1024
    rig, block = simulate_modified("white-noise-4k", 6.0, rig={"encoder_cpr": cpr, "encoder_quantise": True},
                                   sensors={"noise_var_m2_s4": 1e-4})
    est = run(method, rig, block.samples)
    late = est.valid & (est.t_s > 1.0)
    assert late.sum() > 400
    accel, _ = truth_at(block, est.t_s[late])
    bias = (est.accel_m_s2[late] - accel).mean(axis=0)
    assert np.all(np.abs(bias) < 0.2 * STANDARD_GRAVITY_M_S2 * math.pi / (2 * cpr)), bias
