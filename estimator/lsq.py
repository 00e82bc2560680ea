"""Least-squares fit of [cos, sin, 1] (optionally + [cos 2, sin 2]) per disc over windows, from
block-anchored running sums: O(1) work per sample, and no cancellation however long the run.

Per sample and disc the running sums hold cos k theta, sin k theta (k = 1..2, or 1..4 with the
2 theta terms), y, y cos theta, y sin theta (, y cos 2 theta, y sin 2 theta) and y^2. They restart
at zero every BLOCK samples (counted from the start of the stream), so a window's sum is a
difference of numbers no larger than one block's sum.
"""
from __future__ import annotations

import numba
import numpy as np

from .trig import sincos

BLOCK = 8192


def n_terms(harmonics_2w: bool) -> int:
    return 14 if harmonics_2w else 8


def n_basis(harmonics_2w: bool) -> int:
    return 5 if harmonics_2w else 3


@numba.njit(cache=True)
def running_sums(angle, accel, abs0, acc, h2, out):
    """out[i, d, :] = sums over the rows of i's block up to i; acc (3, nterm) carries across calls."""
    nt = acc.shape[1]
    for i in range(angle.shape[0]):
        if (abs0 + i) % BLOCK == 0:
            for d in range(3):
                for k in range(nt):
                    acc[d, k] = 0.0
        for d in range(3):
            s1, c1 = sincos(angle[i, d])
            y = accel[i, d]
            c2 = (c1 - s1) * (c1 + s1)
            s2 = 2.0 * c1 * s1
            a = acc[d]
            if h2:
                c3 = c2 * c1 - s2 * s1
                s3 = s2 * c1 + c2 * s1
                c4 = c2 * c2 - s2 * s2
                s4 = 2.0 * c2 * s2
                a[0] += c1
                a[1] += s1
                a[2] += c2
                a[3] += s2
                a[4] += c3
                a[5] += s3
                a[6] += c4
                a[7] += s4
                a[8] += y
                a[9] += y * c1
                a[10] += y * s1
                a[11] += y * c2
                a[12] += y * s2
                a[13] += y * y
            else:
                a[0] += c1
                a[1] += s1
                a[2] += c2
                a[3] += s2
                a[4] += y
                a[5] += y * c1
                a[6] += y * s1
                a[7] += y * y
            for k in range(nt):
                out[i, d, k] = a[k]


@numba.njit(cache=True)
def window_sums(r, abs0, s, e, out):
    """out[m, d, :] = sums over rows s[m, d]..e[m] (inclusive) from block-anchored running sums r."""
    nt = r.shape[2]
    for m in range(e.shape[0]):
        ei = e[m]
        for d in range(3):
            si = s[m, d]
            for k in range(nt):
                out[m, d, k] = r[ei, d, k]
            bs = (abs0 + si) // BLOCK
            be = (abs0 + ei) // BLOCK
            at_block_start = (abs0 + si) % BLOCK == 0
            if bs == be:
                if not at_block_start:
                    for k in range(nt):
                        out[m, d, k] -= r[si - 1, d, k]
            else:
                end = (bs + 1) * BLOCK - 1 - abs0
                for k in range(nt):
                    part = r[end, d, k]
                    if not at_block_start:
                        part -= r[si - 1, d, k]
                    out[m, d, k] += part
                for b in range(bs + 1, be):
                    end = (b + 1) * BLOCK - 1 - abs0
                    for k in range(nt):
                        out[m, d, k] += r[end, d, k]


@numba.njit(cache=True)
def fit(sums, count, h2, noise_var, coef, var, ok):
    """Solve the normal equations of every window.

    sums (M, 3, nterm), count (M, 3) samples per window. Outputs: coef (M, 3, p) in the order
    [cos, sin, DC(, cos 2, sin 2)], var (M, 3, p) their variances (noise variance from the
    residuals unless noise_var > 0), ok (M, 3) False where the fit is under-determined or singular.
    """
    p = 5 if h2 else 3
    g = np.zeros((p, p))
    rhs = np.zeros(p)
    low = np.zeros((p, p))
    for m in range(sums.shape[0]):
        for d in range(3):
            n = float(count[m, d])
            q = sums[m, d]
            ok[m, d] = False
            for k in range(p):
                coef[m, d, k] = np.nan
                var[m, d, k] = np.nan
            if count[m, d] < p + (0 if noise_var > 0 else 1):
                continue
            if h2:
                c1, s1, c2, s2, c3, s3, c4, s4 = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7]
                rhs[0], rhs[1], rhs[2], rhs[3], rhs[4] = q[9], q[10], q[8], q[11], q[12]
                yy = q[13]
            else:
                c1, s1, c2, s2 = q[0], q[1], q[2], q[3]
                rhs[0], rhs[1], rhs[2] = q[5], q[6], q[4]
                yy = q[7]
            g[0, 0] = 0.5 * (n + c2)
            g[0, 1] = 0.5 * s2
            g[1, 1] = 0.5 * (n - c2)
            g[0, 2] = c1
            g[1, 2] = s1
            g[2, 2] = n
            if h2:
                g[0, 3] = 0.5 * (c1 + c3)
                g[0, 4] = 0.5 * (s3 + s1)
                g[1, 3] = 0.5 * (s3 - s1)
                g[1, 4] = 0.5 * (c1 - c3)
                g[2, 3] = c2
                g[2, 4] = s2
                g[3, 3] = 0.5 * (n + c4)
                g[3, 4] = 0.5 * s4
                g[4, 4] = 0.5 * (n - c4)
            for a in range(p):
                for b in range(a):
                    g[a, b] = g[b, a]
            # Cholesky G = L L^T; a pivot that loses 10 digits means the basis is degenerate
            good = True
            for a in range(p):
                acc = g[a, a]
                for k in range(a):
                    acc -= low[a, k] * low[a, k]
                if not (acc > 1e-10 * g[a, a]):
                    good = False
                    break
                low[a, a] = np.sqrt(acc)
                for b in range(a + 1, p):
                    acc2 = g[b, a]
                    for k in range(a):
                        acc2 -= low[b, k] * low[a, k]
                    low[b, a] = acc2 / low[a, a]
            if not good:
                continue
            beta = _chol_solve(low, rhs, p)
            if noise_var > 0:
                s2n = noise_var
            else:
                rss = yy
                for k in range(p):
                    rss -= beta[k] * rhs[k]
                s2n = max(rss, 0.0) / (n - p)
            for k in range(p):
                coef[m, d, k] = beta[k]
                unit = np.zeros(p)
                unit[k] = 1.0
                var[m, d, k] = s2n * _chol_solve(low, unit, p)[k]
            ok[m, d] = True


@numba.njit(cache=True)
def _chol_solve(low, b, p):
    z = np.empty(p)
    for a in range(p):
        acc = b[a]
        for k in range(a):
            acc -= low[a, k] * z[k]
        z[a] = acc / low[a, a]
    x = np.empty(p)
    for a in range(p - 1, -1, -1):
        acc = z[a]
        for k in range(a + 1, p):
            acc -= low[k, a] * x[k]
        x[a] = acc / low[a, a]
    return x
