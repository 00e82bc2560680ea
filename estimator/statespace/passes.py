"""The compiled passes over blocks: the forward filter (recording the filtered state and its
covariance after each block) and one backward Rauch-Tung-Striebel step."""
from __future__ import annotations

import math

import numba
import numpy as np

from .layout import FASTMATH, NB, NX
from .model import measurement, predict, update_disc, update_zero

MISFIT_MEMORY_BLOCKS = 250.0
"""The robust update's typical misfit follows about this many blocks (2 s at 8 ms)."""
QUADRATIC_RATE_VAR = 0.1 ** 2
"""The body rate counts as pinned down (by rest or a spin reversal) once its variance is below
this ((0.1 rad/s)^2): from then on the filter linearises its second-order terms too."""


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def forward(t, gram, proj, syy, count, w, wdot, rest, h, radius, centre, var, tau_v, tau_d, q_v, q_d, inv_tau_om,
            var_rest_rate, var_rest_accel, x, p, carry, x_lin, use_lin, pinned, robust, out_x, out_p, out_nis, out_ll,
            out_full):
    """Filter blocks 0..K-1 from the carried state (x, P; carry = [started, t_prev, and each disc's
    typical log misfit, and how many blocks that has seen]); after block k
    out_x[k], out_p[k] hold the filtered state and covariance, out_nis[k, d] disc d's normalised
    innovation (NaN if unused), out_ll[k] the block's log-likelihood, out_full[k] whether its
    measurement had the second-order rate terms (the whole model). Returns the total.
    With use_lin, the measurement is linearised about x_lin[k] (a previous pass's smoothed
    states) instead of the running estimate, and its second-order rate terms count where
    pinned[k] (that pass knew the rate there) as well as where this filter knows it.
    With robust > 0, a disc's block whose normalised innovation per sample exceeds robust times
    its typical level (a geometric moving average over about MISFIT_MEMORY_BLOCKS blocks, carried)
    and the chi-square bound is taken again with its noise variance scaled up to fit at that
    level: a step or shock the model cannot explain then moves the slow states (the biases) no
    more than a block that fits as usual. out_nis and out_ll are those of the first update."""
    m = np.empty((NX, NX))
    beta = np.empty(NB)
    jac = np.empty((NB, NX))
    wu = np.empty((NX, NB))
    ws = np.empty((NB, NB))
    wa = np.empty((NB, NB))
    wz = np.empty((NB, 1 + NX))
    x0 = np.empty(NX)
    p0 = np.empty((NX, NX))
    total = 0.0
    for k in range(t.shape[0]):
        if carry[0] != 0.0:
            dt = t[k] - carry[1]
            if dt > 0.0:
                predict(x, p, dt, tau_v, tau_d, q_v, q_d, m)
        carry[0] = 1.0
        carry[1] = t[k]
        ll = 0.0
        # the second-order rate terms inform the rate only once it is pinned down (see measurement)
        quadratic = max(p[6, 6], p[7, 7], p[8, 8]) < QUADRATIC_RATE_VAR or (use_lin and pinned[k])
        out_full[k] = quadratic
        for d in range(3):
            out_nis[k, d] = np.nan
            if count[k, d] == 0:
                continue
            xl = x_lin[k] if use_lin else x
            if robust > 0.0:
                for a in range(NX):
                    x0[a] = x[a]
                    for b in range(NX):
                        p0[a, b] = p[a, b]
            measurement(xl, d, radius, centre, w[k, d], wdot[k, d], h, inv_tau_om, quadratic, beta, jac)
            nis, ll_d = update_disc(x, p, gram[k, d], proj[k, d], syy[k, d], count[k, d], var[d], beta, jac,
                                    xl, use_lin, wu, ws, wa, wz)
            n_d = count[k, d]
            typical = math.exp(carry[2 + d]) if carry[5] > 0.0 else nis / n_d
            if nis > 0.0:  # a running mean at first, then a moving average
                carry[2 + d] += (math.log(nis / n_d) - carry[2 + d]) / min(carry[5] + 1.0, MISFIT_MEMORY_BLOCKS)
            if robust > 0.0 and nis > robust * typical * n_d and nis > n_d + 5.0 * math.sqrt(2.0 * n_d):
                for a in range(NX):
                    x[a] = x0[a]
                    for b in range(NX):
                        p[a, b] = p0[a, b]
                measurement(xl, d, radius, centre, w[k, d], wdot[k, d], h, inv_tau_om, quadratic, beta, jac)
                scale = max(1.0, nis / (typical * n_d))  # never more weight than the block had
                update_disc(x, p, gram[k, d], proj[k, d], syy[k, d], count[k, d], var[d] * scale, beta, jac,
                            xl, use_lin, wu, ws, wa, wz)
            out_nis[k, d] = nis
            ll += ll_d
        if rest[k]:
            update_zero(x, p, 6, 9, var_rest_rate)
            update_zero(x, p, 9, 12, var_rest_accel)
        for a in range(NX):
            out_x[k, a] = x[a]
            for b in range(NX):
                out_p[k, a, b] = p[a, b]
        out_ll[k] = ll
        total += ll
        carry[5] += 1.0
    return total


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def _cholesky(a):
    """Lower Cholesky factor of a (in place); False if a is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not (s > 0.0):
            return False
        s = math.sqrt(s)
        a[j, j] = s
        for i in range(j + 1, n):
            v = a[i, j]
            for k in range(j):
                v -= a[i, k] * a[j, k]
            a[i, j] = v / s
        for i in range(j):
            a[i, j] = 0.0
    return True


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def backward_step(dt, x_f, p_f, x_s_next, p_s_next, tau_v, tau_d, q_v, q_d, x_s, p_s,
                  xp, pp, m, ch, ct, dp, tmp):
    """One RTS step: the smoothed state of a block (x_s, p_s) from its filtered state and the
    smoothed state of the next block, dt later; the rest are scratch (xp (NX,), others (NX, NX))."""
    n = NX
    for a in range(n):
        xp[a] = x_f[a]
        for b in range(n):
            pp[a, b] = p_f[a, b]
    predict(xp, pp, dt, tau_v, tau_d, q_v, q_d, m)  # m = Phi P_f
    jitter = 0.0
    for _ in range(12):
        for a in range(n):
            for b in range(n):
                ch[a, b] = pp[a, b]
            ch[a, a] += jitter
        if _cholesky(ch):
            break
        jitter = 1e-12 * max(1.0, np.trace(pp) / n) if jitter == 0.0 else jitter * 100.0
    else:  # not a covariance any more (NaN): the smoothed state is the filtered one
        for a in range(n):
            x_s[a] = x_f[a]
            for b in range(n):
                p_s[a, b] = p_f[a, b]
        return
    # C' = P_p^-1 (Phi P_f): solve with the factor, column by column
    for a in range(n):
        for b in range(n):
            ct[a, b] = m[a, b]
    for col in range(n):
        for i in range(n):
            s = ct[i, col]
            for k in range(i):
                s -= ch[i, k] * ct[k, col]
            ct[i, col] = s / ch[i, i]
        for i in range(n - 1, -1, -1):
            s = ct[i, col]
            for k in range(i + 1, n):
                s -= ch[k, i] * ct[k, col]
            ct[i, col] = s / ch[i, i]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += ct[b, a] * (x_s_next[b] - xp[b])
        x_s[a] = x_f[a] + s
    for a in range(n):
        for b in range(n):
            dp[a, b] = p_s_next[a, b] - pp[a, b]
    for a in range(n):  # tmp = C dp
        for b in range(n):
            s = 0.0
            for k in range(n):
                s += ct[k, a] * dp[k, b]
            tmp[a, b] = s
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for k in range(n):
                s += tmp[a, k] * ct[k, b]
            v = p_f[a, b] + s
            p_s[a, b] = v
            p_s[b, a] = v


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def backward_all(t, x_f, p_f, tau_v, tau_d, q_v, q_d, x_s, p_s):
    """RTS over blocks 0..K-1: x_s, p_s start from the last block's filtered (or given) values at
    index K-1 and are filled down to 0."""
    n = NX
    xp = np.empty(n)
    w = np.empty((6, n, n))
    for k in range(t.shape[0] - 2, -1, -1):
        backward_step(t[k + 1] - t[k], x_f[k], p_f[k], x_s[k + 1], p_s[k + 1], tau_v, tau_d, q_v, q_d,
                      x_s[k], p_s[k], xp, w[0], w[1], w[2], w[3], w[4], w[5])


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def fixed_lag(t, x_f, p_f, j_out, k_out, t_out, tau_v, tau_d, q_v, q_d, xk, xk1, pk, pk1):
    """For each output i: the states at blocks k = k_out[i] and k + 1 smoothed with the blocks up
    to j = j_out[i] (RTS back from j's filtered state). With j <= k (no block after the output
    instant yet), both are the filtered state of block j predicted to the instant t_out[i].
    xk, xk1 (M, NX) states; pk, pk1 (M, NX) the diagonals of their covariances."""
    n = NX
    xs = np.empty(n)
    ps = np.empty((n, n))
    xs2 = np.empty(n)
    ps2 = np.empty((n, n))
    xp = np.empty(n)
    w = np.empty((6, n, n))
    for i in range(j_out.shape[0]):
        j = j_out[i]
        k = k_out[i]
        if j <= k:
            for a in range(n):
                xs[a] = x_f[j, a]
                for b in range(n):
                    ps[a, b] = p_f[j, a, b]
            if t_out[i] > t[j]:
                predict(xs, ps, t_out[i] - t[j], tau_v, tau_d, q_v, q_d, w[0])
            for a in range(n):
                xk[i, a] = xs[a]
                xk1[i, a] = xs[a]
                pk[i, a] = ps[a, a]
                pk1[i, a] = ps[a, a]
            continue
        for a in range(n):
            xs[a] = x_f[j, a]
            for b in range(n):
                ps[a, b] = p_f[j, a, b]
        for m in range(j - 1, k - 1, -1):
            if m == k:
                for a in range(n):
                    xk1[i, a] = xs[a]
                    pk1[i, a] = ps[a, a]
            backward_step(t[m + 1] - t[m], x_f[m], p_f[m], xs, ps, tau_v, tau_d, q_v, q_d, xs2, ps2,
                          xp, w[0], w[1], w[2], w[3], w[4], w[5])
            for a in range(n):
                xs[a] = xs2[a]
                for b in range(n):
                    ps[a, b] = ps2[a, b]
        for a in range(n):
            xk[i, a] = xs[a]
            pk[i, a] = ps[a, a]
