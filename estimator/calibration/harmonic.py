"""Stage 1 of the calibration fit, one disc at a time: a linear least-squares fit of every steady
sample of a sweep (one or more poses) to

    y = b_p + d_p (t - t_p) - k w^2 + c w + A_p cos(phi) + B_p sin(phi)

with `w` the measured rate and `phi` the reported angle of each sample, `p` the pose (sweep).
At rest `k = (1 + scale) r`, `c = -2 k Omega` (Omega: body rate about the disc axis, 0 at rest),
`b_p` the bias, `d_p` its drift, and (A_p, B_p) the gravity in the disc's plane, turned by the
phase offset and scaled. The covariance is the residual variance times (X^T X)^-1, inflated by
the window-to-window scatter (Birge ratio) when that exceeds the sample noise.

The stationarity test: every window (a quarter of a dwell) is fitted with its own [1, cos, sin]
on the residuals; the scatter of these against their own covariances is a chi-square with
3 U - (4 P + 2) degrees of freedom, split into the DC part and the gravity (harmonic) part.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch

from .dwells import Dwell


@dataclass(frozen=True)
class DiscFit:
    """Stage-1 result of one disc. Parameter order: b_p, d_p for each pose, then k, c, then
    A_p, B_p for each pose."""

    disc: int
    poses: int
    params: np.ndarray
    cov: np.ndarray
    n_samples: int
    n_windows: int
    residual_rms_m_s2: float
    chi2_dc: float
    dof_dc: int
    chi2_harm: float
    dof_harm: int
    max_abs_reading_m_s2: float
    t_ref_s: tuple[float, ...]
    """Per pose: the instant b_p refers to (the middle of the pose's dwells)."""

    @property
    def reduced_chi2_dc(self) -> float:
        return self.chi2_dc / self.dof_dc if self.dof_dc > 0 else math.nan

    @property
    def reduced_chi2_harm(self) -> float:
        return self.chi2_harm / self.dof_harm if self.dof_harm > 0 else math.nan

    def _i_k(self) -> int:
        return 2 * self.poses

    def bias(self, pose: int) -> tuple[float, float]:
        """(b_p, sigma)."""
        i = 2 * pose
        return float(self.params[i]), math.sqrt(self.cov[i, i])

    def drift(self, pose: int) -> tuple[float, float]:
        i = 2 * pose + 1
        return float(self.params[i]), math.sqrt(self.cov[i, i])

    @property
    def k(self) -> tuple[float, float]:
        """(k = (1 + scale) r, sigma)."""
        i = self._i_k()
        return float(self.params[i]), math.sqrt(self.cov[i, i])

    @property
    def body_rate_rad_s(self) -> tuple[float, float]:
        """(Omega, sigma) from c = -2 k Omega."""
        i = self._i_k()
        k, c = self.params[i], self.params[i + 1]
        om = -c / (2.0 * k)
        jac = np.array([c / (2.0 * k * k), -1.0 / (2.0 * k)])
        var = jac @ self.cov[i:i + 2, i:i + 2] @ jac
        return float(om), math.sqrt(max(var, 0.0))

    def harmonic(self, pose: int) -> tuple[np.ndarray, np.ndarray]:
        """((A_p, B_p), their 2x2 covariance)."""
        i = self._i_k() + 2 + 2 * pose
        return self.params[i:i + 2].copy(), self.cov[i:i + 2, i:i + 2].copy()


def _columns(t, w, phi, pose, poses, t_mid, t_scale, w_ref):
    """Design matrix rows of one dwell (scaled columns)."""
    n = len(t)
    x = np.zeros((n, 4 * poses + 2))
    x[:, 2 * pose] = 1.0
    x[:, 2 * pose + 1] = (t - t_mid) / t_scale
    j = 2 * poses
    x[:, j] = -(w / w_ref) ** 2
    x[:, j + 1] = w / w_ref
    x[:, j + 2 + 2 * pose] = np.cos(phi)
    x[:, j + 3 + 2 * pose] = np.sin(phi)
    return x


def fit_disc(sweeps: list[SampleBatch], dwells: list[list[Dwell]], disc: int) -> DiscFit:
    """Stage 1 for disc `disc`: `dwells[p]` are its dwells in `sweeps[p]` (at least one in all)."""
    poses = len(sweeps)
    npar = 4 * poses + 2
    w_ref = max(abs(dw.rate_rad_s) for ds in dwells for dw in ds)
    spans = []
    for batch, ds in zip(sweeps, dwells):
        t0, t1 = batch.t_s[ds[0].start], batch.t_s[ds[-1].stop - 1]
        spans.append((0.5 * (t0 + t1), max(0.5 * (t1 - t0), 1e-3)))

    def rows(p: int, a: int, b: int):
        batch = sweeps[p]
        t = batch.t_s[a:b]
        x = _columns(t, batch.disc_rate_rad_s[a:b, disc], batch.angle_rad[a:b, disc], p, poses,
                     spans[p][0], spans[p][1], w_ref)
        return x, batch.accel_m_s2[a:b, disc]

    xtx = np.zeros((npar, npar))
    xty = np.zeros(npar)
    n = 0
    max_abs = 0.0
    for p, ds in enumerate(dwells):
        for dw in ds:
            x, y = rows(p, dw.start, dw.stop)
            xtx += x.T @ x
            xty += x.T @ y
            n += len(y)
            max_abs = max(max_abs, float(np.max(np.abs(y))))
    beta = np.linalg.solve(xtx, xty)
    rss = 0.0
    chi2_dc = chi2_harm = 0.0
    n_win = 0
    for p, ds in enumerate(dwells):
        for dw in ds:
            for a, b in dw.windows:
                x, y = rows(p, a, b)
                e = y - x @ beta
                rss += float(e @ e)
                c_dc, c_h = _window_chi2(e, sweeps[p].angle_rad[a:b, disc])
                chi2_dc += c_dc
                chi2_harm += c_h
                n_win += 1
    dof = n - npar
    sigma2 = rss / dof if dof > 0 else math.nan
    cov = sigma2 * np.linalg.inv(xtx)
    dof_dc, dof_harm = n_win - (2 * poses + 2), 2 * n_win - 2 * poses
    # Birge ratio: scatter between windows beyond the sample noise inflates the uncertainties
    f_dc = math.sqrt(max(1.0, chi2_dc / dof_dc)) if dof_dc > 0 else 1.0
    f_h = math.sqrt(max(1.0, chi2_harm / dof_harm)) if dof_harm > 0 else 1.0
    infl = np.array([f_dc] * (2 * poses + 2) + [f_h] * (2 * poses))
    cov = cov * np.outer(infl, infl)
    # back to physical units: t in s, w in rad/s
    unscale = np.ones(npar)
    for p in range(poses):
        unscale[2 * p + 1] = 1.0 / spans[p][1]
    unscale[2 * poses] = 1.0 / w_ref ** 2
    unscale[2 * poses + 1] = 1.0 / w_ref
    params = beta * unscale
    cov = cov * np.outer(unscale, unscale)
    return DiscFit(disc, poses, params, cov, n, n_win, math.sqrt(sigma2), chi2_dc, dof_dc, chi2_harm, dof_harm,
                   max_abs, tuple(float(mid) for mid, _ in spans))


def _window_chi2(e: np.ndarray, phi: np.ndarray) -> tuple[float, float]:
    """Chi-square of a window's own [1, cos, sin] fit to the residuals e: (DC part, harmonic part)."""
    z = np.column_stack([np.ones_like(phi), np.cos(phi), np.sin(phi)])
    ztz = z.T @ z
    delta = np.linalg.solve(ztz, z.T @ e)
    r = e - z @ delta
    dof = len(e) - 3
    if dof <= 0:
        return 0.0, 0.0
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.inv(ztz)
    c_dc = float(delta[0] ** 2 / cov[0, 0])
    c_h = float(delta[1:] @ np.linalg.solve(cov[1:, 1:], delta[1:]))
    return c_dc, c_h
