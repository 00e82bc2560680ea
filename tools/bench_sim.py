"""Time the rig model (Simulator: 3 discs, readings + truth + fixed reference) and the whole
`rig sim` (model + HDF5 log) on one core, and print scene-time / CPU-time against the 200x
real-time target, per scene (`scripts/bench_sim [SECONDS_OF_SCENE_TIME] [SCENE.toml ...]`)."""
from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from daq.commands.sim import simulate_to_log
from mock_hw.model import Simulator, load_scene

from .args import positive_float
from .machine import platform_cpus

TARGET = 200.0
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENES = ("quadcopter.toml", "white-noise-4k.toml", "real-flight.toml", "rate-steps.toml", "paper-table1.toml")


def noise_baseline_s(n_rows: int) -> float:
    """CPU time to draw the six noise columns (3 discs + 3 fixed) of n_rows: a machine yardstick."""
    rng = np.random.default_rng(0)
    cpu0 = time.process_time()
    for _ in range(0, n_rows, 65536):
        rng.standard_normal((65536, 6))
    return time.process_time() - cpu0


def parse_args(argv: list[str] | None) -> tuple[float, list[Path]]:
    """(seconds of scene time, scene files): a first argument not ending in .toml is the seconds."""
    ap = argparse.ArgumentParser(prog="scripts/bench_sim", description=__doc__)
    ap.add_argument("args", nargs="*", metavar="[SECONDS_OF_SCENE_TIME] [SCENE.toml ...]",
                    help="seconds of scene time per scene (default 60), then the scenes (default the shipped ones)")
    args = ap.parse_args(argv).args
    seconds = 60.0
    if args and not args[0].endswith(".toml"):
        try:
            seconds = positive_float(args.pop(0))
        except argparse.ArgumentTypeError as exc:
            ap.error(f"SECONDS_OF_SCENE_TIME: {exc}")
    return seconds, [Path(a) for a in args] or [ROOT / "scenes" / n for n in DEFAULT_SCENES]


def main(argv: list[str] | None = None) -> int:
    seconds, paths = parse_args(argv)
    print(f"machine: {platform_cpus()}, python {platform.python_version()}, one thread")
    print(f"{'scene':<24} {'sampling':>12} {'scene s':>8} {'samples':>9} {'cpu s':>7} {'x real time':>11}"
          f" {'x noise draw':>12} {'rig sim x':>10}  vs {TARGET:g}x real time")
    for path in paths:
        try:
            scene = load_scene(path)
        except Exception as e:  # e.g. the shared replay record is absent
            print(f"{path.name:<24} skipped: {e}")
            continue
        scene = scene.with_overrides(duration_s=min(seconds, scene.duration_s))
        Simulator(scene).next_block(4096)  # warm up (tables, imports)
        sim = Simulator(scene)
        cpu0 = time.process_time()
        n = 0
        while not sim.done:
            n += len(sim.next_block(65536))
        cpu = time.process_time() - cpu0
        ratio = scene.duration_s / cpu
        sampling = "quarter-turn" if scene.rig.quarter_turn else f"{scene.rig.odr_hz:g}/s"
        base = noise_baseline_s(n) if n > 10000 else float("nan")
        with tempfile.TemporaryDirectory() as tmp:
            cpu0 = time.process_time()
            simulate_to_log(scene, Path(tmp) / "run.h5", progress=False)
            whole = scene.duration_s / (time.process_time() - cpu0)
        verdict = "ok" if min(ratio, whole) >= TARGET else "BELOW TARGET"
        print(f"{path.name:<24} {sampling:>12} {scene.duration_s:>8g} {n:>9} {cpu:>7.3f} {ratio:>11.0f}"
              f" {cpu / base:>12.1f} {whole:>10.0f}  {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
