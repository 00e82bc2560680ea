"""Rigid-body kinematics of a sensor on a spinning disc: the specific force at the sensor's own
position, projected on its radial (sensitive), tangential and disc-normal directions.

Disc i spins about body axis i. In its local frame (e1, e2, n), right-handed with n the spin axis,
the radial axis is u = cos(theta) e1 + sin(theta) e2 and the tangential t = n x u:
    disc about X: (e1, e2, n) = (Y, Z, X)  ->  u = (0, cos, sin)
    disc about Y: (e1, e2, n) = (Z, X, Y)  ->  u = (sin, 0, cos)
    disc about Z: (e1, e2, n) = (X, Y, Z)  ->  u = (cos, sin, 0)
The sensor sits at p = c + r u. With v_rel = r w t and a_rel = r dw/dt t - r w^2 u (disc motion
relative to the body), its specific force is
    f_p = f0 + alpha x p + Omega x (Omega x p) + 2 Omega x v_rel + a_rel.
"""
from __future__ import annotations

import numpy as np

from .disc import DiscState
from .motion import MotionState

LOCAL_AXES = ((1, 2, 0), (2, 0, 1), (0, 1, 2))
"""Body indices of (e1, e2, n) for the discs about X, Y, Z."""


def radial_axis(disc: int, theta: np.ndarray) -> np.ndarray:
    """(3, N) body components of disc `disc`'s sensitive axis at angle theta."""
    e1, e2, _ = LOCAL_AXES[disc]
    out = np.zeros((3, np.size(theta)))
    out[e1], out[e2] = np.cos(theta), np.sin(theta)
    return out


def disc_sensor_force(disc: int, motion: MotionState, spin: DiscState, radius_m: float,
                      centre_m, *, cross_axes: bool = False):
    """Specific force at the sensor on disc `disc` along (radial, tangential, normal).

    Returns (f_u, f_t, f_n), each (N,); f_t and f_n are None unless cross_axes.
    """
    i1, i2, i_n = LOCAL_AXES[disc]
    f1, f2, fn = motion.f0[i1], motion.f0[i2], motion.f0[i_n]
    o1, o2, on = motion.omega[i1], motion.omega[i2], motion.omega[i_n]
    c, s = np.cos(spin.theta), np.sin(spin.theta)
    r, w = radius_m, spin.rate
    om_u = o1 * c + o2 * s
    om_sq = o1 * o1 + o2 * o2 + on * on
    c1, c2, cn = (float(centre_m[k]) for k in (i1, i2, i_n))
    has_centre = c1 != 0.0 or c2 != 0.0 or cn != 0.0
    if has_centre:
        a1, a2, an = motion.alpha[i1], motion.alpha[i2], motion.alpha[i_n]
        om_c = o1 * c1 + o2 * c2 + on * cn
        om_p = om_c + r * om_u
        u_p = c1 * c + c2 * s + r
        f_u = (f1 * c + f2 * s + (-a1 * cn * s + a2 * cn * c + an * (c1 * s - c2 * c))
               + om_u * om_p - om_sq * u_p - r * w * (2.0 * on + w))
    else:
        f_u = f1 * c + f2 * s + r * (om_u * om_u - om_sq) - r * w * (2.0 * on + w)
    if not cross_axes:
        return f_u, None, None
    a1, a2, an = motion.alpha[i1], motion.alpha[i2], motion.alpha[i_n]
    om_t = -o1 * s + o2 * c
    om_p = (o1 * c1 + o2 * c2 + on * cn) + r * om_u
    f_t = (-f1 * s + f2 * c + (-a1 * cn * c - a2 * cn * s + an * (c1 * c + c2 * s)) + r * an
           + om_t * om_p - om_sq * (-c1 * s + c2 * c) + r * spin.rate_dot)
    alpha_t = -a1 * s + a2 * c
    f_n = (fn + (a1 * c2 - a2 * c1) - r * alpha_t + on * om_p - om_sq * cn + 2.0 * r * w * om_u)
    return f_u, f_t, f_n


def point_force(motion: MotionState, point_m) -> np.ndarray:
    """(3, N) specific force at a point fixed in the body: f0 + alpha x c + Omega x (Omega x c)."""
    c = np.asarray(point_m, float).reshape(3, 1)
    if not np.any(c):
        return motion.f0
    om, al = motion.omega, motion.alpha
    return motion.f0 + np.cross(al, c, axis=0) + np.cross(om, np.cross(om, c, axis=0), axis=0)
