"""`rig recover`: make a log that a killed writer left (it opens only as a SWMR reader) readable
by any HDF5 reader, keeping every row; adopt the unfinished replacement a killed `--overwrite`
left beside it; rewrite an older format log for older readers (docs/hdf5-layout.md, "Recovery")."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from daq.layout import FORMAT_VERSION
from daq.logfiles import LogBusy, WriterLock, partials
from daq.recover import examine, rewrite
from rigcore.errors import UserError

HELP = "make a log left by a killed writer readable by any HDF5 reader (--adopt: its unfinished replacement)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="the log (never a file being written)")
    p.add_argument("--adopt", action="store_true",
                   help="put the newest unfinished replacement .LOG.partial-PID (a killed --overwrite) in the log's "
                        "place, recovered")
    p.add_argument("--compat", action="store_true",
                   help=f"also rewrite a closed log of an older format (before {FORMAT_VERSION}) for HDF5 1.10-1.14 "
                        "readers")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    log: Path = args.log
    try:
        lock = WriterLock(log)
    except LogBusy as exc:
        raise UserError(f"{exc} (recover a log once its writer is gone)") from None
    try:
        return _recover(log, lock, args)
    finally:
        lock.release()


def _recover(log: Path, lock: WriterLock, args: argparse.Namespace) -> int:
    left = partials(log)  # none is being written: this command holds the log's lock
    if args.adopt:
        if not left:
            raise UserError(f"{log}: no unfinished replacement (.{log.name}.partial-PID) beside it to adopt")
        src, reason = left[0].path, "adopted: the unfinished replacement a killed writer left"
        if log.is_file() and left[0].mtime_unix_s < log.stat().st_mtime:
            raise UserError(f"{log}: its newest unfinished replacement {src.name} is older than it: adopting it would "
                            "put older rows in the place of newer ones (remove the log first if that is meant)")
    else:
        if not log.is_file():
            hint = f" (an unfinished replacement is: --adopt recovers {left[0].path.name} as {log})" if left else ""
            raise UserError(f"{log}: no such file{hint}")
        src, reason = log, "its writer was killed"
    found = examine(src)
    if not args.adopt and found.current:
        beside = f"; {len(left)} unfinished replacement(s) beside it: --adopt puts the newest in its place"
        print(f"{log}: nothing to recover: it opens in any HDF5 reader and is in format {FORMAT_VERSION}"
              + (beside if left else ""))
        return 0
    if not found.swmr_only:
        if not (args.compat or args.adopt):
            print(f"{log}: nothing to recover: it is closed; it is in format {found.version} (HDF5 2.0's file format, "
                  f"no checksums), which HDF5 1.10-1.14 readers cannot open: --compat rewrites it")
            return 0
        reason = reason if args.adopt else f"rewritten from format {found.version} for older readers (--compat)"
    lock.announce(log)
    tmp = log.with_name(f".{log.name}.recover-{os.getpid()}")
    done = rewrite(src, tmp, reason, progress=not args.quiet)
    try:
        os.replace(tmp, log)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{log}: cannot put the recovered log in place ({exc.strerror or exc})") from None
    if src != log:
        src.unlink()
    samples = min((n for k, n in done.rows.items() if k.startswith("/samples/")), default=0)
    events = done.rows.get("/events/kind", 0)
    state = "complete" if found.complete else "still marked incomplete: its writer did not close it"
    origin = "in place" if src == log else f"from {src.name}"
    counts = f"{samples} samples, {events} event{'s' * (events != 1)}"
    print(f"{log}: rewritten {origin} with every row ({counts}); it opens in any HDF5 reader (1.10 or newer); {state}")
    return 0
