"""Link throughput of the emulated rig through the host drivers (`rig mock` as a subprocess):
 - serial driver over a pty and over TCP, as-fast-as-possible mode: rows/s sustained without
   loss, as a ratio to the raw pty bytes/s measured in the same run (converted to rows/s at the
   SAMPLES frame size), against the target of 10x three discs at 4000 samples/s (40 000 rows/s);
 - CAN driver over the emulated slcan adapter: real time at the protocol's documented maximum
   CAN rate (1000 rows/s, docs/protocol.md "Bus load"), without loss; and as fast as it goes.
`scripts/bench_link [SECONDS_PER_MEASUREMENT]`."""
from __future__ import annotations

import argparse
import math
import os
import platform
import select
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import serial
import tomli_w

from drivers import open_rig
from mock_hw.emulator import EmulatorConfig
from mock_hw.model import load_scene
from mock_hw.serve import virtual_rig
from rigcore.errors import LinkError
from wire import Samples, encode

from .args import positive_float
from .machine import platform_cpus

ROOT = Path(__file__).resolve().parents[1]
TARGET_ROWS_S = 10 * 4000.0
CAN_MAX_ROWS_S = 1000.0
BATCH_MS = 5.0


def scene_file(folder: Path, sampling: float) -> Path:
    """scenes/quadcopter.toml (a moving body, every sensor error) at the given sampling rate."""
    data = tomllib.loads((ROOT / "scenes" / "quadcopter.toml").read_text())
    data["rig"]["sampling"] = sampling
    path = folder / f"bench-{sampling:g}.toml"
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


def frame_bytes_per_row(odr_hz: float) -> float:
    """Bytes on a serial link per row, with SAMPLES frames of BATCH_MS (what the emulator sends)."""
    n = max(1, math.ceil(odr_hz * BATCH_MS / 1000))
    z = np.zeros((n, 3))
    return len(encode(Samples.build(0, np.zeros(n), z, z, z), 0)) / n


@contextmanager
def flooded_pty(block: bytes, timeout_s: float) -> Iterator[serial.Serial]:
    """A pyserial port on a pty whose master a writer thread keeps full of `block`."""
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), timeout=timeout_s)
    os.close(slave)
    os.set_blocking(master, False)
    stop = threading.Event()

    def write():
        while not stop.is_set():
            select.select([], [master], [], 0.05)
            try:
                os.write(master, block)
            except BlockingIOError:
                pass

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    try:
        yield port
    finally:
        stop.set()
        writer.join()
        port.close()
        os.close(master)


def raw_pty_bytes_s(duration_s: float) -> float:
    """A writer thread fills the pty master, pyserial reads the slave in big chunks."""
    with flooded_pty(b"\x55" * 65536, timeout_s=0.05) as port:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < duration_s:
            n += len(port.read(65536))
        elapsed = time.perf_counter() - t0
    return n / elapsed


def bytewise_pty_lines_s(duration_s: float) -> float:
    """slcan frame lines/s a pyserial reader gets reading one byte per call from a pty that a
    plain writer keeps full: the ceiling of python-can's slcan client here."""
    with flooded_pty((b"t100" + b"8" + b"A5" * 8 + b"\r") * 500, timeout_s=0.001) as port:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < duration_s:
            for _ in range(max(1, port.in_waiting)):
                b = port.read(1)
                if b == b"\r":
                    n += 1
                    break
        elapsed = time.perf_counter() - t0
    return n / elapsed


class Mock:
    """`rig mock` in a subprocess; `url` is its first stdout line."""

    def __init__(self, scene: Path, *args: str) -> None:
        cmd = [sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), "--batch-ms", str(BATCH_MS), *args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": str(ROOT)})
        self.url = self.proc.stdout.readline().strip()

    def stop(self) -> str:
        self.proc.terminate()
        return self.proc.communicate(timeout=30)[1].strip().splitlines()[-1]


def stream(spec: str, duration_s: float) -> tuple[float, object]:
    """Rows/s delivered by the driver over duration_s (after the first batch), and its stats."""
    with open_rig(spec) as rig:
        rig.identify()
        rig.start_stream()
        it = rig.batches()
        next(it)
        n, t0 = 0, time.perf_counter()
        for b in it:
            n += len(b)
            if time.perf_counter() - t0 >= duration_s:
                break
        elapsed = time.perf_counter() - t0
        rig.stop_stream()
        stats = rig.stats
    return n / elapsed, stats


def lossless(stats) -> bool:
    return stats.gaps == 0 and stats.lost_rows == 0 and not any(
        v for k, v in stats.link.items() if k not in ("frames_ok", "bytes_in"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench_link", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seconds", nargs="?", type=positive_float, default=5.0, metavar="SECONDS_PER_MEASUREMENT",
                    help="how long each link is measured (default 5)")
    seconds = ap.parse_args(argv).seconds
    print(f"machine: {platform_cpus()}, python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        serial_scene = scene_file(tmp, 4000.0)
        per_row = frame_bytes_per_row(4000.0)
        raw = raw_pty_bytes_s(seconds)
        raw_rows = raw / per_row
        print(f"raw pty (pyserial, 64 KiB reads): {raw / 1e6:.1f} MB/s = {raw_rows:,.0f} rows/s at "
              f"{per_row:.1f} B/row (SAMPLES frames of {BATCH_MS:g} ms at 4000 rows/s)")
        print(f"{'link':<34} {'rows/s':>10} {'x raw pty':>10} {'x 4000/s':>9} {'lossless':>9}  "
              f"verdict (target {TARGET_ROWS_S:,.0f} rows/s)")
        ok = True
        for name, args in (("serial driver, pty, --fast", ["--pty"]), ("serial driver, TCP, --fast", ["--tcp"])):
            mock = Mock(serial_scene, "--fast", *args)
            try:
                rate, stats = stream(mock.url, seconds)
            finally:
                mock.stop()
            good = lossless(stats) and rate >= TARGET_ROWS_S
            ok &= good
            print(f"{name:<34} {rate:>10,.0f} {rate / raw_rows:>10.3f} {rate / 4000:>9.1f} {str(lossless(stats)):>9}  "
                  f"{'OK' if good else 'BELOW TARGET'}")

        can_scene = scene_file(tmp, CAN_MAX_ROWS_S)
        lines_s = bytewise_pty_lines_s(seconds)
        limit_rows = lines_s / 4
        print(f"raw pty read one byte per call (as python-can's slcan client does), plain writer: "
              f"{lines_s:,.0f} slcan lines/s = {limit_rows:,.0f} rows/s at 4 CAN frames/row")
        print(f"{'link':<34} {'rows/s':>10} {'x bytewise':>10} {'x 1000/s':>9} {'lossless':>9}  rig's summary")
        for name, args in (("CAN driver, slcan pty, real time", ["--realtime"]),
                           ("CAN driver, slcan pty, --fast", ["--fast"])):
            mock = Mock(can_scene, "--slcan-pty", *args)
            try:
                rate, stats = stream(f"can:slcan:{mock.url}?sleep_after_open=0", seconds)
                good = lossless(stats)
            except LinkError as exc:
                rate, good = 0.0, False
                print(f"{name}: {exc}")
            finally:
                summary = mock.stop()
            print(f"{name:<34} {rate:>10,.0f} {rate / limit_rows:>10.2f} {rate / CAN_MAX_ROWS_S:>9.2f} {str(good):>9}  "
                  f"{summary.split(';')[0].removeprefix('rig mock: ')}")
        # the CAN driver itself at the documented maximum: the emulator on python-can's `virtual`
        # bus in this process (no adapter's serial line in between), paced in real time
        with virtual_rig(load_scene(can_scene), "bench-link", EmulatorConfig(realtime=True), unbounded=True):
            rate, stats = stream("can:virtual:bench-link", seconds)
        name = "CAN driver, virtual bus, real time"
        print(f"{name:<34} {rate:>10,.0f} {rate / limit_rows:>10.2f} {rate / CAN_MAX_ROWS_S:>9.2f} "
              f"{str(lossless(stats)):>9}  (in-process emulator)")
        print(f"(documented CAN maximum: {CAN_MAX_ROWS_S:,.0f} rows/s at 1 Mbit/s; the emulated adapter does not "
              f"limit the bus rate, the host's reading does)")
        print("serial target reached" if ok else "serial target NOT reached")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
