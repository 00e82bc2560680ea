"""The README's link table: for each link the emulated rig serves, `rig acquire` records in real
time from `rig mock` (both their own processes) and the table gives rows/s sustained, rows lost,
rows stored corrupted (against the Simulator's row of each sequence number) and the CPU share of
`rig acquire` while recording (CPU seconds of the process over the wall seconds between its first
and last status line at speed), with no live estimator (`--method none`) but in one row, which
runs `rig acquire`'s default one. Baselines in the same run: the slcan link with python-can's own
`slcanBus` (one byte per read) beside `drivers.slcan.SlcanBus`, each with and without a busy
process competing for the cores, and COBS/CRC beside rs-fec on a line with bit errors. Then the
framing trade: bytes per row, codec time per frame, and as-fast-as-possible rows/s of the serial
driver for each framing.

    scripts/link_table [--seconds S] [--only TEXT ...] [--no-trade]
"""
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
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil
import tomli_w

from tools.args import positive_float
from tools.machine import platform_cpus

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
SCENE = ROOT / "scenes" / "white-noise-4k.toml"
STATUS = re.compile(r"rig acquire: recording\s.*samples (\d+)")
GUARD_FACTOR, GUARD_S = 4, 60
"""A row whose `rig acquire` has not ended after this many times its duration plus this is killed."""


@dataclass(frozen=True)
class Case:
    """One row: a link served by `rig mock`, recorded by `rig acquire`."""

    name: str
    odr_hz: float
    mock: tuple[str, ...]
    """`rig mock` link and fault options."""
    acquire: str
    """`rig acquire` link options, `{url}` for what `rig mock` printed."""
    busy: bool = False
    """A busy process (a Python loop) competes for the cores during the run."""
    upstream_slcan: bool = False
    """`rig acquire` with python-can's own slcanBus instead of drivers.slcan.SlcanBus."""
    methods: tuple[str, ...] = ("none",)
    """`rig acquire --method`: no live estimator unless a row asks; () for its default (kalman)."""


SLCAN = "--can slcan:{url}?sleep_after_open=0"
CASES = (
    Case("serial pty", 4000, ("--pty",), "--port {url}"),
    Case("serial pty, the default live estimator (kalman)", 4000, ("--pty",), "--port {url}", methods=()),
    Case("serial TCP", 4000, ("--tcp",), "--port {url}"),
    Case("serial pty, 1e-3 bit errors/byte, cobs-crc", 4000, ("--pty", "--bit-error-rate", "1e-3"), "--port {url}"),
    Case("serial pty, 1e-3 bit errors/byte, rs-fec", 4000, ("--pty", "--framing", "rs-fec", "--bit-error-rate", "1e-3"),
         "--port {url} --framing rs-fec"),
    Case("slcan, classic CAN", 1000, ("--slcan-pty",), SLCAN),
    Case("slcan, classic CAN, busy process", 1000, ("--slcan-pty",), SLCAN, busy=True),
    Case("slcan upstream slcanBus (baseline)", 1000, ("--slcan-pty",), SLCAN, upstream_slcan=True),
    Case("slcan upstream slcanBus, busy process", 1000, ("--slcan-pty",), SLCAN, busy=True, upstream_slcan=True),
    Case("slcan, CAN FD 5 Mbit/s", 4000, ("--slcan-fd-pty",), SLCAN + "&data_bitrate=5000000"),
    Case("slcan, CAN FD 5 Mbit/s, busy process", 4000, ("--slcan-fd-pty",), SLCAN + "&data_bitrate=5000000", busy=True),
)

UPSTREAM_SLCAN = """
import sys, can.interfaces.slcan, drivers.can_rig
drivers.can_rig.SlcanBus = can.interfaces.slcan.slcanBus
from daq.cli import main
sys.exit(main(sys.argv[1:]))
"""


@dataclass
class Result:
    case: Case
    rows_s: float = float("nan")
    stored: int = 0
    lost: int = 0
    cpu: float = float("nan")
    corrupted: int = 0
    """Stored rows that differ from the Simulator's row of their sequence number."""
    rc: int = 0
    note: str = ""
    extra: dict = field(default_factory=dict)


def scene_at(folder: Path, odr_hz: float) -> Path:
    data = tomllib.loads(SCENE.read_text())
    data["rig"]["sampling"] = odr_hz
    path = folder / f"scene-{odr_hz:g}.toml"
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


class Mock:
    """`rig mock` (real time, or `fast`) in its own process; `url` is its first stdout line."""

    def __init__(self, scene: Path, args: tuple[str, ...], log: Path, fast: bool = False) -> None:
        self.log = log
        mode = "--fast" if fast else "--realtime"
        self.proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), mode, *args,
                                      "--fault-seed", "5", "--fault-log", str(log)],
                                     cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.url = self.proc.stdout.readline().strip()
        if not self.url:
            sys.exit(f"link_table: rig mock did not start: {self.proc.communicate()[1]}")

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=60)
        return json.loads(self.log.read_text())


def corrupted_rows(log, scene: Path) -> int:
    """Stored rows that are not the Simulator's row for their sequence number (same scene,
    after the wire's quantisation: time to 0.5 us, accel and angle to half a count), so a row
    damaged on the line and stored anyway is counted, not just a row lost."""
    from mock_hw.model import Simulator, load_scene

    n = log.n_samples
    seq = log.column("samples/seq", 0, n)
    sim = Simulator(load_scene(scene), unbounded=True)
    ref = sim.next_block(int(seq.max()) + 1).samples
    info = sim.rig_info()
    bad = np.abs(log.column("samples/t", 0, n) - ref.t_s[seq]) > 0.5e-6 * (1 + 1e-9) + 1e-9
    accel_err = np.abs(log.column("samples/accel", 0, n) - ref.accel_m_s2[seq])
    bad |= np.any(accel_err > 0.5 * info.accel_lsb_m_s2 * (1 + 1e-9), axis=1)
    d = np.mod(log.column("samples/angle", 0, n) - ref.angle_rad[seq] + np.pi, 2 * np.pi) - np.pi
    bad |= np.any(np.abs(d) * info.encoder_cpr / (2 * np.pi) > 0.5 + 1e-6, axis=1)
    return int(np.count_nonzero(bad))


def run_case(case: Case, folder: Path, seconds: float) -> Result:
    scene = scene_at(folder, case.odr_hz)
    mock = Mock(scene, case.mock, folder / "mock.json")
    out = folder / "run.h5"
    out.unlink(missing_ok=True)
    link = case.acquire.format(url=mock.url).split()
    head = [sys.executable, "-c", UPSTREAM_SLCAN] if case.upstream_slcan else [sys.executable, "-m", "daq.cli"]
    methods = [a for m in case.methods for a in ("--method", m)]
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if case.busy else None
    try:
        proc = subprocess.Popen([*head, "acquire", *link, "--speed", "100", "--duration", str(seconds), "-o", str(out),
                                 "--progress", *methods], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        ps = psutil.Process(proc.pid)
        guard = threading.Timer(GUARD_FACTOR * seconds + GUARD_S, proc.kill)  # a hung session ends the row
        guard.start()
        first = last = None
        for line in proc.stderr:  # a status line every 0.25 s: CPU time and rows at each
            m = STATUS.match(line)
            if m:
                try:
                    sample = (time.monotonic(), sum(ps.cpu_times()[:2]), int(m[1]))
                except psutil.NoSuchProcess:
                    break
                first, last = first or sample, sample
        proc.wait()
        guard.cancel()
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
        summary = mock.stop()
    r = Result(case, rc=proc.returncode)
    if first and last and last[0] > first[0]:
        r.cpu = (last[1] - first[1]) / (last[0] - first[0])
        r.rows_s = (last[2] - first[2]) / (last[0] - first[0])
    if out.exists():
        from daq.layout import LogReader

        with LogReader(out) as log:
            r.stored = log.n_samples
            seq = log.column("samples/seq") if r.stored else np.zeros(0, dtype=np.int64)
            r.corrupted = corrupted_rows(log, scene) if r.stored else 0
        # rows the rig produced from the first stored to the last that are not in the log
        r.lost = int(seq[-1] - seq[0] + 1 - len(seq)) if len(seq) else 0
    r.extra = {"overrun": summary["rows_overrun"], "injected": summary["injected"]}
    if summary["injected"]["frames_corrupted"]:
        r.note = f"{r.stored / max(1, r.stored + r.lost):.1%} of the rows intact"
    if proc.returncode == -signal.SIGKILL:
        r.note = f"did not end within {GUARD_FACTOR * seconds + GUARD_S:g} s: killed"
    if summary["rows_overrun"]:
        r.note = (r.note + "; " if r.note else "") + f"rig dropped {summary['rows_overrun']} rows (TX_OVERRUN)"
    return r


def framing_trade(seconds: float, folder: Path) -> list[str]:
    """Bytes per row, codec CPU per frame and fast rows/s of the serial driver, per framing."""
    from tools.bench_link import stream
    from wire import Samples
    from wire.links import BYTE_FRAMINGS

    rng = np.random.default_rng(1)
    n = 20  # rows in a 5 ms SAMPLES frame at 4000 rows/s
    msg = Samples.build(0, np.arange(n) * 250, rng.integers(-(2**20), 2**20, (n, 3)), rng.integers(0, 65536, (n, 3)),
                        rng.normal(100, 1, (n, 3)))
    scene = scene_at(folder, 4000)
    lines = ["| framing | bytes per row (20-row frames) | encode + decode, us per frame | serial driver over a pty, "
             "as fast as possible, rows/s |", "|---|---|---|---|"]
    for framing in BYTE_FRAMINGS:
        frame = framing.encode(msg, 0)
        reps = 2000
        c0 = time.process_time()
        for i in range(reps):
            framing.encode(msg, i)
        blob = frame * reps
        framing.decoder().feed(blob)
        codec_us = (time.process_time() - c0) / reps * 1e6
        mock = Mock(scene, ("--pty", "--framing", framing.name), folder / "fast.json", fast=True)
        try:
            fast, _ = stream(mock.url, seconds, framing=framing)
        finally:
            mock.stop()
        lines.append(f"| {framing.name} | {len(frame) / n:.1f} | {codec_us:.0f} | {fast:,.0f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/link_table", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=positive_float, default=10.0, metavar="S",
                   help="seconds recorded per row (default 10)")
    p.add_argument("--only", action="append", metavar="TEXT", help="only the rows whose name contains TEXT")
    p.add_argument("--no-trade", action="store_true", help="skip the framing trade table")
    args = p.parse_args(argv)
    print(f"machine: {platform_cpus()}, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"rig mock --realtime -> rig acquire --speed 100 --duration {args.seconds:g}, scene {SCENE.name} "
          f"at each row's rate, 3 discs")
    print("\n| link | rows/s of 3 discs | rows/s sustained | rows lost | rows corrupted "
          "| CPU of rig acquire (one core) | note |")
    print("|---|---|---|---|---|---|---|")
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for case in CASES:
            if args.only and not any(t in case.name for t in args.only):
                continue
            r = run_case(case, folder, args.seconds)
            ok &= r.rc == 0
            lost = f"{r.lost} of {r.stored + r.lost}"
            rc = "" if r.rc == 0 else f"; exit {r.rc}"
            print(f"| {case.name} | {case.odr_hz:g} | {r.rows_s:,.0f} | {lost} | {r.corrupted} | {r.cpu:.1%} "
                  f"| {r.note}{rc} |", flush=True)
        if not args.no_trade:
            print("\nframing trade (same scene, no bit errors):\n")
            print("\n".join(framing_trade(min(args.seconds, 5.0), folder)))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
