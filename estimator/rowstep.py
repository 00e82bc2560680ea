"""What one step between consecutive rows is, written once for every kernel (numba): the angle
a disc turned, whether the step is a gap (and whether it is broken), whether a reading is
saturated."""
from __future__ import annotations

import math

import numba

TWO_PI = 2.0 * math.pi
STEP_OK, STEP_LOST, STEP_BROKEN = 0, 1, 2
"""`step_kind`: consecutive rows; rows lost between them; the data cannot be trusted across it."""


@numba.njit(cache=True, nogil=True)
def angle_step(theta: float, theta_prev: float) -> float:
    """Signed angle turned from theta_prev to theta, rad, in [-pi, pi] (a disc turns less than
    half a turn between rows)."""
    d = theta - theta_prev
    if d > math.pi:
        d -= TWO_PI
    elif d < -math.pi:
        d += TWO_PI
    return d


@numba.njit(cache=True, nogil=True)
def step_kind(seq_step: int, dt_s: float, max_gap_s: float) -> int:
    """STEP_BROKEN when the sequence number or the time does not increase, STEP_LOST when the
    sequence skips rows or the time step is beyond max_gap_s, else STEP_OK."""
    if seq_step <= 0 or not (dt_s > 0.0):
        return STEP_BROKEN
    if seq_step != 1 or dt_s > max_gap_s:
        return STEP_LOST
    return STEP_OK


@numba.njit(cache=True, nogil=True)
def saturated(reading: float, level: float) -> bool:
    """A reading at or beyond the saturation level (either sign)."""
    return abs(reading) >= level
