"""Per-sample features of quarter-turn sampling: the signed unwrapped angle `phi` of each disc
and a running count of gaps, computed with state carried from batch to batch."""
from __future__ import annotations

import numba
import numpy as np

from rigcore.batch import SampleBatch

from .rowstep import STEP_OK, angle_step, step_kind


@numba.njit(cache=True, nogil=True)
def _features(t, seq, angle, max_gap_s, state_f, state_i, phi, gapc):
    """Fill phi (3, n) and gapc (n,) for new rows, continuing from the carried state.

    state_f = [t_prev, theta_prev x3, phi_prev x3]; state_i = [started, seq_prev, gaps].
    gapc[i] counts gaps up to and including the step (i-1 -> i).
    """
    started = state_i[0]
    g = state_i[2]
    for i in range(t.shape[0]):
        if started and step_kind(seq[i] - state_i[1], t[i] - state_f[0], max_gap_s) != STEP_OK:
            g += 1
        gapc[i] = g
        for d in range(3):
            th = angle[i, d]
            state_f[4 + d] = state_f[4 + d] + angle_step(th, state_f[1 + d]) if started else th
            state_f[1 + d] = th
            phi[d, i] = state_f[4 + d]
        started = 1
        state_f[0] = t[i]
        state_i[1] = seq[i]
    state_i[0] = started
    state_i[2] = g


class FeatureStream:
    """phi and the gap count of each new batch, continuing from the previous one."""

    def __init__(self, max_gap_s: float):
        self._gap = max_gap_s
        self._sf = np.zeros(7)
        self._si = np.zeros(3, np.int64)

    def compute(self, batch: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        """(phi (3, n), gapc (n,)) for the batch's rows."""
        n = len(batch)
        phi, gapc = np.empty((3, n)), np.empty(n, np.int64)
        _features(np.ascontiguousarray(batch.t_s, np.float64), np.ascontiguousarray(batch.seq, np.int64),
                  np.ascontiguousarray(batch.angle_rad, np.float64), self._gap, self._sf, self._si, phi, gapc)
        return phi, gapc
