"""Acquisition cost: `rig acquire` records three discs at 4000 samples/s for --duration seconds
(default 60) from the real-time emulator (`rig mock --realtime`, its own process) over a pty,
and must lose nothing. Prints the acquiring process's CPU time as a fraction of wall time
(whole run, and while recording), against the same fraction for the bare driver reading the
same stream (the baseline, same run, `tools.driver_baseline`), and the machine. Aim: under 15 %
of one core."""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import psutil

from daq.layout import LogReader
from estimator import Inputs, method_specs

from .args import positive_float
from .machine import platform_cpus

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "white-noise-4k.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


class Mock:
    """`rig mock --realtime --pty` in its own process; `url` from its first stdout line."""

    def __init__(self, folder: Path, name: str) -> None:
        self.log = folder / f"{name}.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daq.cli", "mock", "--scene", str(SCENE), "--pty", "--realtime",
             "--fault-log", str(self.log)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        self.url = self.proc.stdout.readline().strip()
        if not self.url:
            sys.exit(f"bench_acquire: rig mock did not start: {self.proc.communicate()[1]}")

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=30)
        return json.loads(self.log.read_text())


def bench_session(folder: Path, duration_s: float, methods: list[str], params: Sequence[str] = ()) -> dict:
    """One `rig acquire` session with these live methods (none: not even the default one) and
    estimator parameters (NAME=VALUE)."""
    mock = Mock(folder, "mock-session")
    out = folder / "run.h5"
    extra = [a for m in methods or ["none"] for a in ("--method", m)] + [a for p in params for a in ("--param", p)]
    before = os.times()
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "acquire", "--port", mock.url, "--speed", "100",
                             "--duration", str(duration_s), "-o", str(out), "--progress", *extra],
                            cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    rec_start = rec_end = None
    notices = []
    for line in proc.stderr:  # status lines, a few a second: sample the CPU time at each
        if "skipped" in line:  # a live estimator that fell behind says so
            notices.append(line.strip())
        if re.match(r"rig acquire: recording\s", line):
            try:
                sample = (time.monotonic(), sum(ps.cpu_times()[:2]))
            except psutil.NoSuchProcess:
                break
            rec_start = rec_start or sample
            rec_end = sample
    proc.wait()
    wall = time.monotonic() - t0
    after = os.times()  # the acquiring process is the only child waited for in between
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    summary = mock.stop()
    with LogReader(out) as log:
        n = log.n_samples
        seq = log.column("samples/seq")
        gaps = int(np.sum(np.diff(seq) != 1))
    return {"rc": proc.returncode, "wall_s": wall, "cpu_s": cpu, "rec": (rec_start, rec_end), "samples": n,
            "gaps": gaps, "notices": notices,
            "rows_sent": summary["rows_sent"], "overrun": summary["rows_overrun"],
            "fault_flags": summary["fault_flags"]}


def bench_driver(folder: Path, duration_s: float) -> dict:
    mock = Mock(folder, "mock-driver")
    out = subprocess.run([sys.executable, "-m", "tools.driver_baseline", mock.url, str(duration_s)], cwd=ROOT,
                         env=ENV, capture_output=True, text=True, check=True).stdout.split()
    mock.stop()
    rows, cpu, wall, gaps = int(out[0]), float(out[1]), float(out[2]), int(out[3])
    return {"rows": rows, "fraction": cpu / wall, "gaps": gaps}


def steady_share(session: dict) -> float:
    """CPU / wall of the acquiring process while it recorded (from its status lines)."""
    if not session["rec"][0]:
        return float("nan")
    (t1, c1), (t2, c2) = session["rec"]
    return (c2 - c1) / (t2 - t1) if t2 > t1 else float("nan")


def lossless(session: dict) -> bool:
    """The session exited cleanly with every row the emulator sent, in sequence."""
    return (session["rc"] == 0 and session["gaps"] == 0 and session["overrun"] == 0
            and session["samples"] == session["rows_sent"])


def live_methods() -> list[str]:
    """The methods `rig acquire --method` takes: causal, on the disc accelerometers."""
    return [s.name for s in method_specs() if s.causal and s.inputs is Inputs.DISCS]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/bench_acquire", description=__doc__)
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="S", help="seconds recorded (default 60)")
    p.add_argument("--method", action="append", default=[], metavar="M", choices=live_methods(),
                   help=f"also run this live estimator ({', '.join(live_methods())})")
    p.add_argument("--no-baseline", action="store_true", help="skip the bare-driver baseline")
    args = p.parse_args(argv)
    print(f"machine: {platform_cpus()}, Python {platform.python_version()}")
    print(f"scene: {SCENE.name} (3 discs, 4000 samples/s), real-time emulator over a pty, {args.duration:g} s")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        s = bench_session(folder, args.duration, args.method)
        cpu = s["cpu_s"]
        ok = lossless(s)
        print(f"session: {s['samples']} samples recorded, {s['rows_sent']} sent, {s['gaps']} gaps, "
              f"{s['overrun']} overrun, exit {s['rc']}: {'no loss' if ok else 'LOSS'}")
        whole = cpu / s["wall_s"]
        print(f"rig acquire CPU / wall, whole run (start-up included): {cpu:.2f} s / {s['wall_s']:.2f} s = {whole:.1%}")
        steady = steady_share(s)
        print(f"rig acquire CPU / wall while recording: {steady:.1%} of one core (aim: under 15 %)")
        if not args.no_baseline:
            d = bench_driver(folder, args.duration)
            print(f"baseline, driver alone reading the same stream: {d['fraction']:.1%} of one core "
                  f"({d['rows']} rows, {d['gaps']} gaps)")
            print(f"session / driver CPU: {steady / d['fraction']:.2f}x")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
