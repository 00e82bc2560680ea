"""The model's numbers for one rig and tuning, and the passes over blocks that both state-space
methods use: the noise estimate, the forward filter with its carried state, the RTS smoother
and the maximum-likelihood tuning of the motion's process noise."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

from .blockstats import Blocks, holding_rate
from .layout import NB, NX, OM
from .params import StateSpaceParams
from .passes import QUADRATIC_RATE_VAR, backward_all, forward
from .rest import constant_fit, constant_fit_stats

JERK_DEFAULT = 300.0
"""Jerk density (m/s^3/sqrt(Hz)) of a filter not tuned on its record: maximum likelihood on
flights and the real record gives 300-700 (docs/estimators.md)."""
DRIFT_TIME_CONSTANT_S = 100.0
BIAS_TIME_CONSTANT_S = 1000.0
SPARSE_GROUP = 24
"""Samples per group of the noise estimate of slowly sampled data."""
NOISE_BLOCKS = 2000
"""The noise variance comes from about this many blocks spread over the record."""
JERK_MIN, JERK_MAX = 0.01, 1e5
"""The range the tuning searches."""
TUNE_ANGULAR_JERK_FACTOR = 4.0
"""While the smoother tunes its jerk density, the body rate may change this much faster than the
model's angular jerk density says: a rate that changes faster than the model allows (gusts)
otherwise passes for jerk of the force (the shipped quadcopter scene: 520 instead of about 30,
0.26 m/s^2 RMS instead of 0.04). The flights and the real record tune the same either way. The
live filter, which tunes on its first 3 s, does not: there it lowered the jerk until the rate on
the rate-step scenes was 0.08 rad/s RMS instead of 0.004."""
TUNE_FULL_MODEL_FRACTION = 0.25
"""The tuning counts only the blocks from the first whose measurement had the second-order rate
terms (the rate pinned down, `passes.QUADRATIC_RATE_VAR`) on, where they are at least this
fraction of its stretch. Before the rate is first pinned (by a spin reversal or rest), the
readings miss r Omega^2 and, on lever arms, |c| Omega^2 (0.45 m/s^2 at 5 cm and 3 rad/s), and
the likelihood would take that misfit for jerk (the lever-arm test's scene: 1100 at the first
tuning and 370 after the second instead of 0.5 and 0.36, and 0.02 m/s^2 in band instead of
0.002). Without them (no rest, no reversal) all count. The live filter does not do this: its
tunings, each from a fresh state on its latest 3 s, would count little of the real record's
motion (0.61/0.44/0.56 x quarter-turn in band there instead of 0.50/0.26/0.33)."""
REST_RATE_VAR = 1e-4
"""Per-block variance of the at-rest Omega = 0 measurement ((0.01 rad/s)^2: about 0.001 rad/s
over a second of blocks, well above the Earth's rate)."""
REST_ACCEL_VAR = 1e-2
INITIAL_STD = np.array([10.0] * 3 + [10.0] * 3 + [3.0] * 3 + [10.0] * 3 + [1.0] * 3 + [0.01] * 3)
"""Prior standard deviation of f, fdot, Omega, alpha, b, bdot before the first block."""


@dataclass
class Model:
    """The arrays the compiled passes take, for one rig, noise and tuning."""

    radius: np.ndarray
    centre: np.ndarray
    var: np.ndarray
    tau_v: np.ndarray
    tau_d: np.ndarray
    q_v: np.ndarray
    q_d: np.ndarray
    inv_tau_om: float
    half_block_s: float
    jerk: float
    angular_jerk: float

    @staticmethod
    def build(rig: RigInfo, p: StateSpaceParams, var: np.ndarray, jerk: float, angular_jerk: float) -> "Model":
        tau_om = p.rate_time_constant_s
        return Model(
            radius=np.ascontiguousarray(rig.radius_m, np.float64),
            centre=np.ascontiguousarray(rig.centre_m, np.float64).reshape(3, 3),
            var=np.ascontiguousarray(var, np.float64),
            tau_v=np.array([0.0] * 3 + [tau_om] * 3 + [BIAS_TIME_CONSTANT_S] * 3),
            tau_d=np.array([0.0] * 3 + [tau_om] * 3 + [DRIFT_TIME_CONSTANT_S] * 3),
            q_v=np.array([0.0] * 6 + [p.bias_walk] * 3),
            q_d=np.array([jerk] * 3 + [angular_jerk] * 3 + [p.drift_walk] * 3),
            inv_tau_om=1.0 / tau_om, half_block_s=0.5 * p.block_s, jerk=jerk, angular_jerk=angular_jerk)

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(NX)
        x[2] = STANDARD_GRAVITY_M_S2
        return x, np.diag(INITIAL_STD ** 2)


@dataclass
class FilterState:
    """What the forward filter carries from block to block."""

    x: np.ndarray
    p: np.ndarray
    carry: np.ndarray

    @staticmethod
    def start(model: Model) -> "FilterState":
        x, p = model.initial()
        return FilterState(x, p, np.zeros(6))

    def copy(self) -> "FilterState":
        return FilterState(self.x.copy(), self.p.copy(), self.carry.copy())


@dataclass
class Filtered:
    """The forward pass over K blocks: filtered states and covariances after each block, each
    disc's normalised innovation (NaN where unused), the total log-likelihood and each block's,
    and where the measurement had its second-order rate terms (`passes.forward`)."""

    x: np.ndarray
    p: np.ndarray
    nis: np.ndarray
    loglik: float
    block_loglik: np.ndarray
    full_model: np.ndarray


def run_forward(model: Model, blocks: Blocks, rest: np.ndarray, state: FilterState,
                about: tuple[np.ndarray, np.ndarray] | None = None, robust: float = 0.0) -> Filtered:
    """Filter the blocks in order, continuing from `state` (updated in place); with `about`
    (smoothed states and covariances of an earlier pass over the same blocks), linearised about
    those states (an iterated smoother's second pass); robust > 0 down-weights blocks that fit
    far worse than usual (see `passes.forward`)."""
    k = len(blocks)
    out_x, out_p = np.empty((k, NX)), np.empty((k, NX, NX))
    nis, ll, full = np.empty((k, 3)), np.empty(k), np.zeros(k, np.bool_)
    if about is None:
        x_lin, pinned = out_x, np.zeros(k, np.bool_)
    else:
        x_lin = np.ascontiguousarray(about[0])
        rate_var = np.diagonal(about[1], axis1=1, axis2=2)[:, OM:OM + 3]
        pinned = np.ascontiguousarray(rate_var.max(axis=1) < QUADRATIC_RATE_VAR)
    total = forward(blocks.t_s, blocks.gram, blocks.proj, blocks.syy, blocks.count, blocks.rate_rad_s,
                    blocks.rate_dot_rad_s2, np.ascontiguousarray(rest, np.bool_), model.half_block_s, model.radius,
                    model.centre, model.var, model.tau_v, model.tau_d, model.q_v, model.q_d, model.inv_tau_om,
                    REST_RATE_VAR, REST_ACCEL_VAR, state.x, state.p, state.carry, x_lin, about is not None, pinned,
                    robust, out_x, out_p, nis, ll, full)
    return Filtered(out_x, out_p, nis, float(total), ll, full)


def run_backward(model: Model, t_s: np.ndarray, x_f: np.ndarray, p_f: np.ndarray,
                 x_last: np.ndarray | None = None, p_last: np.ndarray | None = None):
    """RTS over blocks (x_s, P_s); the last block's smoothed state is its filtered one, or
    x_last, p_last when given (a fixed-lag pass that ends inside the record)."""
    x_s, p_s = np.empty_like(x_f), np.empty_like(p_f)
    if len(t_s) == 0:
        return x_s, p_s
    x_s[-1] = x_f[-1] if x_last is None else x_last
    p_s[-1] = p_f[-1] if p_last is None else p_last
    backward_all(np.ascontiguousarray(t_s), x_f, p_f, model.tau_v, model.tau_d, model.q_v, model.q_d, x_s, p_s)
    return x_s, p_s


NOISE_FALLBACK_M2_S4 = 1e-4
"""Noise variance per sample of a disc with too few samples to estimate it."""
NOISE_FLOOR_M2_S4 = 1e-8
"""No accelerometer is quieter than 1e-4 m/s^2 per sample; a noise-free simulation would make
the filter numerically singular."""


def model_noise_variance(blocks: Blocks) -> np.ndarray:
    """(3,) the noise variance per sample the model uses: `noise_variance`, NOISE_FALLBACK_M2_S4
    for a disc it cannot estimate, at least NOISE_FLOOR_M2_S4."""
    var = noise_variance(blocks)
    return np.maximum(np.where(np.isfinite(var), var, NOISE_FALLBACK_M2_S4), NOISE_FLOOR_M2_S4)


def noise_variance(blocks: Blocks) -> np.ndarray:
    """(3,) each disc's white-noise variance per sample: the median over blocks of the residual
    variance of an unconstrained fit of the block basis, with its effective degrees of freedom
    (the basis is nearly degenerate over a short arc). NaN for a disc with too few samples."""
    n = blocks.count
    ok = n >= 2 * NB
    ok[np.arange(len(n)) % max(1, len(n) // NOISE_BLOCKS) != 0] = False  # an even sample is enough
    out = np.full(3, np.nan)
    for d in range(3):
        sel = ok[:, d]
        if not sel.any():
            out[d] = _sparse_noise_variance(blocks, d)
            continue
        g = blocks.gram[sel, d]
        v = blocks.proj[sel, d]
        lam, vec = np.linalg.eigh(g)
        eps = 1e-10 * lam[:, -1:]
        coef = np.einsum("kij,ki->kj", vec, v)  # projections on the eigenvectors
        fitted = np.sum(coef * coef / np.maximum(lam, eps) * (lam > eps), axis=1)
        used = np.sum(lam > eps, axis=1)
        resid = (blocks.syy[sel, d] - fitted) / np.maximum(n[sel, d] - used, 1)
        dof = float(np.median(n[sel, d] - used))
        # the median of a chi-square of dof degrees, over dof, is about (1 - 2 / (9 dof))^3
        out[d] = float(np.median(resid)) / (1.0 - 2.0 / (9.0 * dof)) ** 3
    return out


def _sparse_noise_variance(blocks: Blocks, d: int) -> float:
    """Disc d's noise variance where no block holds enough samples (slow, e.g. quarter-turn,
    sampling): the median residual variance of constant-state fits over groups of consecutive
    blocks of at least SPARSE_GROUP samples (an upper bound where the body moves within a group)."""
    stats = constant_fit_stats(blocks)[:, d:d + 1]
    n = stats[:, 0, 21]
    if n.sum() < 2 * SPARSE_GROUP:
        return math.nan
    group = np.floor(np.cumsum(n) / SPARSE_GROUP).astype(int)
    sums = np.zeros((group[-1] + 1,) + stats.shape[1:])
    np.add.at(sums, group, stats)
    _, resid, count = constant_fit(sums[:-1])  # the last group may be short
    good = count[:, 0] >= SPARSE_GROUP
    if not good.any():
        return math.nan
    return float(np.median(resid[good, 0] / (count[good, 0] - 5)))


def tune(rig: RigInfo, p: StateSpaceParams, var: np.ndarray, blocks: Blocks, rest: np.ndarray,
         xatol: float = 0.1, maxiter: int = 20, about: tuple[np.ndarray, np.ndarray] | None = None,
         bounds: tuple[float, float] | None = None, angular_jerk_factor: float = 1.0,
         from_pinned: bool = False) -> float:
    """The maximum-likelihood jerk density on `blocks` (a stretch of the record): a bounded
    scalar search over its logarithm (to within xatol, at most maxiter filter passes) on the
    innovations' log-likelihood of the forward filter (linearised about `about`, see
    `run_forward`), between `bounds` (default JERK_MIN, JERK_MAX). Only blocks where every disc
    holds its rate count: a spin-up or reversal fits the block's linear disc-rate model worst,
    and the tuning would take that misfit for motion. With `from_pinned`, only the blocks from the
    first one whose measurement had the second-order rate terms on count, where there are enough
    of them (see TUNE_FULL_MODEL_FRACTION).
    The body rate is given angular_jerk_factor times its angular jerk density meanwhile (see
    TUNE_ANGULAR_JERK_FACTOR)."""
    from scipy.optimize import minimize_scalar  # imported here: only the offline tuning needs it

    if len(blocks) < 10:
        return JERK_DEFAULT

    lo, hi = bounds or (JERK_MIN, JERK_MAX)

    def forward_at(jerk):
        model = Model.build(rig, p, var, jerk, angular_jerk_factor * p.angular_jerk_density)
        return run_forward(model, blocks, rest, FilterState.start(model), about)

    counted = holding_rate(blocks.rate_rad_s, blocks.rate_dot_rad_s2, p.rate_tolerance).all(axis=1)
    # with every disc holding its rate and no rest, nothing pins the rate: no pass needed to see that
    if from_pinned and (rest.any() or not counted.all()):
        try:
            pinned = np.logical_or.accumulate(forward_at(min(max(JERK_DEFAULT, lo), hi)).full_model)
        except ZeroDivisionError:
            pinned = np.zeros_like(counted)
        if (counted & pinned).sum() >= TUNE_FULL_MODEL_FRACTION * counted.sum():
            counted &= pinned

    def cost(z):
        try:
            f = forward_at(math.exp(z))
        except ZeroDivisionError:  # a tuning far off makes the filter singular: the worst cost
            return 1e300
        ll = float(np.sum(f.block_loglik[counted]))
        return -ll if math.isfinite(ll) else 1e300

    res = minimize_scalar(cost, bounds=(math.log(lo), math.log(hi)), method="bounded",
                          options={"xatol": xatol, "maxiter": maxiter})
    return math.exp(float(res.x))


def busiest_span(t_s: np.ndarray, rest: np.ndarray, span_s: float) -> slice:
    """The blocks of the stretch of about span_s seconds with the fewest at-rest blocks (the
    motion the tuning should fit; a mostly still record has only a little of it)."""
    k = len(t_s)
    if k == 0 or t_s[-1] - t_s[0] <= span_s:
        return slice(0, k)
    moving = np.concatenate([[0], np.cumsum(~rest)])
    ends = np.searchsorted(t_s, t_s + span_s)
    ok = ends < k
    best = int(np.argmax(np.where(ok, moving[np.minimum(ends, k)] - moving[:k], -1)))
    return slice(best, int(ends[best]))
