"""`rig bench`: estimator throughput, latency and accuracy on the standard scenes and on real motion
(the PX4 record and generated flights: in-band and full-band error, error spectra, the disc-rate
trade); or, with --real-flight, the main configurations on real motion (docs/real-flight.md)."""
from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
from pathlib import Path

from cluster import add_arguments as add_cluster_arguments, where_from_args
from rigcore.errors import UserError

HELP = "benchmark the estimators: throughput, latency and accuracy (results.json, charts)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                   help="output directory (created): results.json, summary.md and the charts")
    p.add_argument("--quick", action="store_true", help="fewer configurations, shorter scenes (a few minutes)")
    p.add_argument("--figures", type=Path, metavar="DIR", help="write the PNG charts here instead of DIR")
    p.add_argument("--real-flight", action="store_true",
                   help="instead: the main configurations on the PX4 record and generated flights into "
                        "DIR/real-flight.md (in band, full band, latency, error spectra)")
    p.add_argument("--overwrite", action="store_true", help="replace the files of an earlier run in DIR")
    add_cluster_arguments(p, "configurations")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


RESULTS, SUMMARY, REAL_FLIGHT = "results.json", "summary.md", "real-flight.md"
"""The documents `rig bench` writes (the charts are bench.charts.CHARTS)."""


def _directory(path: Path, option: str) -> Path:
    """`path` as a folder that exists and takes files (tried with a file of its own), before
    the long run: an unwritable place is one line now, not a traceback at the end."""
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


def _refuse_earlier_run(paths: list[Path]) -> None:
    existing = [p for p in paths if p.exists()]
    if existing:
        raise UserError(f"{existing[0]}: file exists, from an earlier run (use --overwrite to replace "
                        f"{'it' if len(existing) == 1 else f'the {len(existing)} files'})")


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (for the generated documents)."""
    words = ["rig", "bench"] + (["--real-flight"] if args.real_flight else []) + (["--quick"] if args.quick else [])
    words += ["-o", str(args.output)] + (["--figures", str(args.figures)] if args.figures else [])
    words += ["--overwrite"] if args.overwrite else []
    return " ".join(shlex.quote(w) for w in words)


def run(args: argparse.Namespace) -> int:
    where = where_from_args(args)
    out = _directory(args.output, "-o")
    figures = _directory(args.figures, "--figures") if args.figures else out
    command = _command(args)
    if not args.overwrite:
        from bench.charts import CHARTS, MOTION_CHARTS

        _refuse_earlier_run([out / REAL_FLIGHT] if args.real_flight else
                            [out / RESULTS, out / SUMMARY, *(figures / name for name in [*CHARTS, *MOTION_CHARTS])])
    if args.real_flight:
        from bench.real_flight import write_real_flight

        paths, skipped = write_real_flight(out, figures, command, args.quick, progress=not args.quiet, where=where)
    else:
        from bench.suite import write_bench

        paths, skipped = write_bench(out, figures, args.quick, command, progress=not args.quiet, where=where)
    for message in skipped:
        print(f"rig bench: {message}", file=sys.stderr)
    for path in paths:
        print(f"{path}: written")
    return 0
