"""Invalid inputs give NaN with the reason flagged, never a confident wrong number."""
from __future__ import annotations

import numpy as np
import pytest

from estimator import Inputs, Invalid, method_specs
from estimator_support import run, run_chunked, simulate, simulate_modified, truth_at
from rigcore.batch import SampleBatch

METHODS = [s.name for s in method_specs() if s.inputs is Inputs.DISCS]
"""Every registered method that reads the discs."""
TOLERANCE = {"demod": 0.01, "kalman": 0.03, "quarter-turn": 0.15}
"""Largest error at noise 1e-4 (m/s^2)^2 (DEFAULT_TOLERANCE for a method not named); quarter-turn
on 4 kHz data picks samples up to half a sample step (0.0125 rad) off the quarter angles, so
gravity leaks in up to 9.8 * 0.0125."""
DEFAULT_TOLERANCE = 0.03


def _tolerance(method: str) -> float:
    return TOLERANCE.get(method, DEFAULT_TOLERANCE)


def _accel_errors(est, block):
    accel, _ = truth_at(block, est.t_s)
    return est.accel_m_s2 - accel


@pytest.fixture(scope="module")
def gappy():
    """White noise with 0.5 s of samples lost at t = 3 s (a sequence-number jump)."""
    rig, block = simulate("white-noise-4k", duration_s=8.0)
    s = block.samples
    keep = (s.t_s < 3.0) | (s.t_s >= 3.5)
    cut = SampleBatch(s.t_s[keep], s.accel_m_s2[keep], s.angle_rad[keep], s.disc_rate_rad_s[keep], s.seq[keep])
    return rig, block, cut


@pytest.mark.parametrize("method", METHODS)
def test_a_gap_is_flagged_and_nothing_wrong_comes_out(gappy, method):
    rig, block, cut = gappy
    est = run(method, rig, cut)
    gap = (est.reason & Invalid.GAP) != 0
    assert gap.any()
    assert np.all((est.t_s[gap] > 2.7) & (est.t_s[gap] < 3.8))
    err = _accel_errors(est, block)
    assert np.isnan(est.accel_m_s2[gap & ~est.valid]).all()
    # every finite estimate is right, including those just after the gap
    assert np.nanmax(np.abs(err)) < 0.5
    assert est.valid[est.t_s > 4.0].all()


@pytest.mark.parametrize("method", METHODS)
def test_saturated_readings_are_flagged_and_the_other_disc_carries_the_axis(method):
    rig, block = simulate_modified("white-noise-4k", 5.0, sensors={"noise_var_m2_s4": 1e-4})
    s = block.samples
    clipped = s.accel_m_s2.copy()
    hit = (s.t_s >= 2.0) & (s.t_s < 3.0)
    clipped[hit, 2] = -rig.accel_full_scale_m_s2  # the disc-Z sensor pinned at full scale for 1 s
    est = run(method, rig, SampleBatch(s.t_s, clipped, s.angle_rad, s.disc_rate_rad_s, s.seq))
    inside = (est.t_s > 2.3) & (est.t_s < 2.7)
    assert (est.reason[inside] & Invalid.SATURATED).all()
    assert np.isnan(est.dc_m_s2[inside, 2]).all() and np.isfinite(est.dc_m_s2[inside, :2]).all()
    sat = (est.reason & Invalid.SATURATED) != 0
    assert np.all((est.t_s[sat] > 1.7) & (est.t_s[sat] < 3.3))
    err = _accel_errors(est, block)
    assert est.valid.mean() > 0.9 and np.nanmax(np.abs(err[est.t_s > 1.0])) < _tolerance(method)


@pytest.mark.parametrize("method", METHODS)
def test_a_stopped_disc_is_flagged_and_its_axes_come_from_the_other_discs(method):
    rig, block = simulate_modified("white-noise-4k", 6.0, rig={"disc_rates_rad_s": (0.0, 100.0, 100.0)},
                                   sensors={"noise_var_m2_s4": 1e-4})
    est = run(method, rig, block.samples)
    late = est.t_s > 1.0
    assert (est.reason[late] & Invalid.DISC_STOPPED).all()
    err = _accel_errors(est, block)[late]
    assert est.valid[late].all() and np.abs(err).max() < _tolerance(method)


@pytest.mark.parametrize("method", METHODS)
def test_spin_up_is_not_at_speed(method):
    """During spin-up every estimate says so (the windowed methods give nothing valid there; the
    state-space methods, whose model holds at any disc rate, may), and every valid estimate is
    right."""
    rig, block = simulate_modified("white-noise-4k", 6.0, rig={"start_from_rest": True},
                                   discs={"spin_up_tau_s": 0.5}, sensors={"noise_var_m2_s4": 1e-4})
    est = run(method, rig, block.samples)
    early = est.t_s < 0.5
    assert early.any()
    assert ((est.reason[early] & (Invalid.NOT_AT_SPEED | Invalid.DISC_STOPPED | Invalid.NOT_CONVERGED
                                  | Invalid.TOO_FEW_SAMPLES)) != 0).all()
    late = est.t_s > 4.0
    assert est.valid[late].all()
    err = _accel_errors(est, block)
    assert np.nanmax(np.abs(err[est.valid])) < _tolerance(method)


def test_reversal_transients_are_flagged():
    rig, block = simulate("rate-steps", duration_s=6.0)
    est = run("demod", rig, block.samples)
    rev = (est.reason & Invalid.REVERSING) != 0
    # every reversal (each 1.25 s) leaves about one window of flagged estimates around it
    t_rev = np.arange(1.25, 6.0, 1.25)
    near = np.min(np.abs(est.t_s[:, None] - t_rev[None, :]), axis=1)
    assert np.all(near[rev] < 0.15) and all(rev[np.abs(est.t_s - tr) < 0.05].all() for tr in t_rev)
    assert np.isnan(est.accel_m_s2[rev]).all()


def _cut(block, t0_s: float, rows: int) -> SampleBatch:
    """The samples with `rows` consecutive rows from t0_s on lost (a sequence-number jump)."""
    s = block.samples
    i0 = int(np.searchsorted(s.t_s, t0_s))
    keep = np.ones(len(s), bool)
    keep[i0:i0 + rows] = False
    return SampleBatch(s.t_s[keep], s.accel_m_s2[keep], s.angle_rad[keep], s.disc_rate_rad_s[keep], s.seq[keep])


@pytest.mark.parametrize("rows, flagged", [(1, False), (50, False), (70, True)])
def test_demod_tolerates_a_gap_shorter_than_a_quarter_turn(rows, flagged):
    """8-turn windows of 2011 samples at 100 rad/s and 4 kHz: a quarter turn is 62.8 samples. A run
    of 50 lost samples (1.25 rad, 2.5 % of a window) leaves every window valid and accurate; 70 (1.75
    rad, 3.5 %) is over a quarter turn: the windows that hold it are GAP, the others valid."""
    rig, block = simulate_modified("white-noise-4k", 6.0, sensors={"noise_var_m2_s4": 1e-4})
    cut = _cut(block, 3.0, rows)
    est = run("demod", rig, cut, window_turns=8)
    late = est.t_s > 1.0
    gap = (est.reason & Invalid.GAP) != 0
    span_s = 8 * 2 * np.pi / 100.0
    near = np.abs(est.t_s - 3.0) < 0.5 * span_s - 0.02
    if flagged:
        assert gap[near].all() and not est.valid[near].any()
        assert np.all(np.abs(est.t_s[gap] - 3.0) < 0.5 * span_s + 0.02)
    else:
        assert not gap.any() and est.valid[late].all()
    err = _accel_errors(est, block)[late & est.valid]
    assert np.abs(err).max() < TOLERANCE["demod"]
    # max_lost_fraction = 0: any lost sample makes its windows GAP
    strict = run("demod", rig, cut, window_turns=8, max_lost_fraction=0.0)
    assert ((strict.reason[near] & Invalid.GAP) != 0).all()


@pytest.mark.parametrize("scene, rig_keys", [("white-noise-4k", {}), ("white-noise-4k", {"spin_up_tau_s": 1.0})])
@pytest.mark.parametrize("params", [{}, {"window_turns": 1, "rate_hz": 1000.0}, {"window_turns": 10, "rate_hz": 7.0}])
def test_demod_estimates_refer_to_instants_inside_the_data(scene, rig_keys, params):
    """Before its first window is full an estimate (all NaN, TOO_FEW_SAMPLES) is labelled half a nominal
    window back, but never before the first sample (the middle of the data so far); t_s never decreases."""
    rig, block = simulate_modified(scene, 6.0, rig=rig_keys)
    s = block.samples
    for start_s in (0.0, 100.0):
        batch = SampleBatch(s.t_s + start_s, s.accel_m_s2, s.angle_rad, s.disc_rate_rad_s, s.seq)
        est = run_chunked("demod", rig, batch, [1, 7, 333, 4000], **params)
        assert len(est) > 5 and (est.reason[0] & Invalid.TOO_FEW_SAMPLES)
        assert est.t_s[0] >= batch.t_s[0] and est.t_s[-1] <= batch.t_s[-1]
        assert np.all(np.diff(est.t_s) >= 0)
        assert est.valid.any()
