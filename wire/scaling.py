"""Physical values <-> wire counts, the one quantisation both ends use (round to nearest, ties to even)."""
from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
US_WRAP = 1 << 32
"""The device clock on the wire is microseconds modulo 2**32 (wraps every 71.6 minutes)."""
ACCEL_COUNTS_MAX = 2**31 - 1
"""Accelerometer counts travel as int32: a rig's full scale is at most this many LSBs."""
ENCODER_CPR_MAX = 2**32 - 1
"""Encoder counts travel as u32, and INFO gives the counts per revolution as u32."""


def accel_to_counts(accel_m_s2: np.ndarray, lsb_m_s2: float, full_scale_m_s2: float) -> np.ndarray:
    """counts = rint(accel / lsb), saturated at +-rint(full_scale / lsb); int32."""
    limit = min(round(full_scale_m_s2 / lsb_m_s2), ACCEL_COUNTS_MAX)
    return np.clip(np.rint(np.asarray(accel_m_s2) / lsb_m_s2), -limit, limit).astype(np.int32)


def counts_to_accel(counts: np.ndarray, lsb_m_s2: float) -> np.ndarray:
    """accel_m_s2 = counts * lsb; float64."""
    return np.asarray(counts, dtype=np.float64) * lsb_m_s2


def angle_to_counts(angle_rad: np.ndarray, cpr: int) -> np.ndarray:
    """counts = rint(angle * cpr / 2 pi) mod cpr; uint32 in [0, cpr)."""
    return np.mod(np.rint(np.asarray(angle_rad) * (cpr / TWO_PI)), cpr).astype(np.uint32)


def counts_to_angle(counts: np.ndarray, cpr: int) -> np.ndarray:
    """angle_rad = (counts mod cpr) * 2 pi / cpr; float64 in [0, 2 pi)."""
    return np.mod(np.asarray(counts, dtype=np.int64), cpr) * (TWO_PI / cpr)


def time_to_us(t_s: np.ndarray) -> np.ndarray:
    """Device clock on the wire: rint(t_s * 1e6) mod 2**32; uint32."""
    return np.mod(np.rint(np.asarray(t_s, dtype=np.float64) * 1e6), US_WRAP).astype(np.uint32)
