"""Replay of a logged IMU record (CSV `t_s,ax,ay,az,gx,gy,gz`) as a smooth motion source.

Specific force and rate are cubic splines through the logged samples (non-uniform spacing and
gaps are fine); alpha is the rate spline's derivative. FRD records become FLU by negating y and z.
Scene time 0 is the file's first sample plus start_s. Past the end of the file the last values are
held (alpha = 0); `load_scene` refuses a duration longer than the file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .motion import Motion, MotionState
from .scene import ReplayMotion

HEADER = ("t_s", "ax", "ay", "az", "gx", "gy", "gz")


def read_replay_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s (N,), accel (N, 3), gyro (N, 3)) as in the file; ValueError says what is wrong."""
    with open(path, encoding="utf-8") as f:
        header = tuple(h.strip() for h in f.readline().strip().split(","))
        if header != HEADER:
            raise ValueError(f"header must be {','.join(HEADER)}, got {','.join(header)!r}")
        try:
            data = np.loadtxt(f, delimiter=",", ndmin=2)
        except ValueError as e:
            raise ValueError(f"not numeric CSV: {e}") from None
    if data.shape[1] != 7 or data.shape[0] < 4:
        raise ValueError(f"need at least 4 rows of 7 columns, got {data.shape[0]} x {data.shape[1]}")
    if not np.all(np.isfinite(data)):
        raise ValueError("contains NaN or infinite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError("t_s must increase strictly")
    return data[:, 0], data[:, 1:4], data[:, 4:7]


class ReplayMotionSource(Motion):
    def __init__(self, cfg: ReplayMotion):
        t, acc, gyro = read_replay_csv(Path(cfg.path))
        if cfg.axes == "FRD":
            flip = np.array([1.0, -1.0, -1.0])
            acc, gyro = acc * flip, gyro * flip
        self._t0 = t[0] + cfg.start_s
        self._t_end = t[-1] - self._t0
        self._t_begin = t[0] - self._t0
        from scipy.interpolate import CubicSpline  # imported here: slow to import, needed only by replays

        self._accel = CubicSpline(t - self._t0, acc, axis=0)
        self._gyro = CubicSpline(t - self._t0, gyro, axis=0)
        self._dgyro = self._gyro.derivative()

    def at(self, t_s):
        t_s = np.asarray(t_s, float)
        t = np.clip(t_s, self._t_begin, self._t_end)
        alpha = self._dgyro(t)
        alpha[(t != t_s)] = 0.0  # held outside the record
        return MotionState(self._accel(t).T.copy(), self._gyro(t).T.copy(), alpha.T.copy())
