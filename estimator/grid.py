"""Output instants k / rate_hz of windowed methods: each is emitted once, when the first sample
at or after it has arrived, so the output does not depend on how the input is chunked."""
from __future__ import annotations

import math

import numpy as np


class OutputGrid:
    def __init__(self, rate_hz: float):
        self.rate_hz = rate_hz
        self._next: int | None = None

    def take(self, t_first: float | None, t_last: float) -> np.ndarray:
        """Grid instants not yet taken that are <= t_last; t_first starts the grid (first batch)."""
        r = self.rate_hz
        if self._next is None:
            if t_first is None:
                return np.empty(0)
            k = math.ceil(t_first * r)
            while (k - 1) / r >= t_first:
                k -= 1
            while k / r < t_first:
                k += 1
            self._next = k
        if t_last == -math.inf:
            return np.empty(0)
        k_last = math.floor(t_last * r)
        while (k_last + 1) / r <= t_last:
            k_last += 1
        while k_last / r > t_last:
            k_last -= 1
        if k_last < self._next:
            return np.empty(0)
        ks = np.arange(self._next, k_last + 1)
        self._next = k_last + 1
        return ks / r


def forward_fill(x: np.ndarray, before: float) -> np.ndarray:
    """x with every NaN replaced by the latest finite value before it (`before` for leading NaNs)."""
    x = np.append(before, x)
    idx = np.where(np.isfinite(x), np.arange(len(x)), 0)
    np.maximum.accumulate(idx, out=idx)
    return x[idx][1:]
