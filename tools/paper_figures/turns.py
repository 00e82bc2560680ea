"""The paper's sample indexing: turn n holds samples 4n-3, 4n-2, 4n-1, 4n at theta = pi/2, pi,
3 pi/2, 0, and eqs 12-14 say which half-differences of them measure each body axis (derived, and
as typeset)."""
from __future__ import annotations

import math
import sys

import numpy as np

HALF_PI = 0.5 * math.pi
AXES = "XYZ"
DISC = ("disc about X", "disc about Y", "disc about Z")

# Eqs 12-14: each disc's reading is A[cos axis] cos(theta) + A[sin axis] sin(theta) + DC.
EQ12_14 = {2: (0, 1), 1: (2, 0), 0: (1, 2)}
"""disc -> (body axis of its cos coefficient, body axis of its sin coefficient)."""
COS_PAIR = (0, 2)
"""(a[4n] - a[4n-2]) / 2: theta = 0 minus theta = pi (indices as 4n - k)."""
SIN_PAIR = (3, 1)
"""(a[4n-3] - a[4n-1]) / 2: theta = pi/2 minus theta = 3 pi/2."""


def derived_pairs(sin_pair=SIN_PAIR):
    """Body axis -> the two (disc, pair) half-differences that eqs 12-14 say measure it."""
    out = {a: [] for a in range(3)}
    for disc, (cos_axis, sin_axis) in sorted(EQ12_14.items(), reverse=True):
        out[cos_axis].append((disc, COS_PAIR))
        out[sin_axis].append((disc, sin_pair))
    return out


# The pairs as typeset (disc X: 0, Y: 1, Z: 2).
TYPESET_25_26 = {0: [(2, COS_PAIR), (1, SIN_PAIR)], 1: [(2, SIN_PAIR), (0, SIN_PAIR)],
                 2: [(1, COS_PAIR), (0, COS_PAIR)]}
TYPESET_31_38 = {0: [(2, COS_PAIR), (1, SIN_PAIR)], 1: [(2, SIN_PAIR), (0, COS_PAIR)],
                 2: [(1, COS_PAIR), (0, COS_PAIR)]}
VARIANTS = {
    "derived": ("pairs derived from eqs 12-14", derived_pairs()),
    "eq25-26": ("as typeset in eqs 25-26 (disc X pairs swapped)", TYPESET_25_26),
    "eq31-38": ("as typeset in eqs 31-32 and 37-38 (disc X: a[4n] - a[4n-2] for Y and Z)", TYPESET_31_38),
    "phase": ("eqs 12-14 pairs, opposite phase convention (sample 4n-3 at 3 pi/2)", derived_pairs((1, 3))),
}

# Rate scenes: the Table 1 rig and sensors (drift off), rate steps about one axis from an attitude


def paper_turns(angle: np.ndarray) -> np.ndarray:
    """(n, 4) sample rows of the paper's turns n = 1, 2, ...: samples 4n-3, 4n-2, 4n-1, 4n at
    theta = pi/2, pi, 3 pi/2, 0 (checked against the encoder angles of all three discs)."""
    q = np.rint(angle / HALF_PI)
    level = q.astype(int) % 4
    if np.abs(angle - q * HALF_PI).max() > 1e-6 or (level != level[:, :1]).any():
        sys.exit("paper_figures: the log is not quarter-turn sampling with the three discs in phase")
    start = int(np.argmax(level[:, 0] == 1))
    n = (len(angle) - start) // 4
    rows = start + np.arange(4 * n).reshape(n, 4)
    if (level[rows, 0] != [1, 2, 3, 0]).any():
        sys.exit("paper_figures: a turn does not pass pi/2, pi, 3 pi/2, 0 in order")
    return rows


def at(rows: np.ndarray, k: int) -> np.ndarray:
    """Rows of sample 4n - k of every turn."""
    return rows[:, 3 - k]
