"""Pure-math checks of the estimator pieces on small synthetic signals built here from the
paper's eqs 12-14 (disc about Z reads A_x cos + A_y sin + DC, about Y A_z cos + A_x sin + DC,
about X A_y cos + A_z sin + DC), with the DC level from the physics (bias - r (w + O_k)^2 -
r (O_p^2 + O_q^2) / 2)."""
from __future__ import annotations

import numba
import numpy as np
import pytest

from estimator import Estimates, EstimatorParamError, Invalid, list_methods, make_estimator, method_names
from estimator.trig import sincos
from rigcore.batch import SampleBatch
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo

R_M = 0.005
RIG = RigInfo(radius_m=(R_M, R_M, R_M), odr_hz=4000.0)
QUARTER_RIG = RigInfo(radius_m=(R_M, R_M, R_M), odr_hz=0.0)  # quarter-turn triggered sampling


def synthetic(t, rates, accel, bias=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), phase=(0.3, 1.1, 2.0),
              noise=0.0, seed=0):
    """A SampleBatch from eqs 12-14. accel and omega may be (3,) or (N, 3); rates (3,) or (N, 3)."""
    n = len(t)
    rates = np.broadcast_to(np.asarray(rates, float), (n, 3))
    dt = np.diff(t, prepend=t[0])
    theta = np.cumsum(rates * dt[:, None], axis=0) + np.asarray(phase)
    a = np.broadcast_to(np.asarray(accel, float), (n, 3))
    o = np.broadcast_to(np.asarray(omega, float), (n, 3))
    y = np.empty((n, 3))
    for d in range(3):
        p, q = (d + 1) % 3, (d + 2) % 3
        y[:, d] = (a[:, p] * np.cos(theta[:, d]) + a[:, q] * np.sin(theta[:, d]) + bias[d]
                   - R_M * (rates[:, d] + o[:, d]) ** 2 - R_M * (o[:, p] ** 2 + o[:, q] ** 2) / 2)
    y += np.random.default_rng(seed).normal(0.0, noise, y.shape) if noise else 0.0
    return SampleBatch(np.asarray(t, float), y, np.mod(theta, 2 * np.pi), rates.copy(), np.arange(n, dtype=np.int64))


def run(method, batch, rig=RIG, **params):
    est = make_estimator(method, rig, **params)
    return Estimates.concat([est.update(batch), est.finish()])


@numba.njit
def _table_sincos(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = sincos(x[i])
    return s, c


def test_table_sincos_matches_libm():
    x = np.concatenate([np.linspace(0.0, 2 * np.pi, 200001), np.random.default_rng(1).uniform(0, 2 * np.pi, 10**5)])
    s, c = _table_sincos(x)
    assert np.max(np.abs(s - np.sin(x))) < 1e-15
    assert np.max(np.abs(c - np.cos(x))) < 1e-15


ACCEL = (1.25, -2.5, 9.5)


@pytest.mark.parametrize("params", [dict(), dict(trend=False), dict(harmonics_2w=True),
                                    dict(harmonics_2w=True, trend=False, window_turns=1)])
def test_demod_recovers_each_axis_from_its_two_discs(params):
    # distinct rates and signs, so every axis and both spin directions are exercised
    t = np.arange(12000) / 4000.0
    b = synthetic(t, rates=(100.0, -90.0, 120.0), accel=ACCEL, bias=(0.2, -0.5, 0.5))
    e = run("demod", b, **params)
    ok = e.valid
    assert ok.sum() > 200
    np.testing.assert_allclose(e.accel_m_s2[ok], np.broadcast_to(ACCEL, (ok.sum(), 3)), atol=1e-9)
    # every disc has its K turns once the slowest (90 rad/s) has turned K times
    full = e.t_s > 0.5
    assert np.isfinite(e.dc_m_s2[full]).all() and (e.reason[full] & ~np.uint32(Invalid.UNCALIBRATED) == 0).all()
    dc = np.array([0.2, -0.5, 0.5]) - R_M * np.array([100.0, 90.0, 120.0]) ** 2
    np.testing.assert_allclose(e.dc_m_s2[full], np.broadcast_to(dc, (full.sum(), 3)), atol=1e-9)


def test_quarter_turn_half_differences_on_quarter_samples():
    w = 100.0
    n = 4 * 200
    t = np.arange(n) * (np.pi / 2 / w)  # one sample per quarter turn, starting at theta = 0
    b = synthetic(t, rates=(w, w, w), accel=ACCEL, bias=(0.2, -0.5, 0.5), phase=(0.0, 0.0, 0.0))
    e = run("quarter-turn", b, QUARTER_RIG)
    assert len(e) == 200 and e.valid.all()
    np.testing.assert_allclose(e.accel_m_s2, np.broadcast_to(ACCEL, (200, 3)), atol=1e-9)
    dc = np.array([0.2, -0.5, 0.5]) - R_M * w ** 2
    np.testing.assert_allclose(e.dc_m_s2, np.broadcast_to(dc, (200, 3)), atol=1e-9)
    # timestamp = mean of the four sample times of each turn
    np.testing.assert_allclose(e.t_s, t.reshape(-1, 4).mean(axis=1), atol=1e-12)


def test_quarter_turn_identifies_samples_by_angle_when_spinning_backwards():
    w = -100.0
    n = 4 * 100
    t = np.arange(n) * (np.pi / 2 / abs(w))
    b = synthetic(t, rates=(w, w, w), accel=ACCEL, phase=(0.0, 0.0, 0.0))
    e = run("quarter-turn", b, QUARTER_RIG)
    assert e.valid.sum() >= 98
    np.testing.assert_allclose(e.accel_m_s2[e.valid], np.broadcast_to(ACCEL, (e.valid.sum(), 3)), atol=1e-9)


def test_trend_terms_keep_a_changing_acceleration_out_of_the_dc_level():
    t = np.arange(8000) / 4000.0
    ramp = np.array([3.0, -2.0, 4.0])  # m/s^3
    accel = np.asarray(ACCEL) + np.outer(t, ramp)
    b = synthetic(t, rates=(100.0, 100.0, 100.0), accel=accel)
    dc = -R_M * 100.0 ** 2
    with_trend = run("demod", b, trend=True)
    without = run("demod", b, trend=False)
    ok = with_trend.valid
    truth = np.asarray(ACCEL) + np.outer(with_trend.t_s[ok], ramp)
    # tau is the mean time of each 8-row block (a stepped ramp), so a true ramp is fitted to ~1e-5
    np.testing.assert_allclose(with_trend.accel_m_s2[ok], truth, atol=1e-4)
    assert np.max(np.abs(with_trend.dc_m_s2[ok] - dc)) < 1e-4
    # without the trend terms dA/dt leaks into the DC level at about |dA/dt| / w
    assert np.max(np.abs(without.dc_m_s2[without.valid] - dc)) > 0.005


def test_running_sums_do_not_lose_precision_late_in_a_long_run():
    n = 6000
    t0 = np.arange(n) / 4000.0
    b_early = synthetic(t0, rates=(100.0, 100.0, 100.0), accel=ACCEL, noise=0.1, seed=3)
    late = 1.0e6  # eleven days into a session
    b_late = SampleBatch(b_early.t_s + late, b_early.accel_m_s2, b_early.angle_rad, b_early.disc_rate_rad_s,
                         b_early.seq + 4_000_000_000)
    rig = RigInfo(odr_hz=4000.0)
    e1 = run("demod", b_early, rig, rate_hz=50.0)
    e2 = run("demod", b_late, rig, rate_hz=50.0)
    assert len(e1) == len(e2)
    np.testing.assert_allclose(e2.accel_m_s2, e1.accel_m_s2, atol=1e-8, equal_nan=True)
    np.testing.assert_allclose(e2.dc_m_s2, e1.dc_m_s2, atol=1e-8, equal_nan=True)


def test_rate_from_dc_with_at_rest_calibration_and_cross_axis_terms():
    fs = 4000.0
    t = np.arange(int(6 * fs)) / fs
    omega = np.where(t[:, None] < 2.0, 0.0, np.array([0.3, -0.2, 0.5]))
    b = synthetic(t, rates=(100.0, 100.0, 100.0), accel=ACCEL, bias=(0.7, -0.4, 0.1), omega=omega)
    e = run("demod", b, calibration_s=1.5)
    assert np.isnan(e.omega_rad_s[e.t_s < 1.5]).all()
    assert (e.reason[e.t_s < 1.4] & Invalid.CALIBRATING).all()
    late = (e.t_s > 2.5) & np.isfinite(e.omega_rad_s).all(axis=1)
    assert late.sum() > 300
    np.testing.assert_allclose(e.omega_rad_s[late], np.broadcast_to([0.3, -0.2, 0.5], (late.sum(), 3)), atol=1e-6)


def test_rate_from_dc_with_spin_reversal_needs_no_calibration():
    fs = 4000.0
    t = np.arange(int(8 * fs)) / fs
    sign = np.where(np.floor(t / 1.0) % 2 == 0, 1.0, -1.0)
    rates = np.outer(sign, [100.0, 100.0, 100.0])
    true = np.array([0.4, -0.25, 0.15])
    b = synthetic(t, rates=rates, accel=ACCEL, bias=(0.7, -0.4, 0.1), omega=true)
    e = run("demod", b)
    first = (e.t_s < 0.85) & np.isfinite(e.dc_m_s2).all(axis=1)  # DC known, bias not yet
    assert first.sum() > 40 and (e.reason[first] & Invalid.UNCALIBRATED).all()
    assert np.isnan(e.omega_rad_s[first]).all()
    rev = np.isclose(e.t_s, np.round(e.t_s), atol=0.05) & (e.t_s > 0.5)
    assert (e.reason[rev] & Invalid.REVERSING).all() and np.isnan(e.accel_m_s2[rev]).all()
    late = (e.t_s > 2.5) & np.isfinite(e.omega_rad_s).all(axis=1)
    assert late.sum() > 300
    np.testing.assert_allclose(e.omega_rad_s[late], np.broadcast_to(true, (late.sum(), 3)), atol=1e-6)


def test_method_registry_and_parameters():
    assert method_names() == ["quarter-turn", "strapdown", "demod", "kalman", "smoother"]
    infos = {m.name: m for m in list_methods()}
    demod = {p.name: p for p in infos["demod"].params}
    assert demod["window_turns"].default == 4 and demod["window_turns"].type_name == "int"
    assert demod["noise_var_m2_s4"].type_name == "float or none"
    assert all(p.help for m in infos.values() for p in m.params)
    est = make_estimator("demod", RIG, window_turns="2", rate_hz="50", trend="false", noise_var_m2_s4="none")
    assert (est.params.window_turns, est.params.rate_hz, est.params.trend) == (2, 50.0, False)


@pytest.mark.parametrize("name, params, words", [
    ("nope", {}, ["unknown estimator", "'nope'", "demod"]),
    ("demod", {"window": 3}, ["parameter window: unknown key", "did you mean 'window_turns'"]),
    ("demod", {"window_turns": 0}, ["parameter window_turns: must be in [1, ", "got 0"]),
    ("demod", {"window_turns": "four"}, ["window_turns", "integer"]),
    ("kalman", {"lag_s": -1.0}, ["lag_s: must be in [0, ", "got -1"]),
    ("smoother", {"jerk_density": 0}, ["jerk_density", "> 0"]),
    ("strapdown", {"rate_hz": "nan"}, ["rate_hz", "finite"]),
    ("quarter-turn", {"reversal": "maybe"}, ["reversal", "true or false"]),
])
def test_bad_parameters_are_user_errors_naming_the_option(name, params, words):
    with pytest.raises(EstimatorParamError) as info:
        make_estimator(name, RIG, **params)
    assert isinstance(info.value, UserError)
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_estimates_concat_and_shape_checks():
    a = Estimates(np.array([0.0, 1.0]), np.zeros((2, 3)), np.full((2, 3), np.nan), np.array([True, False]),
                  np.array([0, 4], np.uint32))
    both = Estimates.concat([a, Estimates.empty(), a])
    assert len(both) == 4 and both.dc_m_s2.shape == (4, 3) and both.reason.tolist() == [0, 4, 0, 4]
    with pytest.raises(ValueError):
        Estimates(np.zeros(2), np.zeros((3, 3)), np.zeros((2, 3)), np.zeros(2, bool), np.zeros(2, np.uint32))
    assert len(Estimates.concat([])) == 0


@pytest.mark.parametrize("params", [dict(), dict(trend=False), dict(harmonics_2w=True)])
def test_demod_removes_the_centripetal_term_of_each_samples_measured_rate(params):
    """Once-per-revolution ripple w (1 + eps sin theta) puts -2 eps r w^2 sin theta into each reading
    (0.05 m/s^2 at eps = 1e-3): with r w_i^2 removed per sample at the measured rate nothing of it
    reaches the acceleration, and the DC level is still b - r <w^2> = b - r w^2 (1 + eps^2 / 2)."""
    t = np.arange(12000) / 4000.0
    w0, eps = np.array([100.0, -90.0, 120.0]), 1e-3
    phase = np.array([0.3, 1.1, 2.0])
    rates = w0 * (1.0 + eps * np.sin(np.outer(t, w0) + phase))
    b = synthetic(t, rates=rates, accel=ACCEL, bias=(0.2, -0.5, 0.5), phase=phase)
    e = run("demod", b, **params)
    ok = e.valid
    assert ok.sum() > 200
    np.testing.assert_allclose(e.accel_m_s2[ok], np.broadcast_to(ACCEL, (ok.sum(), 3)), atol=1e-9)
    dc = np.array([0.2, -0.5, 0.5]) - R_M * w0 ** 2 * (1.0 + eps ** 2 / 2)
    full = e.t_s > 0.5
    np.testing.assert_allclose(e.dc_m_s2[full], np.broadcast_to(dc, (full.sum(), 3)), atol=1e-3)
