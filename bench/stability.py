"""Stability sweeps: each method's error and validity under each condition, the contract checks
on every estimate, and the failure boundary (where the error first exceeds twice its floor)."""
from __future__ import annotations

import functools
import math
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from cluster import Task, Where, connect, run_tasks, values
from estimator.flags import Invalid

from .conditions import Condition, conditions
from .configs import Config, bench_methods, config
from .metrics import crb_m2_s4, rms, scored
from .runner import run_config, warm_up
from .scenes import SimRun, StepTest, standard_step_test

SWEEP_SETUPS: dict[str, tuple[Config, object]] = {
    "quarter-turn": (config("quarter-turn"), "quarter-turn"),
    "strapdown": (config("strapdown", rate_hz=100.0), 4000.0),
}
"""Where a method's sweep setup is not its defaults at 4000 samples/s: quarter-turn on quarter-turn
triggered samples, strapdown averaged to 100 estimates/s like the windowed methods."""
SWEEP_METHODS: dict[str, tuple[Config, object]] = {
    s.name: SWEEP_SETUPS.get(s.name, (config(s.name), 4000.0)) for s in bench_methods()}
"""Every registered method -> (configuration, sampling it runs on)."""
FAIL_FACTOR = 2.0
AVAILABLE = 0.5
"""A method is counted as flagging a point when fewer than this fraction of its estimates are valid."""


@dataclass
class Point:
    """One method at one value of one condition."""

    condition: str
    value: float
    method: str
    label: str
    score: float = math.nan
    """The error the boundary is judged on: RMS error (m/s^2), or RMS / sqrt(CRB) if normalised."""
    rms_error_m_s2: float = math.nan
    rms_error_axes_m_s2: list = field(default_factory=list)
    valid_fraction: float = math.nan
    reasons: dict = field(default_factory=dict)
    """Flag name -> fraction of the estimates carrying it."""
    violations: list = field(default_factory=list)
    """Contract breaches: a valid estimate with NaN, a NaN without a reason, non-finite times."""
    crash: str = ""


def contract_violations(est) -> list[str]:
    """Breaches of the Estimates contract (docs/architecture.md) in one output."""
    out = []
    finite = np.isfinite(est.accel_m_s2)
    if np.any(est.valid & ~finite.all(axis=1)):
        out.append(f"{int(np.sum(est.valid & ~finite.all(axis=1)))} valid estimates with NaN")
    if np.any(~est.valid & finite.all(axis=1)):
        out.append(f"{int(np.sum(~est.valid & finite.all(axis=1)))} invalid estimates without NaN")
    unexplained = ~finite.all(axis=1) & (est.reason == 0)
    if np.any(unexplained):
        out.append(f"{int(unexplained.sum())} NaN estimates with reason 0")
    if np.any(np.isinf(est.accel_m_s2)):
        out.append("infinite acceleration")
    if not np.all(np.isfinite(est.t_s)):
        out.append(f"{int(np.sum(~np.isfinite(est.t_s)))} non-finite times")
    return out


def reason_fractions(est) -> dict:
    n = max(len(est), 1)
    return {f.name: float(np.sum((est.reason & int(f)) != 0) / n) for f in Invalid if np.any(est.reason & int(f))}


@functools.lru_cache(maxsize=2)
def _step(sampling) -> StepTest:
    return standard_step_test(sampling)


def group_delay(method: str) -> float:
    """One task: a sweep configuration's group delay on the step test of its sampling (kalman's CRB span)."""
    from .benchmark import latency

    cfg, sampling = SWEEP_METHODS[method]
    return latency(cfg, _step(sampling))[0]


_WARMED: set[str] = set()
"""The methods whose kernels this process has compiled (or loaded from numba's cache)."""


def sweep_value(name: str, quick: bool, value, methods: list[str], duration_s: float,
                delays: dict[str, float]) -> list[Point]:
    """One task: every method at one value of the condition `name`, on runs simulated here."""
    cond = next(c for c in conditions(quick) if c.name == name)
    runs, points = {}, []
    for method in methods:
        sampling = SWEEP_METHODS[method][1]
        if sampling not in runs:
            runs[sampling] = cond.run(value, sampling, duration_s)
        if method not in _WARMED:
            warm_up(SWEEP_METHODS[method][0], runs[sampling])
            _WARMED.add(method)
        points.append(evaluate(cond, value, method, runs[sampling], delays[method]))
    return points


def evaluate(cond: Condition, value, method: str, run: SimRun, delay_s: float) -> Point:
    cfg, _ = SWEEP_METHODS[method]
    p = Point(cond.name, float(value), method, cfg.label)
    try:
        est = run_config(cfg, run).estimates
    except Exception as exc:  # a crash is a finding of the sweep, reported, not raised
        p.crash = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return p
    err, p.valid_fraction = scored(est, run)
    p.rms_error_m_s2 = float(rms(err))
    p.rms_error_axes_m_s2 = [float(v) for v in rms(err, axis=0)]
    p.reasons = reason_fractions(est)
    p.violations = contract_violations(est)
    p.score = p.rms_error_m_s2
    if cond.normalised:
        crb = crb_m2_s4(cfg, run, delay_s)
        p.score = p.rms_error_m_s2 / math.sqrt(crb) if crb > 0 else math.nan
    return p


def run_sweeps(quick: bool = False, *, duration_s: float | None = None, methods=None, only=None,
               delays: dict[str, float] | None = None, progress: bool = True,
               where: Where = Where()) -> tuple[list[Point], dict[str, float]]:
    """Every condition, every value, every method; scenes of duration_s (default 4 s quick, 12 s).
    Returns the points (in that order) and each method's group delay (measured unless `delays`
    gives them). Each delay and each value of a condition is a task run where `where` says."""
    duration_s = duration_s or (4.0 if quick else 12.0)
    methods = list(methods or SWEEP_METHODS)
    conds = [c for c in conditions(quick) if only is None or c.name in only]
    n_tasks = sum(len(c.points) for c in conds) + (0 if delays else len(SWEEP_METHODS))
    with connect(where, n_tasks=n_tasks, what="the stability sweep") as pool:
        if not delays:
            tasks = [Task(f"group delay of {m}", group_delay, (m,)) for m in SWEEP_METHODS]
            delays = dict(zip(SWEEP_METHODS, values(run_tasks(pool, tasks, progress=progress, desc="group delays",
                                                              unit="method"))))
        tasks = [Task(f"{c.name}={value:g}", sweep_value, (c.name, quick, value, methods, duration_s, delays))
                 for c in conds for value in c.points]
        outcomes = run_tasks(pool, tasks, progress=progress, desc="stability", unit="value")
    return [p for points in values(outcomes) for p in points], delays


@dataclass(frozen=True)
class Boundary:
    """Where one method fails under one condition."""

    condition: str
    method: str
    floor: float
    """Score at the benign reference."""
    last_ok: float | None
    """Largest-severity value before the first failure (None: fails at the first value)."""
    fails_at: float | None
    """First value whose score exceeds FAIL_FACTOR x floor (None: not within the sweep)."""
    flagged_from: float | None
    """First value where fewer than AVAILABLE of the estimates are valid (None: never)."""
    unflagged_failures: tuple
    """Values past the boundary where most estimates are still valid with the score above the limit."""
    crashes: tuple
    violations: tuple


def boundary(cond: Condition, pts: list[Point]) -> Boundary:
    """pts: one method's points of `cond`, in the order of cond.points."""
    floor = pts[0].score
    limit = FAIL_FACTOR * floor
    fails_at = last_ok = flagged = None
    unflagged = []
    for prev, p in zip([None] + pts[:-1], pts):
        bad = not (p.score <= limit) and math.isfinite(p.score)
        if bad and fails_at is None:
            fails_at = p.value
            last_ok = prev.value if prev is not None else None
        if flagged is None and p.valid_fraction < AVAILABLE:
            flagged = p.value
        if bad and p.valid_fraction >= AVAILABLE:
            unflagged.append(p.value)
    return Boundary(cond.name, pts[0].method, floor, last_ok, fails_at, flagged, tuple(unflagged),
                    tuple((p.value, p.crash) for p in pts if p.crash),
                    tuple((p.value, v) for p in pts for v in p.violations))


def boundaries(points: list[Point], quick: bool = False) -> list[Boundary]:
    out = []
    for cond in conditions(quick):
        for method in SWEEP_METHODS:
            pts = [p for p in points if p.condition == cond.name and p.method == method]
            if pts:
                out.append(boundary(cond, pts))
    return out


def to_json(points: list[Point]) -> list[dict]:
    return [asdict(p) for p in points]
