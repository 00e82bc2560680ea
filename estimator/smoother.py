"""`smoother`: the rig's state-space model (estimator/statespace) over the whole record, forward
filter then Rauch-Tung-Striebel smoother, every estimate using every sample before and after it.

Offline: everything comes out of `finish()`. Self-tuned: the sensor noise comes from the data,
the motion's process noise (jerk and angular-jerk densities) from maximum likelihood on the
busiest `tune_span_s` of the record, at-rest stretches are found in the data and fix the
biases (with spin reversals, which the model explains by itself), so the body rate comes out
at every sample where they exist. See docs/estimators.md, "The state-space model".
"""
from __future__ import annotations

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
from .statespace.engine import (
    JERK_MIN,
    TUNE_ANGULAR_JERK_FACTOR,
    FilterState,
    Model,
    busiest_span,
    model_noise_variance,
    run_backward,
    run_forward,
    tune,
)
from .statespace.output import consistency_ratio, inconsistent, interpolate, local_level, make_estimates
from .statespace.params import StateSpaceParams
from .statespace.rest import rest_blocks

BASELINE_S = 1.0
"""The consistency test compares with the median fit over +-this many seconds."""
"""Noise variance of a disc with too few samples to estimate it."""


@dataclass(frozen=True)
class SmootherParams(StateSpaceParams):
    tune_span_s: float = param(
        8.0, "the maximum-likelihood tuning runs on the busiest stretch of this length", gt=0)
    iterate: bool = param(
        True, "a second pass linearised about the first pass's smoothed states (the body rate's "
              "second-order terms wherever the first pass knew the rate), the jerk tuned again there")


class SmootherEstimator(Estimator):
    name = "smoother"
    params: SmootherParams

    def __init__(self, rig: RigInfo, params: SmootherParams):
        self.rig = rig
        self.params = params
        self._gap_s = params.gap_s(rig)
        self._stream = BlockStream(rig.radius_m, params.saturation_level_m_s2(rig), params.block_s, self._gap_s)
        self._parts: list[Blocks] = []
        self.tuning: dict[str, float] = {}

    def update(self, batch: SampleBatch) -> Estimates:
        self._parts.append(self._stream.push(batch))
        return Estimates.empty()

    def finish(self) -> Estimates:
        self._parts.append(self._stream.flush())
        blocks = Blocks.concat(self._parts)
        self._parts = []
        if len(blocks) < 2:
            return Estimates.empty()
        return self._smooth(blocks)

    def _smooth(self, blocks: Blocks) -> Estimates:
        p, rig = self.params, self.rig
        if p.noise_var_m2_s4 is not None:
            var = np.full(3, p.noise_var_m2_s4)
        else:
            var = model_noise_variance(blocks)
        rest = (rest_blocks(blocks, var, p.rest_window_s, p.rest_vibration_m_s2) if p.rest
                else np.zeros(len(blocks), bool))
        span = busiest_span(blocks.t_s, rest, p.tune_span_s)
        jerk = p.jerk_density or tune(rig, p, var, blocks.sub(span), rest[span],
                                      angular_jerk_factor=TUNE_ANGULAR_JERK_FACTOR, from_pinned=True)
        model = Model.build(rig, p, var, jerk, p.angular_jerk_density)
        f = run_forward(model, blocks, rest, FilterState.start(model))
        x_s, p_s = run_backward(model, blocks.t_s, f.x, f.p)
        # iterated: again, linearised about the smoothed states, with the second-order rate terms
        # wherever the first pass knew the rate (before a reversal too, not only after it); the
        # jerk tuned again with them (without them, the unmodelled terms pass for motion)
        if p.iterate:
            if p.jerk_density is None:
                jerk = tune(rig, p, var, blocks.sub(span), rest[span], xatol=0.2, maxiter=10,
                            about=(x_s[span], p_s[span]), bounds=(max(JERK_MIN, jerk / 100.0), jerk * 1.5),
                            angular_jerk_factor=TUNE_ANGULAR_JERK_FACTOR)
                model = Model.build(rig, p, var, jerk, p.angular_jerk_density)
            f = run_forward(model, blocks, rest, FilterState.start(model), about=(x_s, p_s))
            x_s, p_s = run_backward(model, blocks.t_s, f.x, f.p)
        grid = OutputGrid(p.rate_hz)
        t_out = grid.take(float(blocks.t_s[0]), float(blocks.t_s[-1]))
        xt, std, k = interpolate(blocks.t_s, x_s, p_s, t_out, model.inv_tau_om)
        ratio, samples = consistency_ratio(f.nis, blocks.count, blocks.t_s, t_out, p.consistency_window_s)
        baseline = local_level(ratio, max(1, round(BASELINE_S * p.rate_hz)))
        bad = inconsistent(ratio, samples, baseline, p.consistency_factor)
        est = make_estimates(t_out, xt, std, k, blocks.t_s, blocks.gap_before, blocks.saturated, blocks.count,
                             blocks.rate_rad_s, blocks.rate_dot_rad_s2, model.radius, bad, p, self._gap_s, model.var)
        self.tuning = {"noise_var_m2_s4": [float(v) for v in var], "jerk_density": jerk,
                       "rest_fraction": float(rest.mean())}
        if len(est) and not np.isfinite(est.omega_rad_s).any():
            self.notices.append(
                "no rate: no at-rest stretch (>= %g s) and no spin reversal fixed the biases in this log; "
                "record one, or spin-reverse the discs (rig acquire --reversal-period)" % p.rest_window_s)
        return est


SPEC = MethodSpec(
    name="smoother", estimator=SmootherEstimator, params=SmootherParams,
    summary="the rig's state-space model (specific force, body rate, biases; the readings' exact "
            "kinematics) over the whole record, filter then RTS smoother, self-tuned; offline",
    style=ChartStyle("*", "tab:red"), causal=False)
