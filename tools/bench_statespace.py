"""Speed of the state-space methods against their targets. `smoother`: offline throughput in disc
samples per CPU second on one core (target >= 2 M, 150x real time of 3 discs at 4000 samples/s)
on a generated flight (scenes/flight.toml: the self-tuning sees real motion), fed as `rig
reprocess` feeds it, against a numpy pass over the same arrays in the same run; `kalman` the same
way, as the cost per sample it implies. Then `kalman` live: its CPU share inside `rig acquire` at
3 x 4000 samples/s (target <= 5 % of one core), the session with `--method kalman` against the
same session without it, both from the real-time emulator over a pty. Prints the machine and its
load. `scripts/bench_statespace [--seconds S] [--acquire-duration S] [--kalman-param NAME=VALUE]
[--no-acquire]`."""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from bench.machine import machine_info
from mock_hw.model import Simulator, load_scene

from .args import positive_float
from .bench_acquire import bench_session, lossless, steady_share
from .bench_estimators import baseline_pass, cpu_best, offline_pass

ROOT = Path(__file__).resolve().parents[1]
SMOOTHER_TARGET = 2e6
"""Disc samples per CPU second."""
KALMAN_TARGET = 0.05
"""Share of one core inside rig acquire at 3 x 4000 samples/s."""
CASES = (
    ("smoother", lambda disc, share: f"target >= {SMOOTHER_TARGET / 1e6:g} M: "
                                     f"{'met' if disc >= SMOOTHER_TARGET else 'NOT met'}"),
    ("kalman", lambda disc, share: f"implies {share:.1%} of one core at 4000 rows/s"),
)
"""The methods timed offline, each with what its figure is held against."""


def offline(seconds: float) -> None:
    scene = load_scene(ROOT / "scenes" / "flight.toml").with_overrides(duration_s=seconds)
    sim = Simulator(scene)
    rig = sim.rig_info()
    data = sim.next_until(seconds).samples
    n = len(data)
    print(f"data: {seconds:g} s of flight.toml (seed {scene.seed}), {n} rows of 3 discs ({rig.odr_hz:g} rows/s)")
    for name, _ in CASES:  # compile (numba caches to disk) before timing
        offline_pass(name, rig, data.slice(0, min(n, 40000)))()
    base_s = cpu_best(lambda: baseline_pass(data), 5)
    print(f"baseline (np.cumsum over t, seq, angle, accel): {3 * n / base_s / 1e6:6.2f} M disc samples/s")
    for name, verdict in CASES:
        s = cpu_best(offline_pass(name, rig, data))
        print(f"{name:<9s} offline: {3 * n / s / 1e6:6.3f} M disc samples/s per core = {n / s / rig.odr_hz:6.1f}x "
              f"real time, {base_s / s:6.4f} x baseline; {verdict(3 * n / s, rig.odr_hz * s / n)}")

def live(duration_s: float, params: list[str]) -> int:
    told = "".join(f" --param {p}" for p in params)
    print(f"\nrig acquire at 3 x 4000 samples/s for {duration_s:g} s (real-time emulator over a pty), without "
          f"and with --method kalman{told}:")
    with tempfile.TemporaryDirectory() as tmp:
        shares, ok = {}, True
        for label, methods in (("without", []), ("with kalman", ["kalman"])):
            folder = Path(tmp) / label.replace(" ", "-")
            folder.mkdir()
            s = bench_session(folder, duration_s, methods, params if methods else [])
            ok = ok and lossless(s)
            shares[label] = steady_share(s)
            print(f"  {label:<12s} {shares[label]:6.1%} of one core while recording; {s['samples']} samples, "
                  f"{s['gaps']} gaps, {s['overrun']} overrun, exit {s['rc']}: {'no loss' if lossless(s) else 'LOSS'}")
            for notice in s["notices"]:
                print(f"    {notice}")
    cost = shares["with kalman"] - shares["without"]
    print(f"kalman inside rig acquire: {cost:.1%} of one core (target <= {KALMAN_TARGET:.0%}: "
          f"{'met' if cost <= KALMAN_TARGET else 'NOT met'})")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench_statespace", description=__doc__)
    ap.add_argument("--seconds", type=positive_float, default=120.0, metavar="S",
                    help="seconds of 4 kHz flight data for the offline throughput (default 120)")
    ap.add_argument("--acquire-duration", type=positive_float, default=60.0, metavar="S",
                    help="seconds each rig acquire session records (default 60)")
    ap.add_argument("--kalman-param", action="append", default=[], metavar="NAME=VALUE",
                    help="a parameter of the live kalman (repeatable), e.g. noise_var_m2_s4=0.01, the emulated "
                         "scene's (white-noise-4k) noise variance")
    ap.add_argument("--no-acquire", action="store_true", help="offline throughput only")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {info['platform']}, {info['cpu']}, {info['cpu_count']} CPUs, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}; python {info['python']}, numpy "
          f"{info['numpy']}, numba {info['numba']}; one thread (BLAS and numba)")
    offline(args.seconds)
    return 0 if args.no_acquire else live(args.acquire_duration, args.kalman_param)


if __name__ == "__main__":
    raise SystemExit(main())
