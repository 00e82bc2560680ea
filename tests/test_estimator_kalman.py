"""The Kalman filter's covariance stays symmetric positive definite over a million steps."""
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
                                        "noise_var_m2_s4": 1e-6, "initial_var_m2_s4": 1e4}])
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
