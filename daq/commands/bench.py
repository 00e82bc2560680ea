"""`rig bench`: estimator throughput, latency and accuracy on the standard scenes; or, with
--real-flight, every method's error on the real flight record (docs/real-flight.md)."""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from cluster import add_arguments as add_cluster_arguments, where_from_args
from rigcore.errors import UserError

HELP = "benchmark the estimators: throughput, latency and accuracy (results.json, charts)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                   help="output directory (created): results.json, summary.md and the charts")
    p.add_argument("--quick", action="store_true", help="fewer configurations, shorter scenes (under 2 minutes)")
    p.add_argument("--figures", type=Path, metavar="DIR", help="write the PNG charts here instead of DIR")
    p.add_argument("--real-flight", action="store_true",
                   help="instead: each method's RMS error on scenes/real-flight.toml into DIR/real-flight.md")
    add_cluster_arguments(p, "configurations")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _directory(path: Path, option: str) -> Path:
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    return path


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (for the generated documents)."""
    words = ["rig", "bench"] + (["--real-flight"] if args.real_flight else []) + (["--quick"] if args.quick else [])
    words += ["-o", str(args.output)] + (["--figures", str(args.figures)] if args.figures else [])
    return " ".join(shlex.quote(w) for w in words)


def run(args: argparse.Namespace) -> int:
    where = where_from_args(args)
    out = _directory(args.output, "-o")
    figures = _directory(args.figures, "--figures") if args.figures else out
    command = _command(args)
    if args.real_flight:
        from bench.real_flight import write_real_flight

        path = write_real_flight(out, command, progress=not args.quiet, where=where)
        print(f"{path}: written")
        return 0
    from bench.benchmark import run_bench, write_results
    from bench.charts import write_charts
    from bench.summary import summary_markdown

    records = run_bench(args.quick, progress=not args.quiet, where=where)
    write_results(records, out / "results.json")
    charts = write_charts(records, figures)
    (out / "summary.md").write_text(summary_markdown(records, command, charts, out / "summary.md"), encoding="utf-8")
    for path in [out / "results.json", out / "summary.md", *charts]:
        print(f"{path}: written")
    return 0
