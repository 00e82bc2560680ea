"""At-rest stretches, found from the data: a window of blocks is at rest when every disc's
readings over it fit a constant state (cos, sin, 1, cos 2 theta, sin 2 theta with fixed
coefficients) to within the noise plus a vibration allowance, and the 2 theta terms, which a
body rate of any direction puts on at least two discs, are within the noise. At rest the filter
is told Omega = 0, which calibrates each disc's bias (see docs/estimators.md, "Rate without
gyros")."""
from __future__ import annotations

import numpy as np

from .blockstats import Blocks

SUB = (0, 1, 4, 6, 7)
"""The constant-state basis inside the block basis: cos, sin, 1, cos 2 theta, sin 2 theta."""
_IU = np.triu_indices(len(SUB))
CHI2_2THETA = 30.0
"""Largest (2 theta amplitude)^2 / its noise variance at rest (chi-square, 2 degrees of freedom:
one false alarm in 3 million windows)."""


def constant_fit_stats(blocks: Blocks) -> np.ndarray:
    """(K, 3, 22) per block and disc: the constant-state basis' Gram (upper triangle, 15), its
    projections (5), the sum of squares and the count; sums over blocks are window statistics."""
    sub = np.array(SUB)
    g = blocks.gram[:, :, sub][:, :, :, sub][:, :, _IU[0], _IU[1]]
    return np.concatenate([g, blocks.proj[:, :, sub], blocks.syy[:, :, None],
                           blocks.count[:, :, None].astype(float)], axis=2)


def constant_fit(sums: np.ndarray):
    """(coefficients (M, 3, 5), residual sum of squares (M, 3), counts (M, 3)) of the
    constant-state fit of each window's summed statistics (M, 3, 22)."""
    m = sums.shape[0]
    n5 = len(SUB)
    gram = np.zeros((m, 3, n5, n5))
    gram[:, :, _IU[0], _IU[1]] = sums[:, :, :15]
    gram = gram + np.triu(gram, 1).swapaxes(-1, -2)
    proj, syy, n = sums[:, :, 15:20], sums[:, :, 20], sums[:, :, 21]
    scale = np.maximum(np.trace(gram, axis1=2, axis2=3), 1e-300)[..., None, None] * 1e-12
    beta = np.linalg.solve(gram + scale * np.eye(n5), proj[..., None])[..., 0]
    return beta, syy - np.einsum("mdi,mdi->md", proj, beta), n


def window_test(sums: np.ndarray, var: np.ndarray, vibration_m_s2: float, z: float = 5.0) -> np.ndarray:
    """(M,) bool: each window's summed statistics (M, 3, 22) pass the rest test."""
    n5 = len(SUB)
    beta, resid, n = constant_fit(sums)
    ok = (n > 4 * n5).all(axis=1)
    dof = np.maximum(n - n5, 1.0)
    v = var[None, :] + vibration_m_s2 ** 2  # vibration counts as noise, in both tests
    steady = resid / dof <= v * (1.0 + z * np.sqrt(2.0 / dof))
    amp2 = beta[:, :, 3] ** 2 + beta[:, :, 4] ** 2
    no_rate = amp2 <= CHI2_2THETA * 2.0 * v / np.maximum(n, 1.0)  # each 2 theta term: variance 2 var / n
    return ok & (steady & no_rate).all(axis=1)


def rest_blocks(blocks: Blocks, var: np.ndarray, window_s: float, vibration_m_s2: float) -> np.ndarray:
    """(K,) bool: blocks inside at least one window of about window_s that passes the rest test."""
    k = len(blocks)
    if k == 0:
        return np.zeros(0, bool)
    stats = constant_fit_stats(blocks)
    csum = np.concatenate([np.zeros((1,) + stats.shape[1:]), np.cumsum(stats, axis=0)])
    t = blocks.t_s
    ends = np.searchsorted(t, t + window_s, side="left")
    starts = np.arange(k)
    full = ends < k  # windows that fit in the record; gaps inside a window make it fail
    passed = np.zeros(k, bool)
    idx = starts[full]
    if len(idx):
        sums = csum[ends[idx]] - csum[idx]
        gaps = np.cumsum(blocks.gap_before)
        no_gap = gaps[ends[idx] - 1] == gaps[idx]
        passed[idx] = window_test(sums, var, vibration_m_s2) & no_gap
    # a block is at rest if a passing window covers it
    cover = np.zeros(k + 1, int)
    np.add.at(cover, starts[passed], 1)
    np.add.at(cover, ends[passed], -1)
    return np.cumsum(cover)[:k] > 0
