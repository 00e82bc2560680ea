"""The ideal disc readings against closed forms derived here by hand (not by the model code):
pure spin, cross-axis rates (the digest's DC and 2w terms), gravity at known attitudes
(eqs 12-14), and the lever arm of an offset disc centre."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mock_hw.model import Simulator
from mock_hw.model.scene_loader import scene_from_dict

G = 9.80665
R = 0.005
W = 100.0


def run(toml: str, n: int = 4000):
    scene = scene_from_dict(tomllib.loads(toml), "test.toml", Path("."))
    return Simulator(scene).next_block(n)


def close(actual, expected, scale):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9 * scale)


RIG = f"""
duration_s = 1.0
[rig]
disc_rates_rad_s = [{W}, {W}, {W}]
radius_m = {R}
sampling = 4000.0
"""

# (e1, e2, n) of each disc: the disc about X has u = (0, cos, sin), about Y (sin, 0, cos), about Z (cos, sin, 0)
LOCAL = {0: (1, 2, 0), 1: (2, 0, 1), 2: (0, 1, 2)}


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("rate", [-7.0, 0.0, 3.5])
def test_pure_spin_dc_is_minus_r_total_rate_squared(axis, rate):
    omega = [0.0, 0.0, 0.0]
    omega[axis] = rate
    b = run(RIG + f"""
[motion]
kind = "constant"
accel_m_s2 = [0.0, 0.0, 0.0]
omega_rad_s = {omega}
""")
    a = b.samples.accel_m_s2[:, axis]
    close(a, -R * (W + rate) ** 2, R * (W + abs(rate)) ** 2)


@pytest.mark.parametrize("omega", [(0.7, -1.3, 2.1), (-2.0, 0.5, -0.25)])
def test_cross_axis_rates_give_dc_and_twice_spin_harmonics(omega):
    b = run(RIG + f"""
[motion]
kind = "constant"
accel_m_s2 = [0.0, 0.0, 0.0]
omega_rad_s = {list(omega)}
""")
    th = b.samples.angle_rad
    for disc in range(3):
        e1, e2, n = LOCAL[disc]
        o1, o2, on = omega[e1], omega[e2], omega[n]
        dc = -R * (W + on) ** 2 - R * (o1**2 + o2**2) / 2
        c2 = R * (o1**2 - o2**2) / 2
        s2 = R * o1 * o2
        a = b.samples.accel_m_s2[:, disc]
        close(a, dc + c2 * np.cos(2 * th[:, disc]) + s2 * np.sin(2 * th[:, disc]), R * W**2)
        # the same through a least-squares fit of DC and the 2w harmonic
        basis = np.c_[np.ones_like(a), np.cos(2 * th[:, disc]), np.sin(2 * th[:, disc])]
        coef = np.linalg.lstsq(basis, a, rcond=None)[0]
        close(coef, [dc, c2, s2], R * W**2)


def gravity_in_body(roll, pitch):
    """World up (specific force at rest) in body axes, FLU, ZYX angles: by hand."""
    return G * np.array([-math.sin(pitch), math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch)])


@pytest.mark.parametrize("roll_deg,pitch_deg,yaw_deg", [(0, 0, 0), (90, 0, 0), (0, 90, 0), (0, -30, 0),
                                                        (25, -40, 0), (25, -40, 130)])
def test_gravity_at_known_attitudes_follows_eqs_12_to_14(roll_deg, pitch_deg, yaw_deg):
    b = run(RIG + f"""
[motion]
kind = "static"
roll_deg = {roll_deg}
pitch_deg = {pitch_deg}
yaw_deg = {yaw_deg}
""")
    ax, ay, az = gravity_in_body(math.radians(roll_deg), math.radians(pitch_deg))
    th = b.samples.angle_rad
    a = b.samples.accel_m_s2
    centripetal = -R * W**2
    close(a[:, 2], ax * np.cos(th[:, 2]) + ay * np.sin(th[:, 2]) + centripetal, G)  # eq 12
    close(a[:, 1], ax * np.sin(th[:, 1]) + az * np.cos(th[:, 1]) + centripetal, G)  # eq 13
    close(a[:, 0], ay * np.cos(th[:, 0]) + az * np.sin(th[:, 0]) + centripetal, G)  # eq 14
    close(b.truth_accel_m_s2, np.tile([ax, ay, az], (len(a), 1)), G)
    close(b.fixed_accel_m_s2, np.tile([ax, ay, az], (len(a), 1)), G)


def test_lever_arm_of_offset_disc_centres():
    centres = [[0.03, -0.02, 0.01], [-0.015, 0.04, 0.02], [0.01, 0.02, -0.05]]
    amp, freq, phase, off = [1.5, -0.8, 2.0], [1.3, 0.7, 2.1], [0.2, 1.0, -0.5], [0.3, -0.4, 0.6]
    f0 = [0.4, -0.3, 9.0]
    b = run(RIG.replace("[rig]", "[rig]\ncentre_m = " + str(centres)) + f"""
[motion]
kind = "sines"
accel_offset_m_s2 = {f0}
omega_offset_rad_s = {off}
omega_amp_rad_s = {amp}
omega_freq_hz = {freq}
omega_phase_rad = {phase}
""")
    t = b.samples.t_s[:, None]
    wf = 2 * np.pi * np.array(freq)
    omega = np.array(off) + np.array(amp) * np.sin(wf * t + phase)
    alpha = np.array(amp) * wf * np.cos(wf * t + phase)
    np.testing.assert_allclose(b.truth_omega_rad_s, omega, rtol=0, atol=1e-12)
    for disc in range(3):
        e1, e2, n = LOCAL[disc]
        th = b.samples.angle_rad[:, disc]
        u = np.zeros((len(th), 3))
        u[:, e1], u[:, e2] = np.cos(th), np.sin(th)
        tang = np.zeros_like(u)
        tang[:, e1], tang[:, e2] = -np.sin(th), np.cos(th)
        p = np.array(centres[disc]) + R * u
        f = (np.array(f0) + np.cross(alpha, p) + np.cross(omega, np.cross(omega, p))
             + 2 * np.cross(omega, W * R * tang) - R * W**2 * u)
        close(b.samples.accel_m_s2[:, disc], np.sum(f * u, axis=1), R * W**2)
        # the fixed twin sits at the disc centre, along body axis `disc`
        c = np.array(centres[disc])
        fc = np.array(f0) + np.cross(alpha, c) + np.cross(omega, np.cross(omega, c))
        close(b.fixed_accel_m_s2[:, disc], fc[:, disc], G)
