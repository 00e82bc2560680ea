"""The speed schedule of a calibration sweep: which rates, in which order, every disc together."""
from __future__ import annotations

import math

from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

DEFAULT_LEVELS = 5
HEADROOM = 0.85
"""Centripetal plus gravity stay below this fraction of the accelerometer's full scale."""
SLOWEST_FRACTION = 0.2
"""The slowest level's w^2 is this fraction of the fastest's."""


def default_disc_rates(rig: RigInfo, gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
                   levels: int = DEFAULT_LEVELS) -> list[float]:
    """|rate| levels evenly spaced in w^2 up to the fastest rate that keeps r w^2 + g inside the
    full scale (and inside the rig's speed limit)."""
    r = max(rig.radius_m)
    w_fs = math.sqrt(max(HEADROOM * rig.accel_full_scale_m_s2 - gravity_m_s2, 0.0) / r)
    w_max = min(w_fs, rig.max_rate_rad_s)
    steps = [SLOWEST_FRACTION + (1.0 - SLOWEST_FRACTION) * i / (levels - 1) for i in range(levels)]
    return [round(w_max * math.sqrt(f), 1) for f in steps]


def schedule(disc_rates_rad_s) -> list[float]:
    """Signed rates in sweep order: each |level| forwards then backwards, levels alternating from
    the ends inwards (slowest, fastest, next slowest, ...) so that w^2 does not follow time and a
    slow drift is not taken for the centripetal term."""
    mags = sorted({abs(float(s)) for s in disc_rates_rad_s})
    order = []
    lo, hi = 0, len(mags) - 1
    while lo <= hi:
        order.append(mags[lo])
        if hi != lo:
            order.append(mags[hi])
        lo, hi = lo + 1, hi - 1
    return [r for m in order for r in (m, -m)]
