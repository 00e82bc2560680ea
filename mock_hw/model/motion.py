"""Motion sources: the body's specific force at the body origin f0, body rate Omega and angular
acceleration alpha = dOmega/dt, all in the body frame (X forward, Y left, Z up), as vectorised
functions of time. Arrays are (3, N): rows are body X, Y, Z."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.constants import STANDARD_GRAVITY_M_S2

from .scene import QuadcopterMotion, SinesMotion, StaticMotion
from .sinusoids import SinusoidSum


@dataclass(frozen=True)
class MotionState:
    """Body motion at N instants: f0 (m/s^2), omega (rad/s), alpha (rad/s^2), each (3, N)."""

    f0: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


class Motion:
    """A motion source. `at(t)` for arbitrary times; `on_grid` for t = (first + i) / rate_hz."""

    def at(self, t_s: np.ndarray) -> MotionState:
        raise NotImplementedError

    def on_grid(self, first: int, n: int, rate_hz: float) -> MotionState:
        return self.at((first + np.arange(n)) / rate_hz)


def world_to_body(roll, pitch, yaw, v):
    """Body components R^T v of a world vector v for R = Rz(yaw) Ry(pitch) Rx(roll) (body to world)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    vx, vy, vz = v
    return np.array([
        cy * cp * vx + sy * cp * vy - sp * vz,
        (cy * sp * sr - sy * cr) * vx + (sy * sp * sr + cy * cr) * vy + cp * sr * vz,
        (cy * sp * cr + sy * sr) * vx + (sy * sp * cr - cy * sr) * vy + cp * cr * vz,
    ])


class ConstantMotionSource(Motion):
    """Constant f0 and Omega, alpha = 0."""

    def __init__(self, f0, omega):
        self._f0 = np.asarray(f0, float).reshape(3, 1)
        self._omega = np.asarray(omega, float).reshape(3, 1)

    def at(self, t_s):
        n = np.size(t_s)
        return MotionState(np.repeat(self._f0, n, axis=1), np.repeat(self._omega, n, axis=1), np.zeros((3, n)))


def static_motion(cfg: StaticMotion) -> Motion:
    """At rest: specific force = gravity reaction (world +Z) seen in the body at the given attitude."""
    r, p, y = (math.radians(v) for v in (cfg.roll_deg, cfg.pitch_deg, cfg.yaw_deg))
    return ConstantMotionSource(world_to_body(r, p, y, (0.0, 0.0, STANDARD_GRAVITY_M_S2)), (0.0, 0.0, 0.0))


class SinesMotionSource(Motion):
    """f0_i = offset + A sin(2 pi f t + phi); Omega_i likewise; alpha analytic."""

    def __init__(self, cfg: SinesMotion):
        ch = [(np.array([a]), np.array([f]), np.array([p])) for a, f, p in
              zip(cfg.accel_amp_m_s2 + cfg.omega_amp_rad_s, cfg.accel_freq_hz + cfg.omega_freq_hz,
                  cfg.accel_phase_rad + cfg.omega_phase_rad)]
        self._sum = SinusoidSum(ch, orders=2)
        self._f_off = np.array(cfg.accel_offset_m_s2).reshape(3, 1)
        self._w_off = np.array(cfg.omega_offset_rad_s).reshape(3, 1)

    def _state(self, v):
        return MotionState(self._f_off + v[:3, 0], self._w_off + v[3:, 0], v[3:, 1].copy())

    def at(self, t_s):
        return self._state(self._sum.at(t_s))

    def on_grid(self, first, n, rate_hz):
        return self._state(self._sum.on_grid(first, n, rate_hz))


def euler_rates_to_body(e, de, dde):
    """Body rate and its derivative from ZYX Euler angles (roll, pitch, yaw) and their derivatives.

    e, de, dde: (3, N) angle, rate, acceleration of (roll, pitch, yaw). Returns (omega, alpha), (3, N).
    """
    r, p, _ = e
    dr, dp, dy = de
    ddr, ddp, ddy = dde
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    omega = np.array([
        dr - dy * sp,
        dp * cr + dy * cp * sr,
        -dp * sr + dy * cp * cr,
    ])
    alpha = np.array([
        ddr - ddy * sp - dy * dp * cp,
        ddp * cr - dp * dr * sr + ddy * cp * sr - dy * dp * sp * sr + dy * dr * cp * cr,
        -ddp * sr - dp * dr * cr + ddy * cp * cr - dy * dp * sp * cr - dy * dr * cp * sr,
    ])
    return omega, alpha


class QuadcopterMotionSource(Motion):
    """Attitude (roll, pitch, yaw) and world acceleration, each a random sum of sinusoids (path
    components up to path_freq_hz plus gust components up to gust_freq_hz); body rates from the
    Euler kinematics, specific force f0 = R^T (a_world - g_world)."""

    def __init__(self, cfg: QuadcopterMotion, seed: int):
        rng = np.random.default_rng([seed, 0x0F1E])
        k = cfg.intensity

        def channel(rms_path, rms_gust):
            parts = [_random_sines(rng, cfg.components, cfg.path_freq_hz / 8, cfg.path_freq_hz, k * rms_path),
                     _random_sines(rng, cfg.gust_components, min(cfg.path_freq_hz, cfg.gust_freq_hz),
                                   cfg.gust_freq_hz, k * rms_gust)]
            return tuple(np.concatenate(x) for x in zip(*parts))

        self._att = SinusoidSum([channel(cfg.tilt_rad, cfg.gust_tilt_rad), channel(cfg.tilt_rad, cfg.gust_tilt_rad),
                                 channel(cfg.yaw_rad, cfg.gust_tilt_rad)], orders=3)
        self._acc = SinusoidSum([channel(cfg.accel_m_s2, cfg.gust_m_s2), channel(cfg.accel_m_s2, cfg.gust_m_s2),
                                 channel(cfg.vertical_accel_m_s2, cfg.gust_m_s2)], orders=1)

    def _state(self, att, acc):
        a_world = acc[:, 0]
        a_world[2] += STANDARD_GRAVITY_M_S2  # a - g with g = (0, 0, -9.80665)
        omega, alpha = euler_rates_to_body(att[:, 0], att[:, 1], att[:, 2])
        return MotionState(world_to_body(att[0, 0], att[1, 0], att[2, 0], a_world), omega, alpha)

    def at(self, t_s):
        return self._state(self._att.at(t_s), self._acc.at(t_s))

    def attitude(self, t_s) -> np.ndarray:
        """(3, N) roll, pitch, yaw (rad; R = Rz(yaw) Ry(pitch) Rx(roll) takes body to world)."""
        return self._att.at(t_s)[:, 0]

    def world_accel(self, t_s) -> np.ndarray:
        """(3, N) acceleration of the body origin in the world frame (Z up), gravity excluded."""
        return self._acc.at(t_s)[:, 0]

    def on_grid(self, first, n, rate_hz):
        return self._state(self._att.on_grid(first, n, rate_hz), self._acc.on_grid(first, n, rate_hz))


def _random_sines(rng, n, f_lo, f_hi, rms):
    """n sinusoids with log-uniform frequencies in [f_lo, f_hi], random phases, total RMS `rms`."""
    freq = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), n))
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    u = rng.uniform(0.5, 1.0, n) / np.sqrt(freq / f_lo)  # more amplitude at low frequency
    amp = rms * np.sqrt(2.0) * u / np.linalg.norm(u) if n else u
    return amp, freq, phase
