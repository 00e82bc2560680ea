"""Stage 2 of the calibration fit: the three scale errors and phase offsets, and the gravity
direction of every pose whose attitude is not given, from the gravity amplitudes of stage 1.

Disc d sees the in-plane components (g1, g2) of the body specific force f (disc about X: f_Y, f_Z;
about Y: f_Z, f_X; about Z: f_X, f_Y). With its reported angle phi = theta - delta, its reading
holds A cos(phi) + B sin(phi) with

    A = (1 + s) (g1 cos(delta) + g2 sin(delta)),   B = (1 + s) (g2 cos(delta) - g1 sin(delta)).

Each body axis is seen by two discs, |f| = g is known, and the discs' (A, B) are fitted by
weighted least squares over (s, delta) x 3 and the unknown directions (two tangent-plane
coordinates per pose). What is observable:
- with one pose of known attitude: everything (for a disc whose plane sees gravity);
- with one pose of unknown attitude: only (1 + s) |f_plane| and delta + angle(f_plane) per disc;
  the gravity direction (2 degrees of freedom) trades off against the scales and phases;
- with two or more poses of unknown attitude: everything, up to one discrete ambiguity
  (f -> -f in every pose with every delta + pi), resolved by starting from delta = 0.
The Jacobian's singular values say which case holds; unobservable parameters get infinite sigma.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

PLANE_AXES = ((1, 2), (2, 0), (0, 1))
"""Body axes (e1, e2) of the plane of the discs about X, Y, Z."""
RANK_TOLERANCE = 1e-7
"""A singular value below this fraction of the largest is a null direction."""
JACOBIAN_STEP = 1e-5
"""Central-difference step of the final Jacobian (parameters are radians or fractions)."""


def attitude_to_force(roll_rad: float, pitch_rad: float, gravity_m_s2: float) -> np.ndarray:
    """Body specific force at rest for ZYX Euler roll, pitch (yaw plays no part)."""
    sr, cr, sp, cp = math.sin(roll_rad), math.cos(roll_rad), math.sin(pitch_rad), math.cos(pitch_rad)
    return gravity_m_s2 * np.array([-sp, cp * sr, cp * cr])


def force_to_attitude(f: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) in radians of a body specific force at rest."""
    g = float(np.linalg.norm(f))
    return math.atan2(f[1], f[2]), math.asin(max(-1.0, min(1.0, -f[0] / g)))


@dataclass(frozen=True)
class GravityFit:
    """Stage-2 result: parameter order s_x, s_y, s_z, delta_x, delta_y, delta_z, then two tangent
    coordinates per unknown pose."""

    params: np.ndarray
    cov: np.ndarray
    forces_m_s2: np.ndarray
    """(P, 3) body specific force of each pose."""
    chi2: float
    dof: int
    unobservable: tuple[str, ...]
    """Names of parameters that the data do not determine."""
    attitude_sigma_rad: np.ndarray
    """(P, 2) 1-sigma of each pose's roll and pitch (0 where the attitude was given)."""

    def scale(self, disc: int) -> tuple[float, float]:
        return float(self.params[disc]), math.sqrt(self.cov[disc, disc])

    def phase(self, disc: int) -> tuple[float, float]:
        return float(self.params[3 + disc]), math.sqrt(self.cov[3 + disc, 3 + disc])

    def in_plane_m_s2(self, disc: int) -> np.ndarray:
        """|f| in the disc's plane for each pose."""
        e1, e2 = PLANE_AXES[disc]
        return np.hypot(self.forces_m_s2[:, e1], self.forces_m_s2[:, e2])


def _tangent_basis(f0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = f0 / np.linalg.norm(f0)
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _central_jacobian(fun, x: np.ndarray) -> np.ndarray:
    cols = []
    for i in range(len(x)):
        h = np.zeros_like(x)
        h[i] = JACOBIAN_STEP
        cols.append((fun(x + h) - fun(x - h)) / (2.0 * JACOBIAN_STEP))
    return np.column_stack(cols)


def fit_gravity(meas: np.ndarray, covs: np.ndarray, attitudes: list, gravity_m_s2: float) -> GravityFit:
    """meas (3, P, 2): (A, B) of each disc and pose; covs (3, P, 2, 2); attitudes: per pose
    None (unknown) or (roll_rad, pitch_rad)."""
    poses = meas.shape[1]
    unknown = [p for p in range(poses) if attitudes[p] is None]
    f0 = np.empty((poses, 3))
    for p in range(poses):
        if attitudes[p] is not None:
            f0[p] = attitude_to_force(*attitudes[p], gravity_m_s2)
        else:  # each axis twice, at s = delta = 0: X from discs Z (A) and Y (B), etc.
            m = meas[:, p]
            guess = np.array([m[2, 0] + m[1, 1], m[0, 0] + m[2, 1], m[0, 1] + m[1, 0]]) / 2.0
            if not np.linalg.norm(guess) > 0:
                guess = np.array([0.0, 0.0, 1.0])
            f0[p] = gravity_m_s2 * guess / np.linalg.norm(guess)
    bases = {p: _tangent_basis(f0[p]) for p in unknown}
    whiten = np.array([[np.linalg.inv(np.linalg.cholesky(covs[d, p])) for p in range(poses)] for d in range(3)])

    def forces(x):
        f = f0.copy()
        for j, p in enumerate(unknown):
            e1, e2 = bases[p]
            v = f0[p] + gravity_m_s2 * (x[6 + 2 * j] * e1 + x[7 + 2 * j] * e2)
            f[p] = gravity_m_s2 * v / np.linalg.norm(v)
        return f

    def residuals(x):
        f = forces(x)
        out = np.empty((3, poses, 2))
        for d in range(3):
            e1, e2 = PLANE_AXES[d]
            gain, c, s = 1.0 + x[d], math.cos(x[3 + d]), math.sin(x[3 + d])
            g1, g2 = f[:, e1], f[:, e2]
            model = np.stack([gain * (g1 * c + g2 * s), gain * (g2 * c - g1 * s)], axis=1)
            out[d] = np.einsum("pij,pj->pi", whiten[d], meas[d] - model)
        return out.ravel()

    x0 = np.zeros(6 + 2 * len(unknown))
    sol = least_squares(residuals, x0, method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    x = sol.x
    x[3:6] = np.angle(np.exp(1j * x[3:6]))
    jac = _central_jacobian(residuals, x)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    rank = int(np.sum(sv > RANK_TOLERANCE * sv[0])) if sv.size else 0
    null = vt[rank:]
    inv = np.zeros(len(x))
    inv[:rank] = 1.0 / sv[:rank] ** 2
    cov = (vt.T * inv) @ vt
    names = [f"scale {a}" for a in "xyz"] + [f"phase {a}" for a in "xyz"] + \
            [f"attitude of pose {p + 1}" for p in unknown for _ in range(2)]
    loose = np.linalg.norm(null, axis=0) > 1e-6 if len(null) else np.zeros(len(x), bool)
    cov[loose, :] = np.nan
    cov[:, loose] = np.nan
    cov[loose, loose] = np.inf
    chi2 = float(sol.fun @ sol.fun)
    dof = 6 * poses - len(x)
    if dof > 0 and chi2 / dof > 1.0:  # Birge ratio
        cov = cov * (chi2 / dof)
    unobservable = tuple(dict.fromkeys(n for n, lo in zip(names, loose) if lo))
    att_sigma = np.zeros((poses, 2))
    for j, p in enumerate(unknown):
        def attitude(u, j=j, p=p):
            y = x.copy()
            y[6 + 2 * j:8 + 2 * j] = u
            return np.array(force_to_attitude(forces(y)[p]))
        jac_att = _central_jacobian(attitude, x[6 + 2 * j:8 + 2 * j])
        block = cov[6 + 2 * j:8 + 2 * j, 6 + 2 * j:8 + 2 * j]
        att_sigma[p] = np.sqrt(np.diag(jac_att @ block @ jac_att.T)) if np.all(np.isfinite(block)) else np.inf
    return GravityFit(x, cov, forces(x), chi2, dof, unobservable, att_sigma)
