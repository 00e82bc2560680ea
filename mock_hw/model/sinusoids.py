"""Sums of sinusoids and their time derivatives, evaluated exactly and fast.

Channel j is  x_j(t) = sum_k A_jk sin(2 pi f_jk t + phi_jk).  At arbitrary times each component is
evaluated directly. On a uniform sample grid t_n = n / rate_hz, blocks of GRID_BLOCK samples
aligned to n = 0 use the angle-addition formula sin(b + w m / rate) = sin b cos(w m / rate) +
cos b sin(w m / rate) with the cos/sin tables of one block precomputed: one weighted sum (einsum,
no BLAS, always over whole blocks) instead of a sine per sample and component. Both give the
same values to rounding, and neither depends on how the caller chunks its requests.
"""
from __future__ import annotations

import numpy as np

GRID_BLOCK = 4096
"""Samples per internal block of the grid path."""


class SinusoidSum:
    """Several channels, each a sum of sinusoids, with derivatives up to `orders - 1`."""

    def __init__(self, channels: list[tuple[np.ndarray, np.ndarray, np.ndarray]], orders: int):
        """channels: per channel (amplitude, frequency_hz, phase_rad) arrays of equal length."""
        self.orders = orders
        self._amp = [np.asarray(a, float) for a, _, _ in channels]
        self._w = [2.0 * np.pi * np.asarray(f, float) for _, f, _ in channels]
        self._phi = [np.asarray(p, float) for _, _, p in channels]
        # derivative d of A sin(x) is A w^d sin(x + d pi/2) = sign_d A w^d (sin x if d even else cos x)
        self._coef = [np.stack([a * w**d for d in range(orders)]) for a, w in zip(self._amp, self._w)]
        self._sign = np.array([1.0 if d % 4 < 2 else -1.0 for d in range(orders)])[:, None]
        self._even = (np.arange(orders) % 2 == 0)[:, None]
        # the direct path: channels padded to the same number of components (zero amplitude)
        k_max = max((w.size for w in self._w), default=0)

        def pad(x):
            return np.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, k_max - x.shape[-1])])

        self._w_pad = np.array([pad(w) for w in self._w]).reshape(len(self._w), k_max)
        self._phi_pad = np.array([pad(p) for p in self._phi]).reshape(len(self._w), k_max)
        weights = np.array([pad(self._sign * c) for c in self._coef]).reshape(len(self._w), orders, k_max)
        self._w_even, self._w_odd = weights[:, 0::2], weights[:, 1::2]
        self._tables: dict[float, list[np.ndarray]] = {}
        self._block_cache: tuple[float, int, np.ndarray] | None = None

    @property
    def n_channels(self) -> int:
        return len(self._amp)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """(channels, orders, N): derivative d of channel j at arbitrary times.

        The components are summed one after the other with elementwise operations, so each value
        is independent of how many times are passed at once.
        """
        t_s = np.asarray(t_s, float)
        ph = self._w_pad[:, :, None] * t_s + self._phi_pad[:, :, None]
        sin, cos = np.sin(ph), np.cos(ph)
        even = np.zeros((self.n_channels, self._w_even.shape[1], t_s.size))
        odd = np.zeros((self.n_channels, self._w_odd.shape[1], t_s.size))
        for k in range(ph.shape[1]):
            even += self._w_even[:, :, k, None] * sin[:, None, k]
            odd += self._w_odd[:, :, k, None] * cos[:, None, k]
        out = np.empty((self.n_channels, self.orders, t_s.size))
        out[:, 0::2], out[:, 1::2] = even, odd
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
            tables = [np.concatenate([np.cos(np.multiply.outer(w, m)), np.sin(np.multiply.outer(w, m))])
                      for w in self._w]
            self._tables[rate_hz] = tables
        t_b = b * GRID_BLOCK / rate_hz
        blk = np.zeros((self.n_channels, self.orders, GRID_BLOCK))
        for j, (w, phi, coef, tab) in enumerate(zip(self._w, self._phi, self._coef, tables)):
            if w.size == 0:
                continue
            base = w * t_b + phi
            bs, bc = np.sin(base), np.cos(base)
            # order d: sign coef (bs C + bc S) for even d, sign coef (bc C - bs S) for odd d
            on_c = self._sign * coef * np.where(self._even, bs, bc)
            on_s = self._sign * coef * np.where(self._even, bc, -bs)
            blk[j] = np.einsum("kn,dk->dn", tab, np.concatenate([on_c, on_s], axis=1))
        self._block_cache = (rate_hz, b, blk)
        return blk
