"""Estimator speed on one core: offline throughput of every registered method on simulated 4 kHz
data (rows of 3 discs per second, fed in 65536-row chunks like `rig reprocess`), each against a
numpy pass of equal memory traffic timed in the same run (np.cumsum over the t, seq, angle and
accel arrays the estimators read), and live latency (batch arrival to estimates returned) of
every method that can run live, for 1 ms to 100 ms batches. CPU time, best of several runs;
prints the machine and its load. `scripts/bench_estimators [SECONDS_OF_DATA]`."""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.configs import bench_methods
from bench.machine import machine_info
from estimator import Inputs, MethodSpec, make_estimator
from mock_hw.model import Simulator, load_scene
from rigcore.batch import SampleBatch

from .args import positive_float

TARGET_ROWS_S = 20e6
CHUNK = 65536
ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"demod": ({"rate_hz": 25.0}, {"trend": False}, {"trend": False, "rate_hz": 25.0, "reversal": False})}
"""Parameter sets timed besides a method's defaults (the costs docs/estimators.md discusses)."""


@dataclass(frozen=True)
class Case:
    """One method with one parameter set, on the batch of the accelerometers it reads."""

    spec: MethodSpec
    batch: SampleBatch
    params: dict

    @property
    def label(self) -> str:
        return self.spec.name + (" " + " ".join(f"{k}={v}" for k, v in self.params.items()) if self.params else "")


def cases(data: SampleBatch, fixed: SampleBatch) -> list[Case]:
    """Every registered method with its defaults (and its VARIANTS), disc methods first."""
    out = []
    for spec in bench_methods():
        batch = fixed if spec.inputs is Inputs.FIXED else data
        out += [Case(spec, batch, params) for params in ({}, *VARIANTS.get(spec.name, ()))]
    return out


def cpu_best(fn, repeats=3) -> float:
    """The least CPU time of `repeats` calls of fn."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def baseline_pass(data: SampleBatch) -> None:
    """One pass over the arrays the estimators read, writing an array of the same size."""
    for i in range(0, len(data), CHUNK):
        for arr in (data.t_s[i:i + CHUNK], data.seq[i:i + CHUNK], data.angle_rad[i:i + CHUNK],
                    data.accel_m_s2[i:i + CHUNK]):
            np.cumsum(arr, axis=0)


def offline_pass(name: str, rig, batch: SampleBatch, params: dict | None = None):
    """A function running method `name` over the batch as `rig reprocess` does (CHUNK rows at a time)."""
    def go():
        est = make_estimator(name, rig, **(params or {}))
        for i in range(0, len(batch), CHUNK):
            est.update(batch.slice(i, i + CHUNK))
        est.finish()
    return go


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench_estimators", description=__doc__)
    ap.add_argument("seconds", nargs="?", type=positive_float, default=120.0, metavar="SECONDS_OF_DATA",
                    help="seconds of 4 kHz data (default 120)")
    seconds = ap.parse_args(argv).seconds
    info = machine_info()
    print(f"machine: {info['platform']}, {info['cpu']}, {info['cpu_count']} CPUs, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}; python {info['python']}, numpy "
          f"{info['numpy']}, numba {info['numba']}; one thread (BLAS and numba)")

    scene = load_scene(ROOT / "scenes" / "white-noise-4k.toml").with_overrides(duration_s=seconds)
    sim = Simulator(scene)
    rig = sim.rig_info()
    block = sim.next_until(seconds)
    data = block.samples
    fixed = SampleBatch(data.t_s, block.fixed_accel_m_s2, data.angle_rad, data.disc_rate_rad_s, data.seq)
    n = len(data)
    print(f"data: {seconds:g} s of white-noise-4k, {n} rows of 3 discs ({rig.odr_hz:g} rows/s)")

    all_cases = cases(data, fixed)
    for case in all_cases:  # compile (numba caches to disk) before timing
        make_estimator(case.spec.name, rig, **case.params).update(case.batch.slice(0, 20000))
    base_s = cpu_best(lambda: baseline_pass(data), 5)
    print(f"\nbaseline (np.cumsum over t, seq, angle, accel): {n / base_s / 1e6:6.2f} M rows/s")
    print("offline throughput (rows of 3 discs per CPU second; x3 for disc samples):")
    for case in all_cases:
        s = cpu_best(offline_pass(case.spec.name, rig, case.batch, case.params))
        rows = n / s
        target = (f"  20 M/s target: rows {'met' if rows >= TARGET_ROWS_S else 'NOT met'}, disc samples "
                  f"{'met' if 3 * rows >= TARGET_ROWS_S else 'NOT met'}")
        print(f"  {case.label:<48s} {rows / 1e6:6.2f} M rows/s = {3 * rows / 1e6:6.2f} M disc samples/s, "
              f"{rows * base_s / n:5.2f} x baseline{target}")

    print("\nlive: wall time from a batch's arrival to update() returning its estimates (per batch)")
    live = [c for c in all_cases if not c.params and c.spec.causal and c.spec.inputs is Inputs.DISCS]
    for case in live:
        for batch_s in (0.001, 0.01, 0.1):
            rows = max(1, int(round(batch_s * rig.odr_hz)))
            est = make_estimator(case.spec.name, rig, **case.params)
            lat = []
            produced = 0
            for i in range(0, min(n, int(20 * rig.odr_hz)), rows):
                b = case.batch.slice(i, i + rows)
                t0 = time.perf_counter()
                out = est.update(b)
                lat.append(time.perf_counter() - t0)
                produced += len(out)
            lat_us = np.array(lat) * 1e6
            print(f"  {case.spec.name:<13s} {batch_s * 1e3:5.0f} ms batches ({rows:4d} rows): median "
                  f"{np.median(lat_us):8.1f} us, p99 {np.percentile(lat_us, 99):8.1f} us, max {lat_us.max():8.1f} us; "
                  f"{produced} estimates")
    print("\n(an estimate also lags its newest sample by half its window: demod 4 turns = 126 ms at 100 rad/s,"
          " quarter-turn 3/8 turn = 24 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
