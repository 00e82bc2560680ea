"""The rig's state-space model, compiled: process model (prediction) and each disc's block
measurement (what its reading is, as a function of the state, and the Jacobian), and the
filter's measurement updates.

Disc d at angle theta, radius r, centre c (body frame), disc rate w relative to the body, body
rate Omega, angular acceleration alpha, specific force f at the body origin, bias b:
    y + r w^2 = (f + alpha x c + Omega (Omega.c) - |Omega|^2 c)_p cos theta + (...)_q sin theta
                + b - 2 r w Omega_k - r Omega_k^2 - r (Omega_p^2 + Omega_q^2) / 2
                + r (Omega_p^2 - Omega_q^2) / 2 cos 2 theta + r Omega_p Omega_q sin 2 theta + noise
(the radial sensor's exact kinematics: docs/estimators.md). Over a block, f, Omega and b move
linearly with their derivatives, which gives the tau terms of the basis.

Process model: nine (value, derivative) pairs, each v' = d - v / tau_v + noise_v,
d' = -d / tau_d + noise_d, discretised as v += dt d (v and d each decayed by exp(-dt / tau)) with
the integrated-random-walk covariance of intensity q_d plus q_v^2 dt on the value.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .layout import FASTMATH, NB, NX, PAIR_FIRST

_PAIR_FIRST = np.array(PAIR_FIRST, np.int64)


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def predict(x, p, dt, tau_v, tau_d, q_v, q_d, m):
    """x, P advanced by dt in place; m (NX, NX) is scratch and holds Phi P on return."""
    n = x.shape[0]
    for a in range(n):
        for b in range(n):
            m[a, b] = p[a, b]
    for k in range(_PAIR_FIRST.shape[0]):
        i = _PAIR_FIRST[k]
        j = i + 3
        av = math.exp(-dt / tau_v[k]) if tau_v[k] > 0.0 else 1.0
        ad = math.exp(-dt / tau_d[k]) if tau_d[k] > 0.0 else 1.0
        x[i] = av * x[i] + dt * x[j]
        x[j] = ad * x[j]
        for b in range(n):  # rows: m = Phi P
            ri = av * m[i, b] + dt * m[j, b]
            m[j, b] = ad * m[j, b]
            m[i, b] = ri
    for a in range(n):
        for b in range(n):
            p[a, b] = m[a, b]
    for k in range(_PAIR_FIRST.shape[0]):
        i = _PAIR_FIRST[k]
        j = i + 3
        av = math.exp(-dt / tau_v[k]) if tau_v[k] > 0.0 else 1.0
        ad = math.exp(-dt / tau_d[k]) if tau_d[k] > 0.0 else 1.0
        for a in range(n):  # columns: P = m Phi^T
            ci = av * p[a, i] + dt * p[a, j]
            p[a, j] = ad * p[a, j]
            p[a, i] = ci
    for k in range(_PAIR_FIRST.shape[0]):
        i = _PAIR_FIRST[k]
        j = i + 3
        q = q_d[k] * q_d[k]
        p[i, i] += q * dt * dt * dt / 3.0 + q_v[k] * q_v[k] * dt
        p[i, j] += q * dt * dt / 2.0
        p[j, i] += q * dt * dt / 2.0
        p[j, j] += q * dt


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def measurement(x, d, radius, centre, w, wdot, h, inv_tau_om, quadratic, beta, jac):
    """beta (NB,): disc d's basis coefficients for state x over a block of half-length h (s) with
    mean disc rate w and its slope wdot; jac (NB, NX) their Jacobian. The body's angular
    acceleration is dOmega/dt = alpha - Omega / tau_om (the process model's mean reversion).

    Without `quadratic`, the terms of second order in the body rate (the centripetal parts, the
    2 theta terms, the lever arms' Omega x (Omega x c)) are left out of beta and the Jacobian.
    Linearised about a rate that nothing has pinned down (no rest, no reversal yet), they would
    make up information that is not there, and evaluated at such a rate they feed its error back
    into the force and the biases: the filter would talk itself into a wrong, confident rate, or
    diverge. Their size there (r Omega^2, |c| Omega^2) is left to the misfit test."""
    k = d
    p = (d + 1) % 3
    q = (d + 2) % 3
    r = radius[d]
    c = (centre[d, 0], centre[d, 1], centre[d, 2])
    om = (x[6], x[7], x[8])
    # angular acceleration (alpha less the mean reversion): what the kinematics see
    al = (x[9] - inv_tau_om * x[6], x[10] - inv_tau_om * x[7], x[11] - inv_tau_om * x[8])
    oc = om[0] * c[0] + om[1] * c[1] + om[2] * c[2]
    ac = al[0] * c[0] + al[1] * c[1] + al[2] * c[2]
    oa = om[0] * al[0] + om[1] * al[1] + om[2] * al[2]
    oo = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
    axc = (al[1] * c[2] - al[2] * c[1], al[2] * c[0] - al[0] * c[2], al[0] * c[1] - al[1] * c[0])
    # Jacobians with respect to Omega (taken at fixed angular acceleration) and the angular
    # acceleration, mapped onto the states at the end
    q2 = 1.0 if quadratic else 0.0
    j_om = np.zeros((NB, 3))
    j_al = np.zeros((NB, 3))
    for a in range(NB):
        for b in range(NX):
            jac[a, b] = 0.0
    for row, ax in ((0, p), (1, q)):
        beta[row] = x[ax] + axc[ax] + q2 * (om[ax] * oc - oo * c[ax])
        beta[row + 2] = h * (x[3 + ax] + q2 * (al[ax] * oc + om[ax] * ac - 2.0 * oa * c[ax]))
        jac[row, ax] = 1.0
        jac[row + 2, 3 + ax] = h
        for j in range(3):
            if not quadratic:
                continue
            dl_dom = (oc if j == ax else 0.0) + om[ax] * c[j] - 2.0 * c[ax] * om[j]
            j_om[row, j] = dl_dom
            j_om[row + 2, j] = h * (al[ax] * c[j] + (ac if j == ax else 0.0) - 2.0 * c[ax] * al[j])
            j_al[row + 2, j] = h * dl_dom  # d(lever rate)/d(angular acceleration) = d(lever)/d(Omega)
        # d(alpha x c)/d(alpha): row ax of the cross-product matrix
        j_al[row, (ax + 1) % 3] += c[(ax + 2) % 3]
        j_al[row, (ax + 2) % 3] -= c[(ax + 1) % 3]
    ok, op, oq = om[k], om[p], om[q]
    ak, ap, aq = al[k], al[p], al[q]
    beta[4] = x[12 + d] - 2.0 * r * w * ok - q2 * (r * ok * ok + 0.5 * r * (op * op + oq * oq))
    jac[4, 12 + d] = 1.0
    j_om[4, k] = -2.0 * r * (w + q2 * ok)
    j_om[4, p] = -q2 * r * op
    j_om[4, q] = -q2 * r * oq
    beta[5] = h * (x[15 + d] - 2.0 * r * (w * ak + wdot * ok) - q2 * (2.0 * r * ok * ak + r * (op * ap + oq * aq)))
    jac[5, 15 + d] = h
    j_om[5, k] = -2.0 * r * h * (wdot + q2 * ak)
    j_al[5, k] = -2.0 * r * h * (w + q2 * ok)
    j_om[5, p] = -q2 * r * h * ap
    j_om[5, q] = -q2 * r * h * aq
    j_al[5, p] = -q2 * r * h * op
    j_al[5, q] = -q2 * r * h * oq
    beta[6] = q2 * 0.5 * r * (op * op - oq * oq)
    j_om[6, p] = q2 * r * op
    j_om[6, q] = -q2 * r * oq
    beta[7] = q2 * r * op * oq
    j_om[7, p] = q2 * r * oq
    j_om[7, q] = q2 * r * op
    for a in range(NB):
        for j in range(3):
            jac[a, 6 + j] = j_om[a, j] - inv_tau_om * j_al[a, j]
            jac[a, 9 + j] = j_al[a, j]


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def _solve(a, rhs):
    """Solve a z = rhs in place (Gaussian elimination, partial pivoting): a is destroyed, rhs
    becomes z. Returns log |det a| (-inf if singular)."""
    n = a.shape[0]
    m = rhs.shape[1]
    logdet = 0.0
    for col in range(n):
        piv = col
        best = abs(a[col, col])
        for r in range(col + 1, n):
            if abs(a[r, col]) > best:
                best = abs(a[r, col])
                piv = r
        if best == 0.0:
            return -np.inf
        if piv != col:
            for j in range(n):
                a[col, j], a[piv, j] = a[piv, j], a[col, j]
            for j in range(m):
                rhs[col, j], rhs[piv, j] = rhs[piv, j], rhs[col, j]
        logdet += math.log(best)
        inv = 1.0 / a[col, col]
        for r in range(col + 1, n):
            f = a[r, col] * inv
            if f != 0.0:
                for j in range(col + 1, n):
                    a[r, j] -= f * a[col, j]
                for j in range(m):
                    rhs[r, j] -= f * rhs[col, j]
    for col in range(n - 1, -1, -1):
        inv = 1.0 / a[col, col]
        for j in range(m):
            s = rhs[col, j]
            for k in range(col + 1, n):
                s -= a[col, k] * rhs[k, j]
            rhs[col, j] = s * inv
    return logdet


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def update_disc(x, p, gram, proj, syy, count, var, beta, jac, x_lin, use_lin, work_u, work_s, work_a, work_z):
    """One disc's block in information form: P <- P - P B' (var I + G S)^-1 G B P with S = B P B',
    x <- x + P B' (var I + G S)^-1 (g - G beta). beta, jac are the measurement at the linearisation
    point (x itself, or x_lin when use_lin). Returns (normalised innovation, log-likelihood) of
    the block's `count` samples given the prediction."""
    n = x.shape[0]
    # linearised prediction of the coefficients at x
    if use_lin:
        for a in range(NB):
            s = beta[a]
            for b in range(n):
                s += jac[a, b] * (x[b] - x_lin[b])
            beta[a] = s
    # U = P B'
    for a in range(n):
        for j in range(NB):
            s = 0.0
            for b in range(n):
                jb = jac[j, b]
                if jb != 0.0:
                    s += p[a, b] * jb
            work_u[a, j] = s
    # S = B U
    for i in range(NB):
        for j in range(NB):
            s = 0.0
            for b in range(n):
                jb = jac[i, b]
                if jb != 0.0:
                    s += jb * work_u[b, j]
            work_s[i, j] = s
    # A = var I + G S; rhs = [e | G U']
    for i in range(NB):
        for j in range(NB):
            s = 0.0
            for k in range(NB):
                s += gram[i, k] * work_s[k, j]
            work_a[i, j] = s + (var if i == j else 0.0)
    rr = syy
    for i in range(NB):
        gb = 0.0
        for k in range(NB):
            gb += gram[i, k] * beta[k]
        work_z[i, 0] = proj[i] - gb
        rr += beta[i] * gb - 2.0 * proj[i] * beta[i]
        for a in range(n):
            s = 0.0
            for k in range(NB):
                s += gram[i, k] * work_u[a, k]
            work_z[i, 1 + a] = s
    e = np.empty(NB)
    for i in range(NB):
        e[i] = work_z[i, 0]
    logdet = _solve(work_a, work_z)
    # quadratic form of the innovations: (rr - e' S A^-1 e) / var
    se = 0.0
    for i in range(NB):
        s = 0.0
        for j in range(NB):
            s += work_s[i, j] * work_z[j, 0]
        se += e[i] * s
    quad = (rr - se) / var
    ll = -0.5 * (count * math.log(var) + logdet - NB * math.log(var) + quad)
    for a in range(n):
        s = 0.0
        for j in range(NB):
            s += work_u[a, j] * work_z[j, 0]
        x[a] += s
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for j in range(NB):
                s += work_u[a, j] * work_z[j, 1 + b]
            v = p[a, b] - s
            p[a, b] = v
            p[b, a] = v
    return quad, ll


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def update_zero(x, p, first, last, var):
    """States first..last-1 measured as 0 with variance var (at rest; or a weak prior)."""
    n = x.shape[0]
    u = np.empty(n)
    for i in range(first, last):
        s = p[i, i] + var
        innov = -x[i]
        for a in range(n):
            u[a] = p[a, i]
        for a in range(n):
            x[a] += u[a] / s * innov
        for a in range(n):
            ua = u[a] / s
            for b in range(n):
                p[a, b] -= ua * u[b]
