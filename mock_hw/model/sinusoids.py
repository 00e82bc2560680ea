"""Sums of sinusoids and their time derivatives, evaluated exactly and fast.

Channel j is  x_j(t) = sum_k A_jk sin(2 pi f_jk t + phi_jk).  At arbitrary times it is evaluated
directly; on a uniform sample grid t_n = n / rate_hz it uses exp(i w t_n) = exp(i w t_b) exp(i w m / rate)
with a per-block base and a precomputed table, i.e. one complex matrix product per block instead of
a sine per sample and component. Both give the same values to rounding.
"""
from __future__ import annotations

import numpy as np

GRID_BLOCK = 4096
"""Samples per internal block of the grid path (blocks are aligned to sample index 0)."""


class SinusoidSum:
    """Several channels, each a sum of sinusoids, with derivatives up to `orders - 1`."""

    def __init__(self, channels: list[tuple[np.ndarray, np.ndarray, np.ndarray]], orders: int):
        """channels: per channel (amplitude, frequency_hz, phase_rad) arrays of equal length."""
        self.orders = orders
        self._amp = [np.asarray(a, float) for a, _, _ in channels]
        self._w = [2.0 * np.pi * np.asarray(f, float) for _, f, _ in channels]
        self._phi = [np.asarray(p, float) for _, _, p in channels]
        # weight of component k in derivative d: A w^d, applied to sin(. + d pi/2) = Im(i^d e^{i.})
        self._weights = [
            np.stack([a * w**d * (1j) ** d for d in range(orders)], axis=1)
            for a, w in zip(self._amp, self._w)
        ]
        self._tables: dict[float, list[np.ndarray]] = {}
        self._block_cache: tuple[float, int, np.ndarray] | None = None

    @property
    def n_channels(self) -> int:
        return len(self._amp)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """(channels, orders, N): derivative d of channel j at arbitrary times.

        Summed component by component with elementwise operations, so each value is independent
        of how many times are passed at once (a matrix product's rounding may depend on the shape).
        """
        t_s = np.asarray(t_s, float)
        out = np.zeros((self.n_channels, self.orders, t_s.size))
        for j, (amp, w, phi) in enumerate(zip(self._amp, self._w, self._phi)):
            for a, wk, pk in zip(amp, w, phi):
                ph = wk * t_s + pk
                sin, cos = np.sin(ph), np.cos(ph)
                for d in range(self.orders):
                    term = (sin, cos, -sin, -cos)[d % 4]
                    out[j, d] += (a * wk**d) * term
        return out

    def on_grid(self, first: int, n: int, rate_hz: float) -> np.ndarray:
        """(channels, orders, n) at t = (first + i) / rate_hz, i = 0..n-1 (same values as `at`)."""
        out = np.empty((self.n_channels, self.orders, n))
        pos = 0
        for b in range(first // GRID_BLOCK, (first + n - 1) // GRID_BLOCK + 1 if n else 0):
            blk = self._grid_block(b, rate_hz)
            lo = max(first - b * GRID_BLOCK, 0)
            hi = min(first + n - b * GRID_BLOCK, GRID_BLOCK)
            out[:, :, pos:pos + hi - lo] = blk[:, :, lo:hi]
            pos += hi - lo
        return out

    def _grid_block(self, b: int, rate_hz: float) -> np.ndarray:
        c = self._block_cache
        if c is not None and c[0] == rate_hz and c[1] == b:
            return c[2]
        tables = self._tables.get(rate_hz)
        if tables is None:
            m = np.arange(GRID_BLOCK) / rate_hz
            tables = [np.exp(1j * np.multiply.outer(m, w)) for w in self._w]
            self._tables[rate_hz] = tables
        t_b = b * GRID_BLOCK / rate_hz
        blk = np.zeros((self.n_channels, self.orders, GRID_BLOCK))
        for j, (w, phi, wts, tab) in enumerate(zip(self._w, self._phi, self._weights, tables)):
            if w.size == 0:
                continue
            ph = w * t_b + phi
            base = np.cos(ph) + 1j * np.sin(ph)
            blk[j] = (tab @ (base[:, None] * wts)).imag.T
        self._block_cache = (rate_hz, b, blk)
        return blk
