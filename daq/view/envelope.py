"""Display decimation that keeps what a reader must see: each bin of rows becomes its time, the
minimum, maximum and mean of every column (NaN-aware), so that a fast signal drawn at screen
resolution shows its true extent instead of aliasing into moire. Bins double in width whenever
there are more than `max_bins`, so a growing log always fits the page."""
from __future__ import annotations

import math

import numpy as np


def reduce_bins(t_s: np.ndarray, values: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """Bins of k rows (the last may be short): t (mean), n, lo, hi, sum and finite counts."""
    idx = np.arange(0, len(t_s), k)
    n = np.diff(np.append(idx, len(t_s)))
    finite = np.isfinite(values)
    return {"t": np.add.reduceat(t_s, idx) / n, "n": n.astype(np.int64),
            "lo": np.fmin.reduceat(values, idx, axis=0), "hi": np.fmax.reduceat(values, idx, axis=0),
            "sum": np.add.reduceat(np.where(finite, values, 0.0), idx, axis=0),
            "finite": np.add.reduceat(finite.astype(np.int64), idx, axis=0)}


def merge_pairs(b: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Adjacent bins merged two by two (an odd last bin stays as it is)."""
    m = len(b["t"]) // 2 * 2
    out = {}
    n = b["n"][:m:2] + b["n"][1:m:2]
    out["t"] = (b["t"][:m:2] * b["n"][:m:2] + b["t"][1:m:2] * b["n"][1:m:2]) / n
    out["n"] = n
    out["lo"] = np.fmin(b["lo"][:m:2], b["lo"][1:m:2])
    out["hi"] = np.fmax(b["hi"][:m:2], b["hi"][1:m:2])
    out["sum"] = b["sum"][:m:2] + b["sum"][1:m:2]
    out["finite"] = b["finite"][:m:2] + b["finite"][1:m:2]
    return {key: np.concatenate([out[key], b[key][m:]]) for key in b}


class Envelope:
    """Binned (N, C) series, fed in arrival order. `version` changes when bins were merged (a
    display must take everything again); otherwise rows past what it has are new."""

    def __init__(self, columns: int, max_bins: int = 3000, first_bin_rows: int = 1) -> None:
        self.columns = columns
        self.max_bins = max_bins
        self.k = max(1, first_bin_rows)
        self.version = 0
        self._bins = {"t": np.empty(0), "n": np.empty(0, dtype=np.int64), "lo": np.empty((0, columns)),
                      "hi": np.empty((0, columns)), "sum": np.empty((0, columns)),
                      "finite": np.empty((0, columns), dtype=np.int64)}
        self._pending_t = np.empty(0)
        self._pending_v = np.empty((0, columns))

    def __len__(self) -> int:
        return len(self._bins["t"])

    @property
    def rows(self) -> int:
        """Rows in the bins (not those waiting for a bin to fill)."""
        return int(self._bins["n"].sum())

    def add(self, t_s: np.ndarray, values: np.ndarray, final: bool = False) -> None:
        """New rows; only whole bins are made, unless `final` (the log is complete)."""
        t = np.concatenate([self._pending_t, t_s])
        v = np.concatenate([self._pending_v, np.asarray(values, dtype=np.float64).reshape(len(t_s), self.columns)])
        whole = len(t) if final else len(t) // self.k * self.k
        self._pending_t, self._pending_v = t[whole:], v[whole:]
        if whole:
            new = reduce_bins(t[:whole], v[:whole], self.k)
            self._bins = {key: np.concatenate([self._bins[key], new[key]]) for key in self._bins}
        while len(self) > self.max_bins:
            self._bins = merge_pairs(self._bins)
            self.k *= 2
            self.version += 1

    def series(self, start: int = 0) -> dict[str, np.ndarray]:
        """Bins from `start` on: t, lo, hi, mean (columns (M, C))."""
        b = {key: v[start:] for key, v in self._bins.items()}
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(b["finite"] > 0, b["sum"] / np.maximum(b["finite"], 1), np.nan)
        return {"t": b["t"], "lo": b["lo"], "hi": b["hi"], "mean": mean}


def first_bin_rows(rows_per_s: float, bins_per_s: float = 50.0) -> int:
    """Rows in a bin at the start: about `bins_per_s` bins a second (finer than any screen)."""
    return max(1, math.ceil(rows_per_s / bins_per_s)) if math.isfinite(rows_per_s) and rows_per_s > 0 else 1
