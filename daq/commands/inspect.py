"""`rig inspect`: summary of a log (rig, duration, samples, gaps, events, channel statistics)."""
from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from daq.estimates_summary import estimates_summary_lines, is_estimates_file
from daq.layout import LogReader
from rigcore.constants import AXES
from rigcore.errors import LogFormatError

HELP = "summarise a log; --follow watches a log while it is written"

CHUNK_ROWS = 262144


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="HDF5 log")
    p.add_argument("--follow", action="store_true", help="keep printing progress while a writer appends")
    p.add_argument("--idle-timeout", type=float, default=5.0, metavar="S",
                   help="with --follow: stop after S seconds without new samples (default 5)")
    p.add_argument("--interval", type=float, default=0.5, metavar="S", help="with --follow: refresh period")


def channel_stats(log: LogReader) -> dict[str, np.ndarray]:
    """Per-disc mean, std, min, max of the readings, computed in chunks (bounded memory)."""
    n = 0
    s1 = np.zeros(3)
    s2 = np.zeros(3)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for b in log.iter_batches(CHUNK_ROWS):
        a = b.accel_m_s2
        n += len(a)
        s1 += a.sum(axis=0)
        s2 += (a * a).sum(axis=0)
        lo = np.minimum(lo, a.min(axis=0))
        hi = np.maximum(hi, a.max(axis=0))
    mean = s1 / max(n, 1)
    std = np.sqrt(np.maximum(s2 / max(n, 1) - mean**2, 0.0))
    return {"mean": mean, "std": std, "min": lo, "max": hi}


def sampling_text(rig) -> str:
    """'odr 4000 Hz', or for triggered sampling (odr 0) what triggers it."""
    if rig.odr_hz > 0:
        return f"odr {rig.odr_hz:g} Hz"
    disc = rig.extra.get("reference_disc") or "x"
    return f"quarter-turn sampling (4 a turn of disc {disc})"


def summary_lines(log: LogReader) -> list[str]:
    n = log.n_samples
    lines = [f"file      {log.path}", f"source    {log.attr('source')}   format {log.attr('format')} "
             f"v{log.attr('format_version')}   software {log.attr('software_version')}   "
             f"{'complete' if log.complete else 'INCOMPLETE (writer did not close it)'}"]
    rig = log.rig_info
    if rig:
        lines.append(f"rig       {rig.serial_number}  firmware {rig.firmware_version}  radius "
                     f"{', '.join(f'{r * 1e3:g}' for r in rig.radius_m)} mm  {sampling_text(rig)}  "
                     f"cpr {rig.encoder_cpr}")
    if n:
        t = log.column("samples/t", 0, n)
        seg = log.segments()
        duration = float(t[-1] - t[0]) if len(np.unique(seg)) == 1 else float("nan")
        rate = (n - 1) / duration if duration > 0 else float("nan")
        lines.append(f"samples   {n}   duration {duration:.3f} s   rate {rate:.1f} /s   segments {int(seg.max()) + 1}")
        rates = log.column("samples/disc_rate", max(n - 1, 0), n)[0]
        lines.append("disc rate " + "  ".join(f"{a}: {r:+.2f} rad/s" for a, r in zip(AXES, rates)) + "  (last sample)")
        st = channel_stats(log)
        lines.append("channel        mean        std        min        max   (m/s^2)")
        for i, a in enumerate(AXES):
            lines.append(f"disc {a}  {st['mean'][i]:10.4f} {st['std'][i]:10.4f} {st['min'][i]:10.4f} {st['max'][i]:10.4f}")
    else:
        lines.append("samples   0")
    events = log.events()
    kinds = Counter(e["kind"] for e in events)
    gap_rows = sum(int(e.get("missing", 0)) for e in events if e["kind"] == "gap")
    lines.append(f"gaps      {kinds.get('gap', 0)} ({gap_rows} samples missing)")
    lines.append("events    " + (", ".join(f"{k}: {v}" for k, v in sorted(kinds.items())) or "none"))
    if log.has_truth:
        lines.append("truth     yes (simulated)")
    for m in log.estimate_methods():
        lines.append(f"estimates {m}: {len(log.estimates(m)['t'])}")
    return lines


def follow(log: LogReader, idle_timeout_s: float, interval_s: float) -> None:
    last_n, last_change = -1, time.monotonic()
    while True:
        log.refresh()
        n = log.n_samples
        now = time.monotonic()
        if n != last_n:
            last_n, last_change = n, now
            t_end = float(log.column("samples/t", n - 1, n)[0]) if n else 0.0
            print(f"\rsamples {n}  device time {t_end:.2f} s", end="", flush=True)
        elif now - last_change > idle_timeout_s:
            print()
            return
        time.sleep(interval_s)  # polling period of a file watcher, not synchronisation


def run(args: argparse.Namespace) -> int:
    try:
        LogReader(args.log).close()
    except LogFormatError:
        if not is_estimates_file(args.log):
            raise
        print("\n".join(estimates_summary_lines(args.log)))  # a rig reprocess output
        return 0
    if args.follow:
        with LogReader(args.log) as log:
            try:
                follow(log, args.idle_timeout, args.interval)
            except KeyboardInterrupt:
                print()
    with LogReader(args.log) as log:  # opened afresh: a SWMR reader keeps the attributes it first saw
        print("\n".join(summary_lines(log)))
    return 0
