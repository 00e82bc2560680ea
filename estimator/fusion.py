"""Which body axis each disc's cos and sin coefficients measure, and the two-disc fusion.

Disc about X reads A_y cos + A_z sin, about Y A_z cos + A_x sin, about Z A_x cos + A_y sin:
disc d's cos coefficient is axis (d+1) % 3 and its sin coefficient axis (d+2) % 3. Body axis a is
seen by disc (a+2) % 3 (cos) and disc (a+1) % 3 (sin).
"""
from __future__ import annotations

import numpy as np

COS_DISC = (2, 0, 1)
"""For body axes X, Y, Z: the disc whose cos coefficient measures it."""
SIN_DISC = (1, 2, 0)
"""For body axes X, Y, Z: the disc whose sin coefficient measures it."""


def fuse(cos_coef, sin_coef, cos_var=None, sin_var=None):
    """(M, 3) body-axis estimates from per-disc (M, 3) cos/sin coefficients (NaN where unusable).

    With variances: inverse-variance weighted; without: the plain mean (the paper's average). An
    axis with one usable disc takes that disc's value; with none, NaN.
    """
    a = cos_coef[:, COS_DISC]
    b = sin_coef[:, SIN_DISC]
    if cos_var is None:
        wa = np.where(np.isfinite(a), 1.0, 0.0)
        wb = np.where(np.isfinite(b), 1.0, 0.0)
    else:
        wa = np.where(np.isfinite(a), 1.0 / np.maximum(cos_var[:, COS_DISC], 1e-300), 0.0)
        wb = np.where(np.isfinite(b), 1.0 / np.maximum(sin_var[:, SIN_DISC], 1e-300), 0.0)
        wa = np.where(np.isfinite(wa), wa, 0.0)
        wb = np.where(np.isfinite(wb), wb, 0.0)
    total = wa + wb
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (wa * np.nan_to_num(a) + wb * np.nan_to_num(b)) / total
    out[total == 0] = np.nan
    return out
