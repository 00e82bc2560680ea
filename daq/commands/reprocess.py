"""`rig reprocess`: run estimators over recorded logs in chunks, into new estimate files."""
from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from cluster import add_arguments as add_cluster_arguments, where_from_args
from daq.calfile import calibration_json, load_for_rig, read_calibration
from daq.layout import EstimatesWriter, LogReader
from daq.logfiles import check_output
from daq.reprocess_tasks import LogJob, execute, note, spans_of
from estimator import Inputs, make_estimator, make_params, method_names, method_params, method_spec
from estimator.calibration import apply_calibration, calibrated_rig_info, check_rig
from estimator.params import parse_assignments
from rigcore.errors import UserError
from rigcore.paths import check_input_file

HELP = "run estimators over recorded logs; writes one estimates file per input"

CHUNK_ROWS = 65536
DEFAULT_METHOD = "smoother"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", type=Path, metavar="RUN.h5", help="input logs (never modified)")
    p.add_argument("--method", action="append", choices=method_names(), metavar="M",
                   help=f"estimator, repeatable: {', '.join(method_names())} (default {DEFAULT_METHOD})")
    p.add_argument("--window-turns", type=int, metavar="K", help="window length in whole disc turns")
    p.add_argument("--rate", type=float, metavar="HZ", help="output rate of windowed methods")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="any estimator parameter (docs/estimators.md), repeatable; goes to the methods that have it")
    p.add_argument("-o", "--output", type=Path,
                   help="output file (one input) or existing directory (several); default RUN.est.h5 beside each input")
    add_cluster_arguments(p, "logs")
    p.add_argument("--span-s", type=float, metavar="S",
                   help="also split each log into spans of about S seconds, a task each, where every method allows "
                        "it (strapdown: docs/cluster.md); default: one task per log")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--cal", type=Path, metavar="CAL.toml",
                   help="apply this calibration (from rig calibrate) to the samples and the rig description")


def _params(args: argparse.Namespace) -> dict:
    params = parse_assignments(args.param)
    if args.window_turns is not None:
        if args.window_turns < 1:
            raise UserError("--window-turns must be at least 1")
        params["window_turns"] = args.window_turns
    if args.rate is not None:
        if not args.rate > 0:
            raise UserError("--rate must be positive")
        params["rate_hz"] = args.rate
    return params


SOURCES = {Inputs.DISCS: "samples", Inputs.FIXED: "reference"}
"""The log's accelerometer columns (`LogReader.iter_batches(accel_from=...)`) for each kind of input."""


def _source(method: str) -> str:
    return SOURCES[method_spec(method).inputs]


def _for_method(method: str, params: dict) -> dict:
    """The parameters that `method` has (one option may serve several methods)."""
    names = {p.name for p in method_params(method)}
    return {k: v for k, v in params.items() if k in names}


def _check_params(methods: list[str], params: dict) -> None:
    known = {p.name for m in methods for p in method_params(m)}
    for name in params:
        if name not in known:
            option = {"window_turns": "--window-turns", "rate_hz": "--rate"}.get(name, f"--param {name}")
            raise UserError(f"{option}: not a parameter of {', '.join(methods)} (theirs: {', '.join(sorted(known))})")


def _outputs(args: argparse.Namespace) -> list[Path]:
    if args.output is None:
        return [p.with_name(p.stem + ".est.h5") for p in args.inputs]
    if len(args.inputs) == 1 and not args.output.is_dir():
        return [args.output]
    if not args.output.is_dir():
        raise UserError(f"{args.output}: with several inputs, -o must be an existing directory")
    return [args.output / (p.stem + ".est.h5") for p in args.inputs]


def _check_distinct(inputs: list[Path], outputs: list[Path]) -> None:
    """Two inputs must not share an output (a/run.h5 and b/run.h5 into one folder)."""
    first: dict[Path, Path] = {}
    for src, dst in zip(inputs, outputs):
        other = first.setdefault(dst.resolve(), src)
        if other is not src:
            raise UserError(f"{other} and {src} would both be written to {dst}: reprocess them into different "
                            "folders, or one at a time with -o FILE")


def _warn(message: str) -> None:
    print(f"rig reprocess: warning: {message}", file=sys.stderr)


def reprocess_file(src: Path, dst: Path, methods: list[str], params: dict, *,
                   overwrite: bool = False, progress: bool = True, calibration: Path | None = None,
                   rows: tuple[int, int] | None = None, verify: bool = True,
                   warn: Callable[[str], None] = _warn) -> dict[str, int]:
    """Stream `src` (or its `rows` start to stop) through each method into `dst`; returns
    estimates written per method. With `calibration` (a calibration file of the log's rig), the
    samples the estimators see are calibrated (not the fixed accelerometers of the reference,
    which have no discs). A damaged log (a chunk whose checksum fails) is refused before any
    work, unless `verify` is off (a span other than a log's first: that one verifies)."""
    counts = {m: 0 for m in methods}
    with LogReader(src) as log:
        if log.warning:
            warn(log.warning)
        if verify:
            log.verify(progress=progress)
        rig = log.rig_info
        if rig is None:
            raise UserError(f"{src}: the log has no rig description (attribute 'rig')")
        cal = load_for_rig(calibration, rig) if calibration is not None else None
        est_rig = calibrated_rig_info(rig, cal) if cal is not None else rig
        estimators = {m: make_estimator(m, est_rig if _source(m) == "samples" else rig, **_for_method(m, params))
                      for m in methods}
        attrs = {"input": str(src), "methods": methods, "parameters": params, "rig": rig.to_dict()}
        if cal is not None:
            attrs["calibration"] = calibration_json(cal)
        sources = {_source(m) for m in methods}
        start, stop = rows or (0, log.n_samples)
        streams = {src_name: log.iter_batches(CHUNK_ROWS, start, stop, accel_from=src_name) for src_name in sources}
        if cal is not None and "samples" in streams:
            streams["samples"] = (apply_calibration(b, cal) for b in streams["samples"])
        with EstimatesWriter(dst, methods=methods, attrs=attrs, overwrite=overwrite) as out, \
                tqdm(total=stop - start, unit="samples", unit_scale=True,
                     disable=None if progress else True, desc=src.name, leave=False) as bar:
            for chunk in zip(*streams.values()):
                batches = dict(zip(streams, chunk))
                for method, est in estimators.items():
                    e = est.update(batches[_source(method)])
                    out.append(method, e)
                    counts[method] += len(e.t_s)
                bar.update(len(chunk[0]))
            for method, est in estimators.items():
                e = est.finish()
                out.append(method, e)
                counts[method] += len(e.t_s)
                for notice in est.notices:
                    warn(f"{src.name}: {method}: {notice}")
    return counts


def _log_task(src: Path, dst: Path, options: dict, *, methods: list[str], params: dict,
              calibration: Path | None) -> tuple[dict, list[str]]:
    """One task: a log, or a span of it, into `dst`; its counts and the warnings it had."""
    warnings: list[str] = []
    counts = reprocess_file(src, dst, methods, params, calibration=calibration, warn=warnings.append, **options)
    return counts, warnings


def log_work(methods: list[str], params: dict, calibration: Path | None = None) -> Callable:
    """The task function of a reprocessing run: `work(src, dst, options)` (picklable, for workers)."""
    return functools.partial(_log_task, methods=methods, params=params, calibration=calibration)


def _restart_rules(methods: list[str], params: dict, span_s: float | None) -> list | None:
    """The methods' restart rules for --span-s, or None: logs are processed whole."""
    if span_s is None:
        return None
    if not span_s > 0:
        raise UserError("--span-s must be positive")
    whole = [m for m in methods if method_spec(m).restarts is None]
    if whole:
        note("rig reprocess", f"--span-s: {', '.join(whole)} needs each log whole (its state spans the record): "
                              "one task per log")
        return None
    return [functools.partial(method_spec(m).restarts, make_params(m, **_for_method(m, params))) for m in methods]


def run(args: argparse.Namespace) -> int:
    methods = list(dict.fromkeys(args.method or [DEFAULT_METHOD]))
    where = where_from_args(args)
    params = _params(args)
    _check_params(methods, params)
    outputs = _outputs(args)
    _check_distinct(args.inputs, outputs)
    for src, dst in zip(args.inputs, outputs):
        check_input_file(src)
        check_output(dst, args.overwrite)
        if dst.resolve() == src.resolve():
            raise UserError(f"{dst}: the output would replace the input")
    if args.cal is not None:  # a bad file, or one of another rig, is refused before any work
        cal = read_calibration(args.cal)
        for src in args.inputs:
            with LogReader(src) as log:
                if log.rig_info is not None:
                    check_rig(cal, log.rig_info, f"{args.cal} (for {src})")
    rules = _restart_rules(methods, params, args.span_s)
    jobs = [LogJob(src, dst, spans_of(src.absolute(), rules, args.span_s)) for src, dst in zip(args.inputs, outputs)]
    work = log_work(methods, params, args.cal.absolute() if args.cal is not None else None)
    return execute(jobs, where, work, overwrite=args.overwrite, progress=not args.quiet)
