"""Physical constants and the axis convention (body X forward, Y left, Z up)."""

STANDARD_GRAVITY_M_S2 = 9.80665
AXES = ("x", "y", "z")
"""Column order of every (N, 3) array: the discs about body X, Y, Z (or body axes X, Y, Z)."""
