"""Running one configuration over a simulated scene: timed (CPU time, single thread), and with
the time each estimate became available (the last sample fed before the update that returned it)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from estimator import Estimates

from .configs import Config
from .scenes import SimRun

CHUNK_ROWS = 65536
"""Batch size of timed runs (that of `rig reprocess`)."""


@dataclass(frozen=True)
class Output:
    estimates: Estimates
    available_s: np.ndarray
    """(M,) time of the last sample fed when each estimate was returned (inf: only at finish())."""


def _batches(cfg: Config, run: SimRun):
    return run.fixed_samples if cfg.uses_fixed else run.samples


def run_config(cfg: Config, run: SimRun, *, chunk_rows: int = CHUNK_ROWS) -> Output:
    """All estimates of one pass over the run, fed in chunks of chunk_rows."""
    return run_scheduled(cfg, run, [(-math.inf, chunk_rows)])


def run_scheduled(cfg: Config, run: SimRun, schedule: list[tuple[float, int]]) -> Output:
    """Like run_config, but fed in chunks whose size follows `schedule`: from each (t_s, rows) on,
    `rows` at a time (small chunks where the availability times matter, e.g. after a step)."""
    batch = _batches(cfg, run)
    starts = np.searchsorted(batch.t_s, [t for t, _ in schedule])
    ends = list(starts[1:]) + [len(batch)]
    edges = [np.arange(0, starts[0], CHUNK_ROWS)] + [np.arange(a, b, rows) for a, b, (_, rows) in
                                                      zip(starts, ends, schedule)]
    edges = np.unique(np.concatenate(edges + [[len(batch)]])).astype(int)
    est = cfg.make(run.rig)
    parts, avail = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        e = est.update(batch.slice(a, b))
        parts.append(e)
        avail.append(np.full(len(e), batch.t_s[b - 1]))
    e = est.finish()
    parts.append(e)
    avail.append(np.full(len(e), np.inf))
    return Output(Estimates.concat(parts), np.concatenate(avail))


def throughput_samples_per_s(cfg: Config, run: SimRun, repeats: int) -> float:
    """Median over `repeats` passes of samples / CPU second (process time, one thread)."""
    n = len(run.samples)
    rates = []
    for _ in range(repeats):
        cpu0 = time.process_time()
        run_config(cfg, run)
        rates.append(n / max(time.process_time() - cpu0, 1e-9))
    return float(np.median(rates))


def yardstick_rows_per_s(repeats: int, n_rows: int = 1 << 20) -> float:
    """A machine baseline measured the same way: rows per CPU second of drawing three standard
    normals a row (numpy), median of `repeats`; throughputs divided by it compare across machines."""
    rng = np.random.default_rng(0)
    rates = []
    for _ in range(repeats):
        cpu0 = time.process_time()
        for _ in range(0, n_rows, CHUNK_ROWS):
            rng.standard_normal((CHUNK_ROWS, 3))
        rates.append(n_rows / max(time.process_time() - cpu0, 1e-9))
    return float(np.median(rates))


def warm_up(cfg: Config, run: SimRun) -> None:
    """Compile (or load from cache) the method's kernels before anything is timed."""
    run_config(cfg, run.keep_rows(np.arange(len(run.samples)) < min(len(run.samples), 20000)), chunk_rows=4096)
