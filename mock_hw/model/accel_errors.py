"""Accelerometer error model, applied to the ideal readings of three sensors (rows X, Y, Z):

    y = (1 + scale_error) (f_u + cross_tangential f_t + cross_normal f_n)
        + bias + drift t + walk(t) + temp_coeff (T(t) - T(0)) + sigma z
then clipped to +-full_scale and rounded to the LSB (each only when set). z is drawn per sample
index (noise.IndexedNormals); the random-walk state is carried from call to call.
"""
from __future__ import annotations

import numpy as np

from .noise import IndexedNormals
from .scene import SensorConfig, TemperatureConfig


def _col(cfgs, name) -> np.ndarray:
    return np.array([float(getattr(c, name)) for c in cfgs]).reshape(3, 1)


class AccelErrors:
    """Errors of three accelerometers; call `apply` on consecutive sample ranges, in order."""

    def __init__(self, cfgs: tuple[SensorConfig, SensorConfig, SensorConfig], temperature: TemperatureConfig,
                 seed: int, noise_stream: int, walk_stream: int):
        self._gain = 1.0 + _col(cfgs, "scale_error")
        self._ct, self._cn = _col(cfgs, "cross_tangential"), _col(cfgs, "cross_normal")
        self._bias, self._drift = _col(cfgs, "bias_m_s2"), _col(cfgs, "drift_m_s3")
        self._walk_sigma = _col(cfgs, "bias_walk_m_s2_rts")
        self._sigma = np.sqrt(_col(cfgs, "noise_var_m2_s4"))
        self._temp_coeff = _col(cfgs, "temp_coeff_m_s2_degc")
        self._fs = _col(cfgs, "full_scale_m_s2")
        self._lsb = _col(cfgs, "lsb_m_s2")
        self._temperature = temperature
        self._on = {name: bool(np.any(v)) for name, v in (
            ("gain", self._gain != 1.0), ("bias", self._bias), ("drift", self._drift), ("walk", self._walk_sigma),
            ("noise", self._sigma), ("temp", self._temp_coeff), ("fs", self._fs), ("lsb", self._lsb),
            ("cross", np.hstack([self._ct, self._cn])))}
        self._noise = IndexedNormals(seed, noise_stream)
        self._walk_z = IndexedNormals(seed, walk_stream)
        self._walk = np.zeros((3, 1))
        self._walk_t = 0.0
        self._next_seq = 0

    @property
    def cross_axes(self) -> bool:
        """Whether the tangential and normal components are needed."""
        return self._on["cross"]

    def apply(self, first_seq: int, t_stamp: np.ndarray, t_sample: np.ndarray, f_u: np.ndarray,
              f_t: np.ndarray | None = None, f_n: np.ndarray | None = None) -> np.ndarray:
        """(3, N) readings for samples first_seq.. with timestamps t_stamp (N,) taken at the
        instants t_sample ((3, N) or (N,)); f_* are (3, N) ideal components."""
        if first_seq != self._next_seq:
            raise ValueError(f"samples must be generated in order: expected {self._next_seq}, got {first_seq}")
        n = t_stamp.size
        self._next_seq += n
        on = self._on
        y = f_u
        if on["cross"]:
            y = y + self._ct * f_t + self._cn * f_n
        if on["gain"]:
            y = self._gain * y
        else:
            y = y.copy()
        if on["bias"]:
            y += self._bias
        if on["drift"]:
            y += self._drift * t_sample
        if on["temp"]:
            temp = self._temperature
            y += self._temp_coeff * (temp.at(t_sample) - temp.start_degc)
        if on["walk"] and n:
            dt = np.diff(t_stamp, prepend=self._walk_t)
            inc = self._walk_sigma * np.sqrt(np.maximum(dt, 0.0)) * self._walk_z.take(first_seq, n).T
            walk = np.cumsum(np.concatenate([self._walk, inc], axis=1), axis=1)[:, 1:]
            self._walk, self._walk_t = walk[:, -1:].copy(), float(t_stamp[-1])
            y += walk
        if on["noise"] and n:
            y += self._sigma * self._noise.take(first_seq, n).T
        if on["fs"]:
            fs = np.where(self._fs > 0, self._fs, np.inf)
            np.clip(y, -fs, fs, out=y)
        if on["lsb"]:
            lsb = np.where(self._lsb > 0, self._lsb, 1.0)
            y = np.where(self._lsb > 0, np.round(y / lsb) * lsb, y)
        return y
