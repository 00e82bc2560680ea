"""`rig inspect`: summary of a log (rig, duration, samples, gaps, events, channel statistics),
after reading every chunk (checksums); says what a killed writer left and how to recover it."""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from daq.estimates_summary import estimates_summary_lines, is_estimates_file
from daq.layout import LogReader
from daq.logfiles import Partial, holder, log_of, partials, writer_of
from rigcore.constants import AXES
from rigcore.errors import LogFormatError

HELP = "summarise a log and verify its checksums; --follow watches a log while it is written"

CHUNK_ROWS = 262144


def _seconds(low: float, inclusive: bool):
    """argparse type: a finite number of seconds above `low` (or at it, if `inclusive`)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and (v >= low if inclusive else v > low)):
            raise argparse.ArgumentTypeError(f"expected a finite number of seconds {'>=' if inclusive else '>'} "
                                             f"{low:g}, got {text!r}")
        return v
    return parse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="HDF5 log")
    p.add_argument("--follow", action="store_true",
                   help="keep printing progress for as long as a writer holds the log (its lock)")
    p.add_argument("--idle-timeout", type=_seconds(0.0, True), default=5.0, metavar="S",
                   help="with --follow, for a log whose writer holds no lock (older writers): stop after S seconds "
                        "without new samples (default 5)")
    p.add_argument("--interval", type=_seconds(0.0, False), default=0.5, metavar="S",
                   help="with --follow: refresh period (default 0.5)")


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


def state(log: LogReader) -> str:
    """Complete, being written, or what a writer that did not close it left."""
    if log.complete:
        return "complete"
    if log.swmr_only:
        writer = log.writer()
        if writer is not None:
            return f"INCOMPLETE (being written by {writer.describe()})"
        return (f"INCOMPLETE (its writer was killed; only a SWMR reader opens it: `rig recover {log.path}` makes it "
                "readable by any HDF5 reader)")
    return "INCOMPLETE (its writer did not close it" + ("; recovered)" if log.attr("recovered") else ")")


def checks_line(log: LogReader) -> str:
    """Reads every chunk (LogFormatError for a damaged one) and says what was checked."""
    v = log.verify(progress=True)
    text = f"checks    {v.chunks} chunks of {v.datasets} datasets read"
    if v.unchecked:
        text += f"; {len(v.unchecked)} datasets have no checksums (older format): only undecodable chunks would show"
    else:
        text += ", fletcher32 checksums all good"
    if v.skipped_rows:
        text += f" (the last chunk of each dataset, {v.skipped_rows} rows being written, left out)"
    return text


def partial_line(log: Path, p: Partial) -> str:
    """An unfinished replacement (--overwrite) beside the log."""
    if p.live:
        return (f"newer     {p.path.name}: being written by process {p.pid} (--overwrite); it replaces this log "
                "when complete")
    try:
        with LogReader(p.path) as r:
            what = f"{r.n_samples} samples"
    except LogFormatError:
        what = "unreadable"
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(p.mtime_unix_s))
    if p.mtime_unix_s < log.stat().st_mtime:
        return (f"older     {p.path.name}: an unfinished replacement ({what}, last written {when}) older than this "
                f"log, whose writer (process {p.pid}) is gone")
    return (f"newer     {p.path.name}: an unfinished replacement of this log ({what}, last written {when}) whose "
            f"writer (process {p.pid}) is gone: `rig recover {log} --adopt` puts it in this log's place")


def summary_lines(log: LogReader) -> list[str]:
    n = log.n_samples
    lines = [f"file      {log.path}", f"source    {log.attr('source')}   format {log.attr('format')} "
             f"v{log.attr('format_version')}   software {log.attr('software_version')}   {state(log)}",
             checks_line(log)]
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
            lines.append(f"disc {a}  {st['mean'][i]:10.4f} {st['std'][i]:10.4f} "
                         f"{st['min'][i]:10.4f} {st['max'][i]:10.4f}")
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
    if log_of(log.path) == log.path:
        lines += [partial_line(log.path, p) for p in partials(log.path)]
    return lines


def _progress(log: LogReader) -> str:
    n = log.n_samples
    t_end = float(log.column("samples/t", n - 1, n)[0]) if n else 0.0
    return f"\rsamples {n}  device time {t_end:.2f} s"


def follow(path: Path, idle_timeout_s: float, interval_s: float) -> None:
    """Print the sample count as it grows, for as long as a writer holds the log's lock; a log
    whose writer shows none (older writers) until `idle_timeout_s` without new samples. A
    replacement being written (--overwrite) is followed rather than the old log."""
    h = holder(path)
    if h is not None and h.write_path is not None and writer_of(path) is None and h.write_path.is_file():
        print(f"rig inspect: following {h.write_path.name}, written by {h.describe()} to replace {path} "
              "when complete", file=sys.stderr)
        path = h.write_path
    with LogReader(path) as log:
        if not log.swmr_only:
            return  # closed: nothing will come
        last, last_change, locked = "", time.monotonic(), False
        while True:
            live = writer_of(path) is not None
            locked = locked or live
            try:
                log.refresh()
                line = _progress(log)
            except LogFormatError:
                if not live:
                    raise
                line = last  # caught the writer rewriting a chunk: look again next time
            now = time.monotonic()
            if line != last:
                last, last_change = line, now
                print(line, end="", flush=True)
            if not live and (locked or now - last_change > idle_timeout_s):
                print()
                return
            time.sleep(interval_s)  # polling period of a file watcher, not synchronisation


def run(args: argparse.Namespace) -> int:
    if not args.follow:
        try:
            LogReader(args.log).close()
        except LogFormatError:
            if not is_estimates_file(args.log):
                raise
            print("\n".join(estimates_summary_lines(args.log)))  # a rig reprocess output
            return 0
    if args.follow:
        try:
            follow(args.log, args.idle_timeout, args.interval)
        except KeyboardInterrupt:
            print()
    with LogReader(args.log) as log:  # opened afresh: a SWMR reader keeps the attributes it first saw
        if log.warning:
            print(f"rig inspect: warning: {log.warning}", file=sys.stderr)
        print("\n".join(summary_lines(log)))
    return 0
