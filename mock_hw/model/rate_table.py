"""A rate table: the body turns about its origin at a sequence of constant rates, about one body
axis at a time, with smooth (raised-cosine) transitions; specific force is gravity only.

The rate is always about a single body axis, so the attitude is exact in closed form: within a
piece, R(t) = R_start Rot(axis, phi(t)), and f0 = Rot(axis, phi)^T (gravity seen at the piece start).
Between holds about different axes the rate ramps down to 0 and up again.
"""
from __future__ import annotations

import math

import numpy as np

from rigcore.constants import STANDARD_GRAVITY_M_S2

from .motion import Motion, MotionState, world_to_body
from .scene import RateTableMotion

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _pieces(cfg: RateTableMotion) -> list[tuple[float, float, int, float, float]]:
    """(start, length, axis, rate_from, rate_to): a raised-cosine ramp over `transition_s`, then a hold."""
    out, t, axis_now, rate_now = [], 0.0, None, 0.0
    for axis_name in cfg.axes:
        axis = AXIS_INDEX[axis_name]
        for rate in cfg.steps_rad_s:
            if axis_now is not None and axis != axis_now and rate_now != 0.0:
                out.append((t, cfg.transition_s, axis_now, rate_now, 0.0))  # stop the old axis first
                t += cfg.transition_s
                rate_now = 0.0
            ramp = min(cfg.transition_s, cfg.step_s)
            out.append((t, ramp, axis, rate_now, rate))
            out.append((t + ramp, cfg.step_s - ramp, axis, rate, rate))
            t += cfg.step_s
            axis_now, rate_now = axis, rate
    if rate_now != 0.0:
        out.append((t, cfg.transition_s, axis_now, rate_now, 0.0))
        t += cfg.transition_s
    out.append((t, math.inf, axis_now if axis_now is not None else 2, 0.0, 0.0))
    return [p for p in out if p[1] > 0]


def _angle_rate_accel(s, length, r0, r1):
    """Turned angle, rate and rate derivative s seconds into a piece (raised-cosine from r0 to r1)."""
    if r0 == r1 or not math.isfinite(length):
        return r0 * s, np.full_like(s, r0), np.zeros_like(s)
    x = np.clip(s / length, 0.0, 1.0)
    dr = r1 - r0
    angle = r0 * s + dr * length * (x - np.sin(np.pi * x) / np.pi) / 2 + dr * np.maximum(s - length, 0.0)
    rate = r0 + dr * (1 - np.cos(np.pi * x)) / 2
    accel = np.where((s >= 0) & (s <= length), dr * np.pi * np.sin(np.pi * x) / (2 * length), 0.0)
    return angle, rate, accel


class RateTableMotionSource(Motion):
    def __init__(self, cfg: RateTableMotion):
        r, p, y = (math.radians(v) for v in (cfg.roll_deg, cfg.pitch_deg, cfg.yaw_deg))
        gravity = np.asarray(world_to_body(r, p, y, (0.0, 0.0, STANDARD_GRAVITY_M_S2)), float)
        self._pieces = _pieces(cfg)
        self._start = np.array([pc[0] for pc in self._pieces])
        self._g0 = []  # gravity in body axes at the start of each piece
        for start, length, axis, r0, r1 in self._pieces:
            self._g0.append(gravity.copy())
            if math.isfinite(length):
                angle = float(_angle_rate_accel(np.array([length]), length, r0, r1)[0][0])
                gravity = _rotate_back(gravity[:, None], axis, np.array([angle]))[:, 0]

    def at(self, t_s):
        t = np.asarray(t_s, float)
        k = np.maximum(np.searchsorted(self._start, t, side="right") - 1, 0)
        f0, omega, alpha = np.zeros((3, t.size)), np.zeros((3, t.size)), np.zeros((3, t.size))
        for j in np.unique(k):
            sel = k == j
            start, length, axis, r0, r1 = self._pieces[j]
            angle, rate, accel = _angle_rate_accel(t[sel] - start, length, r0, r1)
            f0[:, sel] = _rotate_back(np.repeat(self._g0[j][:, None], sel.sum(), axis=1), axis, angle)
            omega[axis, sel], alpha[axis, sel] = rate, accel
        return MotionState(f0, omega, alpha)


def _rotate_back(v: np.ndarray, axis: int, angle: np.ndarray) -> np.ndarray:
    """Body components of a world-fixed vector after the body turned by `angle` about `axis`."""
    b, c = (axis + 1) % 3, (axis + 2) % 3
    cs, sn = np.cos(angle), np.sin(angle)
    out = v.copy()
    out[b] = cs * v[b] + sn * v[c]
    out[c] = -sn * v[b] + cs * v[c]
    return out
