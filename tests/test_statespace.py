"""The state-space model behind `smoother` and `kalman`: its measurement is the simulator's
kinematics (lever arms, cross-axis rates, any disc rate), its Jacobian is the derivative of it,
its covariance stays symmetric positive definite, the live filter at a long lag is the smoother,
the filter at lag 0 is causal, and the estimates refer to the grid instants."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator import Estimates, make_estimator
from estimator.statespace.blockstats import Blocks, BlockStream
from estimator.statespace.engine import FilterState, Model, run_forward
from estimator.statespace.layout import NB, NX
from estimator.statespace.model import measurement
from estimator.statespace.params import StateSpaceParams
from estimator_support import SCENES, simulate_modified
from mock_hw.model import Simulator, load_scene
from mock_hw.model.scene import SensorConfig
from mock_hw.model.sources import make_motion

CENTRES = [[0.03, -0.04, 0.05], [-0.02, 0.05, 0.03], [0.04, 0.03, -0.05]]


def _basis(theta, tau):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([c, s, tau * c, tau * s, 1.0, tau, np.cos(2 * theta), np.sin(2 * theta)])


def _lever_scene(name: str, duration_s: float):
    """A shipped scene with the disc centres 3-5 cm off the origin (true and nominal), error-free
    sensors, the discs spinning up from rest."""
    scene = load_scene(SCENES / f"{name}.toml").with_overrides(duration_s=duration_s)
    quiet = SensorConfig()
    return dataclasses.replace(
        scene, rig=dataclasses.replace(scene.rig, centre_m=tuple(map(tuple, CENTRES)), start_from_rest=True),
        discs=tuple(dataclasses.replace(d, centre_m=tuple(c), spin_up_tau_s=0.3) for d, c in zip(scene.discs, CENTRES)),
        sensors=(quiet, quiet, quiet))


def test_the_measurement_is_the_simulators_kinematics():
    """A quadcopter flight with the disc centres off the origin and the discs spinning up: the
    model's prediction of every reading from the true state is the reading."""
    scene = _lever_scene("quadcopter", 3.0)
    sim = Simulator(scene)
    rig, s = sim.rig_info(), sim.next_until(scene.duration_s).samples
    truth = make_motion(scene.motion, scene.seed).at(s.t_s)
    radius, centre = np.asarray(rig.radius_m), np.ascontiguousarray(rig.centre_m, float)
    beta, jac = np.empty(NB), np.empty((NB, NX))
    worst = 0.0
    for i in range(0, len(s), 401):
        x = np.zeros(NX)
        x[0:3], x[6:9], x[9:12] = truth.f0[:, i], truth.omega[:, i], truth.alpha[:, i]
        for d in range(3):
            w = s.disc_rate_rad_s[i, d]
            measurement(x, d, radius, centre, w, 0.0, 1.0, 0.0, True, beta, jac)
            y = s.accel_m_s2[i, d] + radius[d] * w * w
            worst = max(worst, abs(_basis(s.angle_rad[i, d], 0.0) @ beta - y))
    assert worst < 1e-9


@pytest.mark.parametrize("inv_tau", [0.0, 0.5])
def test_the_jacobian_is_the_derivative_of_the_measurement(inv_tau):
    rng = np.random.default_rng(3)
    radius, centre = np.array([0.005, 0.006, 0.004]), np.array(CENTRES)
    beta, jac, b1, b2, j_ = np.empty(NB), np.empty((NB, NX)), np.empty(NB), np.empty(NB), np.empty((NB, NX))
    for _ in range(5):
        x = rng.normal(0.0, 2.0, NX)
        for d in range(3):
            measurement(x, d, radius, centre, 120.0, -30.0, 0.004, inv_tau, True, beta, jac)
            num = np.empty((NB, NX))
            for k in range(NX):
                dx = np.zeros(NX)
                dx[k] = 1e-6
                measurement(x + dx, d, radius, centre, 120.0, -30.0, 0.004, inv_tau, True, b1, j_)
                measurement(x - dx, d, radius, centre, 120.0, -30.0, 0.004, inv_tau, True, b2, j_)
                num[:, k] = (b1 - b2) / 2e-6
            np.testing.assert_allclose(jac, num, atol=1e-7)


def test_the_covariance_stays_symmetric_positive_definite_over_a_long_run():
    """250 s of 4 kHz rows (31 000 blocks) of a rate-table scene with spin reversal."""
    rig, block = simulate_modified("rate-steps-bias", 250.0)
    p = StateSpaceParams()
    stream = BlockStream(rig.radius_m, p.saturation_level_m_s2(rig), p.block_s, p.gap_s(rig))
    blocks = Blocks.concat([stream.push(block.samples), stream.flush()])
    model = Model.build(rig, p, np.full(3, 1e-4), 3.0, p.angular_jerk_density)
    state = FilterState.start(model)
    for start in range(0, len(blocks), 5000):
        f = run_forward(model, blocks.sub(slice(start, start + 5000)), np.zeros(min(5000, len(blocks) - start), bool),
                        state)
        cov = f.p[-1]
        assert np.array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0


def _fixed(method, rig, samples, **params):
    est = make_estimator(method, rig, noise_var_m2_s4=1e-4, jerk_density=20.0, rest=False, **params)
    return Estimates.concat([est.update(samples.slice(i, i + 3000)) for i in range(0, len(samples), 3000)]
                            + [est.finish()])


def test_the_live_filter_at_a_long_lag_is_the_smoother():
    rig, block = simulate_modified("quadcopter", 8.0, sensors={"noise_var_m2_s4": 1e-4})
    smooth = _fixed("smoother", rig, block.samples, iterate=False)  # one pass, as the live filter
    live = _fixed("kalman", rig, block.samples, lag_s=10.0, robust_factor=0.0)  # as the smoother's filter
    assert len(live) == len(smooth) > 700
    np.testing.assert_array_equal(live.t_s, smooth.t_s)
    np.testing.assert_allclose(live.accel_m_s2, smooth.accel_m_s2, atol=1e-9)


def test_the_filter_at_lag_zero_uses_no_later_sample():
    rig, block = simulate_modified("quadcopter", 4.0, sensors={"noise_var_m2_s4": 1e-4})
    s = block.samples
    later = s.t_s >= 2.0
    changed = s.accel_m_s2.copy()
    changed[later] += 3.0
    other = type(s)(s.t_s, changed, s.angle_rad, s.disc_rate_rad_s, s.seq)
    a, b = _fixed("kalman", rig, s, lag_s=0.0), _fixed("kalman", rig, other, lag_s=0.0)
    before = a.t_s < 2.0 - 0.01  # the block that holds t = 2 s starts up to a block earlier
    assert before.sum() > 150
    np.testing.assert_array_equal(a.accel_m_s2[before], b.accel_m_s2[before])
    assert not np.allclose(a.accel_m_s2[~before], b.accel_m_s2[~before], equal_nan=True)


@pytest.mark.parametrize("method", ["smoother", "kalman"])
def test_estimates_refer_to_the_grid_instants(method):
    rig, block = simulate_modified("white-noise-4k", 3.0, sensors={"noise_var_m2_s4": 1e-4})
    est = _fixed(method, rig, block.samples, rate_hz=50.0)
    k = est.t_s * 50.0
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert est.t_s[0] >= block.samples.t_s[0] and est.t_s[-1] <= block.samples.t_s[-1]
