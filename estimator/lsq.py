"""Least-squares fit per disc over windows of whole blocks, from running sums over blocks that
restart every `superblock` blocks: O(1) work per sample and no cancellation however long the run.

Basis at the measured angle theta, with tau = time from the window's middle:
    cos theta, sin theta, 1                     always
    cos 2 theta, sin 2 theta                    `harmonics_2w` (cross-axis rate terms)
    tau cos theta, tau sin theta, tau           `trend`: acceleration and DC level changing
                                                linearly across the window (without it dA/dt leaks
                                                into the DC level as much as |dA/dt| / w, and a
                                                changing DC level - spin-up, drift - into A)
The trend terms are gated (`fit`): applied where the window resolves a trend, left out where it
does not, so on a steady scene they cost no variance.
The reading fitted is y + r w^2 (the centripetal term removed per sample with the measured disc
rate); the removed level is fitted on [1, tau] alone (it has no cos or sin content to speak of)
and subtracted from the constant again, so the DC level keeps its physical meaning.
The normal equations need sums over the window of tau^k times products of these (expanded into
cos n theta, sin n theta) and of y times each basis function. Within a block tau is the block's
mean time (so the trend terms are steps one block long, a sixteenth of a turn: the fit is exact
least squares for that basis). The running sums over blocks restart every superblock, with time
from the superblock's first block; a window's sums are differences of running sums within each
superblock it covers, moved to the window's middle with the binomial theorem.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .blocks import CENTRIPETAL, base_layout

# a trig factor is (kind, n): kind 0 = cos n theta, 1 = sin n theta; (0, 0) is the constant 1


def _mul(a: tuple[int, int], b: tuple[int, int]) -> list[tuple[float, tuple[int, int]]]:
    """Product of two trig factors as [(coef, factor)]."""
    (ka, m), (kb, n) = a, b
    out = []

    def add(c, kind, k):
        if kind == 1 and k < 0:
            c, k = -c, -k
        if kind == 1 and k == 0:
            return
        out.append((c, (kind, abs(k))))

    if ka == 0 and kb == 0:
        add(0.5, 0, m - n)
        add(0.5, 0, m + n)
    elif ka == 1 and kb == 1:
        add(0.5, 0, m - n)
        add(-0.5, 0, m + n)
    elif ka == 0 and kb == 1:
        add(0.5, 1, m + n)
        add(-0.5, 1, m - n)
    else:
        add(0.5, 1, m + n)
        add(0.5, 1, m - n)
    merged: dict = {}
    for c, f in out:
        merged[f] = merged.get(f, 0.0) + c
    return [(c, f) for f, c in merged.items() if c != 0.0]


@dataclass(frozen=True)
class Design:
    """Index tables that tell the kernels which running sums to keep and how to build the fit."""

    harmonics_2w: bool
    trend: bool
    p: int
    term_k: np.ndarray
    """(T,) power of tau of each running-sum term."""
    term_kind: np.ndarray
    term_n: np.ndarray
    term_y: np.ndarray
    """(T,) 1 if the term is multiplied by the reading y, 2 for y^2."""
    term_lower: np.ndarray
    """(T, 2) the same term with tau^(k-1) and tau^(k-2) (-1 where none)."""
    gram_coef: np.ndarray
    gram_idx: np.ndarray
    """(p, p, L) the normal matrix entry (i, j) = sum of coef * term over the L slots (idx -1 unused)."""
    rhs_idx: np.ndarray
    yy_idx: int
    level_idx: np.ndarray
    """Terms of the removed centripetal level's fit on [1, tau] (tau only with `trend`): sums of 1,
    tau, tau^2, r w^2, tau r w^2 (-1 where not in the design)."""


def make_design(harmonics_2w: bool, trend: bool) -> Design:
    basis = [(0, (0, 1)), (0, (1, 1)), (0, (0, 0))]
    if harmonics_2w:
        basis += [(0, (0, 2)), (0, (1, 2))]
    if trend:
        basis += [(1, (0, 1)), (1, (1, 1)), (1, (0, 0))]
    p = len(basis)
    terms: dict = {}

    def term(k, f, y):
        key = (k, f, y)
        if key not in terms:
            for j in range(k):  # translation needs the lower powers of the same factor
                term(j, f, y)
            terms[key] = len(terms)
        return terms[key]

    gram: list[list[list]] = [[[] for _ in range(p)] for _ in range(p)]
    for i, (ki, fi) in enumerate(basis):
        for j, (kj, fj) in enumerate(basis):
            if j < i:
                continue
            for c, f in _mul(fi, fj):
                gram[i][j].append((c, term(ki + kj, f, 0)))
    rhs = [term(k, f, 1) for k, f in basis]
    yy = term(0, (0, 0), 2)
    level = [term(0, (0, 0), 0), -1, -1, term(0, (0, 0), CENTRIPETAL), -1]
    if trend:
        level = [level[0], term(1, (0, 0), 0), term(2, (0, 0), 0), level[3], term(1, (0, 0), CENTRIPETAL)]
    order = sorted(terms, key=lambda k: terms[k])
    n_t = len(order)
    lower = -np.ones((n_t, 2), np.int64)
    for idx, (k, f, y) in enumerate(order):
        for s in (1, 2):
            if k - s >= 0:
                lower[idx, s - 1] = terms[(k - s, f, y)]
    width = max(len(gram[i][j]) for i in range(p) for j in range(i, p))
    gcoef = np.zeros((p, p, width))
    gidx = -np.ones((p, p, width), np.int64)
    for i in range(p):
        for j in range(i, p):
            for s, (c, t) in enumerate(gram[i][j]):
                gcoef[i, j, s] = gcoef[j, i, s] = c
                gidx[i, j, s] = gidx[j, i, s] = t
    return Design(harmonics_2w, trend, p,
                  np.array([k for k, _, _ in order], np.int64),
                  np.array([f[0] for _, f, _ in order], np.int64),
                  np.array([f[1] for _, f, _ in order], np.int64),
                  np.array([y for _, _, y in order], np.int64),
                  lower, gcoef, gidx, np.array(rhs, np.int64), yy, np.array(level, np.int64))


def term_sources(design: "Design", harmonics_2w: bool) -> np.ndarray:
    """For each running-sum term, the index of the per-block base sum it weights by tau^k (-1: the
    row count)."""

    layout = {key: i for i, key in enumerate(base_layout(harmonics_2w))}
    out = []
    for kind, n, y in zip(design.term_kind, design.term_n, design.term_y):
        out.append(-1 if (y == 0 and n == 0) else layout[(int(kind), int(n), int(y))])
    return np.array(out, np.int64)


@numba.njit(cache=True, nogil=True)
def block_terms(base, count, t_mean, b_abs0, superblock, acc, anchor, tk, src, out, out_anchor):
    """Running sums over blocks of tau^k times each block's base sums (tau = the block's mean time
    from its superblock's anchor); they restart every `superblock` blocks. acc (3, T) and anchor
    (1,) carry across calls."""
    n_t = tk.shape[0]
    for j in range(base.shape[0]):
        if (b_abs0 + j) % superblock == 0:
            anchor[0] = t_mean[j]
            for d in range(3):
                for k in range(n_t):
                    acc[d, k] = 0.0
        out_anchor[j] = anchor[0]
        u = t_mean[j] - anchor[0]
        for d in range(3):
            for k in range(n_t):
                v = count[j] if src[k] < 0 else base[j, d, src[k]]
                if tk[k] == 1:
                    v *= u
                elif tk[k] == 2:
                    v *= u * u
                acc[d, k] += v
                out[j, d, k] = acc[d, k]


@numba.njit(cache=True, nogil=True)
def _add_part(r, d, lo, hi, from_block_start, shift, tk, lower, part, out_row):
    """Add rows lo..hi (one block) of running sums r, moved by `shift` in time, to out_row."""
    n_t = tk.shape[0]
    for k in range(n_t):
        part[k] = r[hi, d, k]
        if not from_block_start:
            part[k] -= r[lo - 1, d, k]
    for k in range(n_t):
        v = part[k]
        if tk[k] == 1:
            v += shift * part[lower[k, 0]]
        elif tk[k] == 2:
            v += 2.0 * shift * part[lower[k, 0]] + shift * shift * part[lower[k, 1]]
        out_row[k] += v


@numba.njit(cache=True, nogil=True)
def window_sums(r, anchors, abs0, block, s, e, tc, tk, lower, out):
    """out[m, d, :] = term sums over entries s[m, d]..e[m] of running sums r (restarting every
    `block` entries, entry 0 being number abs0), with tau measured from tc[m, d]."""
    n_t = tk.shape[0]
    part = np.empty(n_t)
    for m in range(e.shape[0]):
        ei = e[m]
        for d in range(3):
            si = s[m, d]
            row = out[m, d]
            for k in range(n_t):
                row[k] = 0.0
            lo = si
            while True:
                b = (abs0 + lo) // block
                hi = min(ei, (b + 1) * block - 1 - abs0)
                _add_part(r, d, lo, hi, (abs0 + lo) % block == 0, anchors[lo] - tc[m, d], tk, lower, part, row)
                if hi == ei:
                    break
                lo = hi + 1


@numba.njit(cache=True, nogil=True)
def fit(sums, count, gcoef, gidx, rhs_idx, yy_idx, noise_var, n_base, gate_sigmas, coef, var, ok):
    """Solve the normal equations of every window.

    sums (M, 3, T), count (M, 3) samples per window. Outputs coef (M, 3, p) in the basis order,
    var (M, 3, p) their variances (noise variance from the residuals unless noise_var > 0), ok
    (M, 3) False where under-determined or singular.

    Basis functions n_base.. (the trend terms, last in the basis) are gated: the first n_base
    coefficients move from the fit without them (gate 0) to the fit with them (gate 1) as the
    trend's joint significance s = sqrt(Wald chi^2 of the trend coefficients) goes from
    gate_sigmas - 2 to gate_sigmas (gate_sigmas <= 0: always 1). Any estimator exactly unbiased
    for a linear trend has at least the full fit's variance on a given window (Gauss-Markov), so
    the trend is corrected only where the window resolves it. Their variances follow:
    var_base + gate^2 (var_full - var_base).
    """
    p = gcoef.shape[0]
    width = gcoef.shape[2]
    if p == 6 and width == 2:  # the default basis, with its sizes known to the compiler (unrolled loops)
        _fit(sums, count, gcoef, gidx, rhs_idx, yy_idx, noise_var, n_base, gate_sigmas, coef, var, ok, 6, 2)
    else:
        _fit(sums, count, gcoef, gidx, rhs_idx, yy_idx, noise_var, n_base, gate_sigmas, coef, var, ok, p, width)


@numba.njit(inline="always")
def _gate(z, n_base, p, s2n, gate_sigmas):
    """Weight (0..1) of the trend terms z[n_base:] (whitened: each has variance s2n under no trend)."""
    if n_base >= p or gate_sigmas <= 0.0:
        return 1.0
    chi2 = 0.0
    for a in range(n_base, p):
        chi2 += z[a] * z[a]
    if s2n > 0.0:
        s = np.sqrt(chi2 / s2n)
    else:
        s = np.inf if chi2 > 0.0 else 0.0
    return min(max(0.5 * (s - gate_sigmas) + 1.0, 0.0), 1.0)


@numba.njit(inline="always")
def _fit(sums, count, gcoef, gidx, rhs_idx, yy_idx, noise_var, n_base, gate_sigmas, coef, var, ok, p, width):
    """`fit` for a basis of p functions, normal-matrix entries of up to `width` terms."""
    g = np.zeros((p, p))
    rhs = np.zeros(p)
    low = np.zeros((p, p))
    inv = np.zeros((p, p))
    z = np.zeros(p)
    for m in range(sums.shape[0]):
        for d in range(3):
            q = sums[m, d]
            ok[m, d] = False
            for k in range(p):
                coef[m, d, k] = np.nan
                var[m, d, k] = np.nan
            n = count[m, d]
            if n < p + (0 if noise_var > 0 else 1):
                continue
            for a in range(p):
                rhs[a] = q[rhs_idx[a]]
                for b in range(a, p):
                    acc = 0.0
                    for w in range(width):
                        if gidx[a, b, w] >= 0:
                            acc += gcoef[a, b, w] * q[gidx[a, b, w]]
                    g[a, b] = acc
            good = True
            for a in range(p):  # Cholesky G = L L^T; a pivot that loses 10 digits: degenerate basis
                acc = g[a, a]
                for k in range(a):
                    acc -= low[a, k] * low[a, k]
                if not (acc > 1e-10 * g[a, a]):
                    good = False
                    break
                low[a, a] = np.sqrt(acc)
                for b in range(a + 1, p):
                    acc2 = g[a, b]
                    for k in range(a):
                        acc2 -= low[b, k] * low[a, k]
                    low[b, a] = acc2 / low[a, a]
            if not good:
                continue
            # inv = L^-1 (lower triangular); G^-1 = inv^T inv
            for a in range(p):
                inv[a, a] = 1.0 / low[a, a]
                for b in range(a):
                    acc = 0.0
                    for k in range(b, a):
                        acc -= low[a, k] * inv[k, b]
                    inv[a, b] = acc / low[a, a]
            for a in range(p):
                acc = 0.0
                for k in range(a + 1):
                    acc += inv[a, k] * rhs[k]
                z[a] = acc
            if noise_var > 0:
                s2n = noise_var
            else:
                rss = q[yy_idx]
                for a in range(p):
                    rss -= z[a] * z[a]
                s2n = max(rss, 0.0) / (n - p)
            gate = _gate(z, n_base, p, s2n, gate_sigmas)
            # with G = L L^T and z = L^-1 rhs: the full fit is L^-T z; the fit without the trend
            # terms, for the first n_base coefficients, the same sum over a < n_base only
            for k in range(p):
                acc = 0.0
                acc2 = 0.0
                base = 0.0
                base2 = 0.0
                for a in range(k, p):
                    acc += inv[a, k] * z[a]
                    acc2 += inv[a, k] * inv[a, k]
                    if a < n_base:
                        base = acc
                        base2 = acc2
                if k < n_base:
                    acc = base + gate * (acc - base)
                    acc2 = base2 + gate * gate * (acc2 - base2)
                coef[m, d, k] = acc
                var[m, d, k] = s2n * acc2
            ok[m, d] = True


def removed_level(sums: np.ndarray, level_idx: np.ndarray) -> np.ndarray:
    """(M, 3) the removed centripetal term r w^2 at the window's middle: its least-squares fit on
    [1, tau] (on [1] without the trend terms) from the window sums (M, 3, T)."""
    n = sums[:, :, level_idx[0]]
    q = sums[:, :, level_idx[3]]
    if level_idx[1] < 0:
        with np.errstate(invalid="ignore", divide="ignore"):
            return q / n
    st, stt, sq = sums[:, :, level_idx[1]], sums[:, :, level_idx[2]], sums[:, :, level_idx[4]]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (q * stt - st * sq) / (n * stt - st * st)
