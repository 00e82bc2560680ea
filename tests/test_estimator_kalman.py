"""The Kalman filter's covariance stays symmetric positive definite over a million steps; its 2 theta
states take cross-axis body rates out of the acceleration."""
from __future__ import annotations

import numpy as np
import pytest

from estimator import make_estimator
from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

RIG = RigInfo(odr_hz=4000.0)


def _rows(first: int, n: int, rng) -> SampleBatch:
    i = np.arange(first, first + n)
    t = i / 4000.0
    w = np.array([100.0, -100.0, 130.0])
    theta = np.mod(np.outer(t, w) + [0.1, 0.2, 0.3], 2 * np.pi)
    a = np.array([0.3, -0.2, 9.8])
    y = np.empty((n, 3))
    for d in range(3):
        p, q = (d + 1) % 3, (d + 2) % 3
        y[:, d] = a[p] * np.cos(theta[:, d]) + a[q] * np.sin(theta[:, d]) + 0.3 - 0.005 * w[d] ** 2
    y += rng.normal(0.0, 0.1, y.shape)
    return SampleBatch(t, y, theta, np.tile(w, (n, 1)), i.astype(np.int64))


@pytest.mark.parametrize("params", [{}, {"accel_process_noise": 1e-6, "bias_process_noise": 1e-7,
                                        "noise_var_m2_s4": 1e-6, "initial_var_m2_s4": 1e4},
                                    {"harmonics_2w": True, "harmonic_process_noise": 1e-7}])
def test_covariance_stays_symmetric_positive_definite_for_a_million_steps(params):
    est = make_estimator("kalman", RIG, **params)
    rng = np.random.default_rng(2)
    chunk = 50_000
    smallest = []
    for k in range(20):
        out = est.update(_rows(k * chunk, chunk, rng))
        p = est.covariance
        assert np.array_equal(p, p.T)
        eig = np.linalg.eigvalsh(p)
        assert eig.min() > 0.0, (k, eig)
        smallest.append(eig.min())
        assert np.isfinite(out.accel_m_s2[out.valid]).all()
    # it settles rather than creeping towards zero or infinity
    assert smallest[-1] == pytest.approx(smallest[-5], rel=0.2)
    late = out.accel_m_s2[out.valid]
    assert np.abs(late.mean(axis=0) - [0.3, -0.2, 9.8]).max() < 0.01


def test_the_2_theta_states_keep_cross_axis_body_rates_out_of_the_acceleration():
    """A body rate O about two disc axes adds r O_p O_q sin 2 theta and r (O_p^2 - O_q^2)/2 cos 2 theta
    to a disc's reading (0.08 and 0.06 m/s^2 here, r = 5 mm): with harmonics_2w the filter estimates
    them and the acceleration is as accurate as at rest; without, they leak into it."""
    rng = np.random.default_rng(4)
    n = 40_000
    i = np.arange(n)
    t = i / 4000.0
    w = np.array([100.0, -100.0, 130.0])
    om = np.array([5.0, 3.0, -4.0])
    r = RIG.radius_m[0]
    theta = np.mod(np.outer(t, w) + [0.1, 0.2, 0.3], 2 * np.pi)
    a = np.array([0.3, -0.2, 9.8])
    errors = {}
    for rate in (np.zeros(3), om):
        y = np.empty((n, 3))
        for d in range(3):
            p, q = (d + 1) % 3, (d + 2) % 3
            y[:, d] = (a[p] * np.cos(theta[:, d]) + a[q] * np.sin(theta[:, d]) + 0.3
                       - r * (w[d] + rate[d]) ** 2 - r * (rate[p] ** 2 + rate[q] ** 2) / 2
                       + r * (rate[p] ** 2 - rate[q] ** 2) / 2 * np.cos(2 * theta[:, d])
                       + r * rate[p] * rate[q] * np.sin(2 * theta[:, d]))
        y += rng.normal(0.0, 0.1, y.shape)
        batch = SampleBatch(t, y, theta, np.tile(w, (n, 1)), i.astype(np.int64))
        for on in (False, True):
            out = make_estimator("kalman", RIG, harmonics_2w=on).update(batch)
            late = out.valid & (out.t_s > 2.0)
            errors[(bool(rate.any()), on)] = np.sqrt(np.mean((out.accel_m_s2[late] - a) ** 2))
    assert errors[(True, True)] < 1.1 * errors[(False, True)]
    assert errors[(False, True)] < 1.1 * errors[(False, False)]  # the two extra states cost little at rest
    assert errors[(True, False)] > 2.0 * errors[(False, False)]
