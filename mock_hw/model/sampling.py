"""Sample clocks: a fixed output data rate, or quarter-turn triggering on the reference disc.

Quarter-turn: a sample is taken whenever the reference disc's corrected encoder angle crosses a
multiple of pi/2. Crossings are found on a fixed global grid of cells (GRID_S, plus the instants
where the disc's motion changes: commands, reversals, zero-rate points, so the angle is monotonic
in every cell) and located by a safeguarded Newton iteration (vectorised) to rounding level. The cells do not depend on
how the caller chunks its requests, so neither do the sample times.
"""
from __future__ import annotations

import math

import numpy as np

from .disc import DiscModel

GRID_S = 1.0 / 1024.0
LOOKAHEAD_S = 0.25
"""Crossings are searched at least this far ahead (amortises small requests)."""
NEWTON_STEPS = 8
QUARTER = 0.5 * math.pi


class FixedRateClock:
    """Sample n at t = n / rate_hz."""

    def __init__(self, rate_hz: float):
        self.rate_hz = rate_hz

    def times(self, first: int, n: int) -> np.ndarray:
        return (first + np.arange(n)) / self.rate_hz

    def count_before(self, t_s: float) -> int:
        """Number of samples with time < t_s."""
        if t_s <= 0:
            return 0
        n = math.ceil(t_s * self.rate_hz)
        while n > 0 and (n - 1) / self.rate_hz >= t_s:
            n -= 1
        while n / self.rate_hz < t_s:
            n += 1
        return n


class QuarterTurnClock:
    """Crossing instants of the reference disc's measured angle (theta - offset_error) through k pi/2."""

    def __init__(self, disc: DiscModel, offset_error_rad: float):
        self._disc = disc
        self._delta = offset_error_rad
        self._searched_to = -GRID_S  # so that a crossing exactly at t = 0 is found
        self._last_t = -math.inf
        self._pend_t = np.empty(0)
        self._pend_level = np.empty(0, dtype=np.int64)

    def _x(self, t: np.ndarray) -> np.ndarray:
        return (self._disc.at(t).theta - self._delta) / QUARTER

    def _search(self, t_stop: float) -> None:
        """Find all crossings from searched_to up to t_stop (or the look-ahead), rounded up to the grid."""
        a = self._searched_to
        if t_stop <= a:
            return
        b = math.ceil(max(t_stop, a + LOOKAHEAD_S) / GRID_S) * GRID_S
        k0 = math.floor(a / GRID_S) + 1
        k1 = math.floor(b / GRID_S)
        edges = np.concatenate([[a], np.arange(k0, k1 + 1) * GRID_S, self._disc.breakpoints(a, b)])
        edges = np.unique(edges[(edges >= a) & (edges <= b)])
        x_edge = self._x(edges)
        q = np.floor(x_edge)
        dq = np.diff(q).astype(np.int64)
        cells = np.nonzero(dq)[0]
        counts = np.abs(dq[cells])
        cell = np.repeat(cells, counts)
        step = np.concatenate([np.arange(c) for c in counts]) if len(counts) else np.empty(0, np.int64)
        up = dq[cell] > 0
        level = np.where(up, q[cell] + 1 + step, q[cell] - step).astype(np.int64)
        t = self._locate(level.astype(float), up, edges[cell], edges[cell + 1], x_edge[cell], x_edge[cell + 1])
        order = np.argsort(t, kind="stable")
        t, level = t[order], level[order]
        keep = (t >= 0.0) & (t > self._last_t)
        if self._pend_t.size:
            keep &= t > self._pend_t[-1]
        self._pend_t = np.concatenate([self._pend_t, t[keep]])
        self._pend_level = np.concatenate([self._pend_level, level[keep]])
        self._searched_to = b

    def _locate(self, lv, up, lo, hi, x_lo, x_hi) -> np.ndarray:
        """Instants where x(t) = lv inside the brackets [lo, hi]: safeguarded Newton from the secant."""
        t = lo + (lv - x_lo) / (x_hi - x_lo) * (hi - lo)
        for _ in range(NEWTON_STEPS):
            st = self._disc.at(t)
            x = (st.theta - self._delta) / QUARTER
            reached = np.where(up, x >= lv, x < lv)
            hi = np.where(reached, t, hi)
            lo = np.where(reached, lo, t)
            with np.errstate(divide="ignore", invalid="ignore"):
                t_new = t - (x - lv) * QUARTER / st.rate
            t = np.where((t_new >= lo) & (t_new <= hi), t_new, 0.5 * (lo + hi))
        return t

    def _pop(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        t, lv = self._pend_t[:n], self._pend_level[:n]
        self._pend_t, self._pend_level = self._pend_t[n:], self._pend_level[n:]
        if t.size:
            self._last_t = float(t[-1])
        return t, lv

    def next(self, n: int, t_limit: float) -> tuple[np.ndarray, np.ndarray]:
        """Up to n next crossing times (< t_limit) and their levels (multiples of pi/2)."""
        while self._pend_t.size < n and self._searched_to < t_limit:
            self._search(min(self._searched_to + 1.0, t_limit))
        m = int(np.searchsorted(self._pend_t[:n], t_limit, side="left"))
        return self._pop(m)

    def until(self, t_end: float) -> tuple[np.ndarray, np.ndarray]:
        """All next crossings with time < t_end."""
        self._search(t_end)
        return self._pop(int(np.searchsorted(self._pend_t, t_end, side="left")))

    def peek(self, t_limit: float) -> float:
        """Time of the next crossing before t_limit, or inf."""
        while self._pend_t.size == 0 and self._searched_to < t_limit:
            self._search(min(self._searched_to + 1.0, t_limit))
        return float(self._pend_t[0]) if self._pend_t.size and self._pend_t[0] < t_limit else math.inf

    def restart(self, t_s: float) -> None:
        """The reference disc's motion changed from t_s on: search again from there."""
        keep = self._pend_t < t_s
        self._pend_t, self._pend_level = self._pend_t[keep], self._pend_level[keep]
        self._searched_to = min(self._searched_to, t_s)
