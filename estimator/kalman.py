"""`kalman`: the rig's state-space model (estimator/statespace) run live, as a fixed-lag smoother.

The forward filter steps once per block as the samples arrive; each estimate at an instant t
comes once the blocks up to t + `lag_s` are in, from a Rauch-Tung-Striebel pass back from the
last of them (lag 0: the filtered state carried forward to t, causal). So it uses exactly the
samples up to t + lag, whatever the chunking. The sensor noise comes from the first
`noise_warmup_s` of data (or `noise_var_m2_s4`), the jerk density from maximum likelihood on the
first `tune_span_s` (so the first estimates come after that warm-up) and again on the latest
`tune_span_s` every `retune_s`; at-rest stretches are found as they end their first
`rest_window_s`, and spin reversals fix the biases by themselves. A disc's block that fits far
worse than usual (a step, a shock) is taken with its noise scaled to fit (`robust_factor`), so
it does not move the biases more than a usual block. Every new block is filtered when it closes
and each estimate goes out as soon as its blocks are in.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

from .base import Estimator
from .estimates import Estimates
from .grid import OutputGrid
from .params import param
from .spec import ChartStyle, MethodSpec
from .statespace.blockstats import Blocks, BlockStream
from .statespace.engine import JERK_DEFAULT, FilterState, Model, model_noise_variance, run_forward, tune
from .statespace.output import consistency_ratio, hermite, inconsistent, make_estimates
from .statespace.params import StateSpaceParams
from .statespace.passes import fixed_lag
from .statespace.rest import constant_fit_stats, window_test

BASELINE_S = 2.0
"""The consistency test compares with the fit's typical level over about this long before."""
MAX_STEP_BLOCKS = 256
"""A long input is filtered and emitted this many blocks at a time, so the history stays short."""
CHECK_BLOCKS = 16
"""The filter checks whether to retune every this many blocks (counted from the first)."""
RETUNE_MISFIT = 3.0
"""A step whose readings fit this many times worse than just after the last tuning retunes."""


@dataclass(frozen=True)
class KalmanParams(StateSpaceParams):
    lag_s: float = param(
        0.03, "each estimate uses the samples up to this long after its instant (fixed-lag smoothing; "
              "0: the filter alone, causal)", ge=0, le=10)
    noise_warmup_s: float = param(
        1.0, "the noise variance is estimated from this much data before the first estimate (unless "
             "noise_var_m2_s4 is given)", gt=0)
    tune_span_s: float = param(
        3.0, "the jerk density is tuned by maximum likelihood on the first this many seconds before the "
             "first estimate, then again on the latest this many seconds every retune_s (unless "
             "jerk_density is given)", gt=0)
    retune_s: float = param(30.0, "how often the jerk density is tuned again (0: never)", ge=0)
    robust_factor: float = param(
        3.0, "a disc's block that fits this many times worse than its typical level (and the chi-square "
             "bound) is taken with its noise scaled to fit, so a step or shock moves the biases no more than "
             "a usual block (0: off)", ge=0)


class _History:
    """The filtered blocks still needed: their times, states, covariances and block data."""

    FIELDS = ("t_s", "x", "p", "nis", "count", "saturated", "gap_before", "rate_rad_s", "rate_dot_rad_s2",
              "rest_stats")

    def __init__(self):
        self.t_s = np.empty(0)
        self.x = np.empty((0, 18))
        self.p = np.empty((0, 18, 18))
        self.nis = np.empty((0, 3))
        self.count = np.empty((0, 3), np.int64)
        self.saturated = np.empty((0, 3), np.int64)
        self.gap_before = np.empty(0, bool)
        self.rate_rad_s = np.empty((0, 3))
        self.rate_dot_rad_s2 = np.empty((0, 3))
        self.rest_stats = np.empty((0, 3, 22))

    def append(self, **parts) -> None:
        for name in self.FIELDS:
            setattr(self, name, np.concatenate([getattr(self, name), parts[name]]))

    def drop_before(self, k: int) -> None:
        if k > 0:
            for name in self.FIELDS:
                setattr(self, name, getattr(self, name)[k:])


class KalmanEstimator(Estimator):
    name = "kalman"
    params: KalmanParams

    def __init__(self, rig: RigInfo, params: KalmanParams):
        self.rig = rig
        self.params = params
        self._gap_s = params.gap_s(rig)
        self._stream = BlockStream(rig.radius_m, params.saturation_level_m_s2(rig), params.block_s, self._gap_s)
        self._grid = OutputGrid(params.rate_hz)
        self._pending: list[Blocks] = []
        self._model: Model | None = None
        self._state: FilterState | None = None
        self._hist = _History()
        self._level = math.nan
        self._any_rate = False
        self._t_first: float | None = None
        self._next_tune_s = math.inf
        self._count = 0
        self._tuned_at = -math.inf
        self._misfit_tuned = math.inf
        self._recent: deque[tuple[Blocks, np.ndarray]] = deque()
        self.tuning: dict[str, float] = {}

    @property
    def model(self) -> Model | None:
        """The model once the noise is known (None during the warm-up)."""
        return self._model

    def update(self, batch: SampleBatch) -> Estimates:
        if len(batch) and self._t_first is None:
            self._t_first = float(batch.t_s[0])
        return self._advance(self._stream.push(batch), final=False)

    def finish(self) -> Estimates:
        est = self._advance(self._stream.flush(), final=True)
        if not self._any_rate and self._t_first is not None:
            self.notices.append(
                "no rate: no at-rest stretch (>= %g s) and no spin reversal fixed the biases in this run; "
                "record one, or spin-reverse the discs (rig acquire --reversal-period)" % self.params.rest_window_s)
        return est

    # --- the pipeline --------------------------------------------------------------------
    def _advance(self, blocks: Blocks, final: bool) -> Estimates:
        if len(blocks):
            self._pending.append(blocks)
        if self._model is None and not self._start(final):
            return Estimates.empty()
        if not final and not self._pending:  # every new block is filtered and emitted at once
            return Estimates.empty()
        blocks = Blocks.concat(self._pending) if self._pending else Blocks(0)
        self._pending = []
        parts = []
        for start in range(0, max(len(blocks), 1), MAX_STEP_BLOCKS):  # keeps the history short
            last = start + MAX_STEP_BLOCKS >= len(blocks)
            self._filter(blocks.sub(slice(start, start + MAX_STEP_BLOCKS)))
            parts.append(self._emit(final and last, self._stream.open_t_s if last else -np.inf))
        return Estimates.concat(parts)

    def _start(self, final: bool) -> bool:
        """Build the model once the warm-up's blocks are in (or at the end of a short stream): the
        noise from the first noise_warmup_s, the jerk density from the first tune_span_s."""
        p = self.params
        if not self._pending:
            return False
        warm = Blocks.concat(self._pending)
        need = max(p.noise_warmup_s if p.noise_var_m2_s4 is None else 0.0,
                   p.tune_span_s if p.jerk_density is None else 0.0)
        if warm.t_s[-1] - warm.t_s[0] < need and not final:
            return False
        t0 = warm.t_s[0]
        if p.noise_var_m2_s4 is not None:
            var = np.full(3, p.noise_var_m2_s4)
        else:  # the blocks of the first noise_warmup_s exactly, however the stream was chunked
            var = model_noise_variance(warm.sub(slice(0, int(np.searchsorted(warm.t_s, t0 + p.noise_warmup_s)))))
        self._model = Model.build(self.rig, p, var, p.jerk_density or JERK_DEFAULT, p.angular_jerk_density)
        self._state = FilterState.start(self._model)
        if p.jerk_density is None:
            first = warm.sub(slice(0, int(np.searchsorted(warm.t_s, t0 + p.tune_span_s))))
            self._retune(first, self._rest(first, constant_fit_stats(first)))
            self._next_tune_s = t0 + p.tune_span_s + p.retune_s if p.retune_s > 0 else math.inf
        return True

    def _filter(self, blocks: Blocks) -> None:
        """Filter new blocks in steps of CHECK_BLOCKS (counted from the stream's first block); after
        a step, tune the jerk density again on the latest tune_span_s when a retuning is due
        (every retune_s) or when the model fits the readings markedly worse than when it was last
        tuned (the motion changed). The state carries over."""
        while len(blocks):
            n = CHECK_BLOCKS - self._count % CHECK_BLOCKS
            step = blocks.sub(slice(0, n))
            blocks = blocks.sub(slice(n, len(blocks)))
            misfit = self._filter_part(step)
            self._count += len(step)
            if not math.isfinite(self._next_tune_s) or self._count % CHECK_BLOCKS:
                continue
            t = float(step.t_s[-1])
            worse = misfit > RETUNE_MISFIT * self._misfit_tuned and t - self._tuned_at >= 0.5 * self.params.tune_span_s
            if t >= self._next_tune_s or worse:
                recent = Blocks.concat([b for b, _ in self._recent])
                self._retune(recent, np.concatenate([r for _, r in self._recent]))
                self._next_tune_s = t + self.params.retune_s
                self._misfit_tuned = math.inf  # set by the next step

    def _retune(self, blocks: Blocks, rest: np.ndarray) -> None:
        p = self.params
        jerk = tune(self.rig, p, self._model.var, blocks, rest, xatol=0.2, maxiter=10)
        self._model = Model.build(self.rig, p, self._model.var, jerk, p.angular_jerk_density)
        self._tuned_at = float(blocks.t_s[-1]) if len(blocks) else -math.inf
        self.tuning = {"jerk_density": jerk, "tuned_at_s": self._tuned_at,
                       "retunings": self.tuning.get("retunings", -1) + 1}

    def _filter_part(self, blocks: Blocks) -> float:
        """Filter blocks; returns their misfit (normalised innovations per sample)."""
        if len(blocks) == 0:
            return 1.0
        h = self._hist
        stats = constant_fit_stats(blocks)
        rest = self._rest(blocks, stats) if self.params.rest else np.zeros(len(blocks), bool)
        if math.isfinite(self._next_tune_s):  # the latest tune_span_s, for the next retuning
            self._recent.append((blocks, rest))
            while len(self._recent) > 1 and self._recent[1][0].t_s[0] <= blocks.t_s[-1] - self.params.tune_span_s:
                self._recent.popleft()
        f = run_forward(self._model, blocks, rest, self._state, robust=self.params.robust_factor)
        used = np.isfinite(f.nis)
        misfit = float(np.nansum(f.nis) / max(1, blocks.count[used].sum()))
        if not math.isfinite(self._misfit_tuned):
            self._misfit_tuned = max(misfit, 1.0)
        h.append(t_s=blocks.t_s, x=f.x, p=f.p, nis=f.nis, count=blocks.count, saturated=blocks.saturated,
                 gap_before=blocks.gap_before, rate_rad_s=blocks.rate_rad_s,
                 rate_dot_rad_s2=blocks.rate_dot_rad_s2, rest_stats=stats)
        return misfit

    def _rest(self, blocks: Blocks, stats: np.ndarray) -> np.ndarray:
        """At rest: the window of rest_window_s ending at each new block passes the rest test."""
        h, p = self._hist, self.params
        t = np.concatenate([h.t_s, blocks.t_s])
        s = np.concatenate([h.rest_stats, stats])
        gaps = np.cumsum(np.concatenate([h.gap_before, blocks.gap_before]))
        csum = np.concatenate([np.zeros((1,) + s.shape[1:]), np.cumsum(s, axis=0)])
        new = np.arange(len(h.t_s), len(t))
        starts = np.searchsorted(t, t[new] - p.rest_window_s, side="right")
        full = (t[new] - t[np.maximum(starts - 1, 0)] >= p.rest_window_s) & (starts > 0)
        out = np.zeros(len(new), bool)
        if full.any():
            sums = csum[new[full] + 1] - csum[starts[full]]
            same = gaps[new[full]] == gaps[starts[full]]
            out[full] = window_test(sums, self._model.var, p.rest_vibration_m_s2) & same
        return out

    def _emit(self, final: bool, next_t_s: float) -> Estimates:
        """The estimates whose blocks (those up to t + lag_s) are all in: every block before
        next_t_s (the open block's time) is filtered, and none to come is earlier than it."""
        h, p, model = self._hist, self.params, self._model
        if len(h.t_s) == 0:
            return Estimates.empty()
        ahead_of = max(h.t_s[-1], next_t_s - 1e-9) if math.isfinite(next_t_s) else h.t_s[-1]
        limit = h.t_s[-1] if final else ahead_of - p.lag_s - 1e-9
        t = self._grid.take(float(h.t_s[0]), float(limit)) if limit >= h.t_s[0] else np.empty(0)
        t = t[t >= h.t_s[0]]
        if len(t) == 0:
            return Estimates.empty()
        last = len(h.t_s) - 1
        j = np.minimum(np.searchsorted(h.t_s, t + p.lag_s, side="right") - 1, last)
        k = np.clip(np.searchsorted(h.t_s, t, side="right") - 1, 0, last)
        k1 = np.where(j > k, k + 1, k)
        m = len(t)
        xk, xk1, pk, pk1 = np.empty((m, 18)), np.empty((m, 18)), np.empty((m, 18)), np.empty((m, 18))
        fixed_lag(h.t_s, h.x, h.p, j, k, t, model.tau_v, model.tau_d, model.q_v, model.q_d, xk, xk1, pk, pk1)
        ahead = j <= k  # predicted to t already
        xt, std = hermite(np.where(ahead, t, h.t_s[k]), np.where(ahead, t, h.t_s[k1]), xk, xk1, pk, pk1, t,
                          model.inv_tau_om)
        # converged or not is what the blocks have told the filter, not how far the model's
        # process noise spreads a prediction past the last block (at a high jerk density, an
        # estimate 4 ms ahead of it would fail the accel std limit)
        std[ahead] = np.sqrt(np.maximum(np.diagonal(h.p[j[ahead]], axis1=1, axis2=2), 0.0))
        ratio, samples = consistency_ratio(h.nis, h.count, h.t_s, t, p.consistency_window_s, last=j)
        bad = inconsistent(ratio, samples, self._baselines(ratio), p.consistency_factor)
        est = make_estimates(t, xt, std, k, h.t_s, h.gap_before, h.saturated, h.count, h.rate_rad_s,
                             h.rate_dot_rad_s2, model.radius, bad, p, self._gap_s, model.var, k1=k1)
        self._any_rate = self._any_rate or bool(np.isfinite(est.omega_rad_s).any())
        keep_from = t[-1] - max(p.consistency_window_s, p.rest_window_s) - 2 * p.block_s
        h.drop_before(int(np.searchsorted(h.t_s, keep_from)) - 1)
        return est

    def _baselines(self, ratio: np.ndarray) -> np.ndarray:
        """Each estimate's typical fit level: a geometric moving average, over about BASELINE_S,
        of the finite ratios before it (its own where there is none yet)."""
        fin = np.isfinite(ratio) & (ratio > 0)
        log_r = np.log(np.where(fin, ratio, 1.0))
        a = 1.0 / (BASELINE_S * self.params.rate_hz)
        out = np.empty(len(ratio))
        level = self._level
        for i in range(len(ratio)):  # a few estimates per call
            out[i] = math.exp(level) if math.isfinite(level) else (ratio[i] if fin[i] else 1.0)
            if fin[i]:
                level = log_r[i] if not math.isfinite(level) else level + a * (log_r[i] - level)
        self._level = level
        return out


SPEC = MethodSpec(
    name="kalman", estimator=KalmanEstimator, params=KalmanParams,
    summary="the rig's state-space model (as smoother) run live: forward filter with fixed-lag smoothing "
            "(lag_s), every sample, the readings' exact kinematics",
    style=ChartStyle("^", "tab:green"))
