"""SAMPLES decode throughput against a pty's raw throughput for the same bytes, in one run:
  1. codec: FrameDecoder.feed + coalesce + SampleAssembler (bytes -> SampleBatch), in memory,
     64 KiB at a time;
  2. pty:   the raw bytes through os.openpty (writer thread -> reader), no decoding;
  3. driver: SerialRig reading the same stream from a pty written by a child process
     (pyserial read thread + decode + batches()), as from an emulator in its own process.
Prints rows/s, MB/s, the ratios, and the margin over real time (3 discs at 4000 rows/s; the
serial path needs >= 10x). `scripts/bench_codec [ROWS] [ROWS_PER_FRAME]`."""
from __future__ import annotations

import argparse
import os
import platform
import threading
import time
import tty

import numpy as np

from drivers.serial_rig import SerialRig
from drivers.stream import SampleAssembler, coalesce
from drivers.testing import PtyPeer, ack, info_reply
from rigcore.riginfo import RigInfo
from wire import FrameDecoder, Hello, Samples, SetSpeed, StartStream, StopStream, encode

from .args import positive_int
from .machine import platform_cpus

REAL_TIME_ROWS_S = 4000


def samples_stream(rows_total: int, per_frame: int) -> bytes:
    """rows_total random rows of 3 discs as encoded SAMPLES frames of per_frame rows."""
    rng = np.random.default_rng(1)
    frames = []
    for first in range(0, rows_total, per_frame):
        n = min(per_frame, rows_total - first)
        frames.append(encode(Samples.build(first, 250 * np.arange(first, first + n),
                                           rng.integers(-2**26, 2**26, (n, 3)), rng.integers(0, 65536, (n, 3)),
                                           rng.normal(100, 1, (n, 3))), first))
    return b"".join(frames)


def codec_rate(stream: bytes, rows_total: int, rig_info: RigInfo) -> tuple[float, float]:
    dec, asm = FrameDecoder(), SampleAssembler(rig_info)
    rows = 0
    t0 = time.perf_counter()
    for i in range(0, len(stream), 65536):
        for msg in coalesce([f.msg for f in dec.feed(stream[i:i + 65536])]):
            batch, _ = asm.push(msg, 0.0)
            rows += len(batch)
    dt = time.perf_counter() - t0
    assert rows == rows_total and dec.errors == 0
    return rows / dt, dt


def pty_rate(stream: bytes) -> tuple[float, float]:
    master, slave = os.openpty()
    tty.setraw(slave)
    got = 0
    t0 = time.perf_counter()

    def writer():
        view = memoryview(stream)
        while view:
            view = view[os.write(master, view[:65536]):]

    th = threading.Thread(target=writer)
    th.start()
    while got < len(stream):
        got += len(os.read(slave, 65536))
    dt = time.perf_counter() - t0
    th.join()
    os.close(master)
    os.close(slave)
    return len(stream) / dt, dt


def driver_rate(stream: bytes, rows_total: int, rig_info: RigInfo) -> tuple[float, float]:
    script = [(Hello(), [info_reply(rig_info)]), (StartStream(), [ack()]), (SetSpeed((0.0, 0.0, 0.0)), [ack()]),
              (StopStream(), [ack()])]
    with PtyPeer(script) as peer, SerialRig(peer.path, heartbeat_period_s=None) as rig:
        rig.start_stream()
        t0 = time.perf_counter()
        child = os.fork()
        if child == 0:  # the writer: only os.write, then leave without cleanup
            peer.write_raw(stream)
            os._exit(0)
        rows = 0
        for batch in rig.batches(idle_timeout_s=10.0):
            rows += len(batch)
            if rows >= rows_total:
                break
        dt = time.perf_counter() - t0
        os.waitpid(child, 0)
        assert rig.stats.gaps == 0 and rig.stats.link["crc_errors"] == 0
    return rows / dt, dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench_codec", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rows", nargs="?", type=positive_int, default=400_000, metavar="ROWS",
                    help="rows of 3 discs in the stream (default 400000)")
    ap.add_argument("per_frame", nargs="?", type=positive_int, default=40, metavar="ROWS_PER_FRAME",
                    help="rows per SAMPLES frame (default 40)")
    args = ap.parse_args(argv)
    rows_total, per_frame = args.rows, args.per_frame
    rig_info = RigInfo()
    stream = samples_stream(rows_total, per_frame)
    mb = len(stream) / 1e6
    print(f"machine: {platform_cpus()}, python {platform.python_version()}, numpy {np.__version__}")
    print(f"data: {rows_total} rows in SAMPLES frames of {per_frame} rows, {mb:.1f} MB "
          f"({len(stream) / rows_total:.1f} B/row)")
    codec_rows_s, codec_s = codec_rate(stream, rows_total, rig_info)
    pty_bytes_s, pty_s = pty_rate(stream)
    driver_rows_s, driver_s = driver_rate(stream, rows_total, rig_info)
    bytes_per_row = len(stream) / rows_total
    pty_rows_s = pty_bytes_s / bytes_per_row
    print(f"{'path':<34} {'rows/s':>12} {'MB/s':>8} {'s':>6}")
    for name, rows_s, mb_s, s in (("codec (decode + assemble)", codec_rows_s, codec_rows_s * bytes_per_row, codec_s),
                                  ("pty raw bytes (os.read/os.write)", pty_rows_s, pty_bytes_s, pty_s),
                                  ("driver (SerialRig over pty)", driver_rows_s, driver_rows_s * bytes_per_row,
                                   driver_s)):
        print(f"{name:<34} {rows_s:12.3e} {mb_s / 1e6:8.1f} {s:6.2f}")
    print(f"codec / pty raw:  {codec_rows_s / pty_rows_s:.2f}")
    print(f"driver / pty raw: {driver_rows_s / pty_rows_s:.2f}")
    print(f"codec x real time ({REAL_TIME_ROWS_S} rows/s of 3 discs):  {codec_rows_s / REAL_TIME_ROWS_S:.0f}x")
    print(f"driver x real time ({REAL_TIME_ROWS_S} rows/s of 3 discs): {driver_rows_s / REAL_TIME_ROWS_S:.0f}x "
          "(need >= 10x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
