"""`rig calibrate`: sweep the discs through a schedule of speeds with the rig at rest (or read
recorded sweeps), fit every disc's radius, scale error, bias and phase offset, and write a
calibration file. An unreliable fit is reported (exit status 3) and not written."""
from __future__ import annotations

import argparse
import datetime as dt
import math
import sys
from pathlib import Path

from daq.calfile import write_calibration
from daq.calsweep import record_sweep
from daq.layout import LogReader, LogWriter, software_version
from drivers import open_rig
from estimator.calibration import FitResult, Sweep, default_disc_rates, fit_calibration, schedule
from rigcore.batch import SampleBatch
from rigcore.config import positive
from rigcore.constants import AXES, STANDARD_GRAVITY_M_S2
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo

HELP = "calibrate the rig at rest: per-disc radius, scale factor, bias and encoder phase offset"
EXIT_UNRELIABLE = 3
"""Exit status of a sweep whose fit is not reliable (the rig moved, too few speeds, ...)."""
SESSION_KIND = "calibration-sweep"


def _rate_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated rates in rad/s, got {text!r}") from None
    if not values or not all(math.isfinite(v) and v != 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-zero rates in rad/s, got {text!r}")
    return values


def _attitude(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        roll, pitch = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROLL,PITCH in degrees, got {text!r}") from None
    if not (math.isfinite(roll) and math.isfinite(pitch) and abs(pitch) <= 90):
        raise argparse.ArgumentTypeError(f"expected finite ROLL,PITCH with |PITCH| <= 90, got {text!r}")
    return roll, pitch


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", metavar="URL", help="serial port or pyserial URL of the rig")
    src.add_argument("--can", metavar="INTERFACE:CHANNEL", help="python-can interface and channel, e.g. socketcan:can0")
    src.add_argument("--from-log", action="append", type=Path, metavar="RUN.h5",
                     help="fit recorded sweeps instead (repeat: one log per pose)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CAL.toml", help="calibration file to write")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--g", dest="gravity_m_s2", type=positive, default=STANDARD_GRAVITY_M_S2, metavar="M_S2",
                   help=f"local gravity, m/s^2 (default {STANDARD_GRAVITY_M_S2})")
    p.add_argument("--speeds", type=_rate_list, metavar="LIST",
                   help="comma-separated |rates| in rad/s, each run both ways (default: 5 levels up to the "
                        "fastest that keeps the readings inside the full scale)")
    p.add_argument("--dwell-s", type=positive, default=2.0, metavar="S",
                   help="time held at each rate once the discs have settled (default 2)")
    p.add_argument("--attitude", action="append", type=_attitude, metavar="ROLL,PITCH",
                   help="the rig's attitude in degrees during the sweep, if known (repeat: one per --from-log); "
                        "without it the attitude is fitted, which needs two or more poses")
    p.add_argument("--log", type=Path, metavar="SWEEP.h5", help="also record the sweep into an HDF5 log")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    for path in (args.output, args.log):
        if path is not None and path.exists() and not args.overwrite:
            raise UserError(f"{path}: file exists (use --overwrite to replace it)")
        if path is not None and not path.parent.is_dir():
            raise UserError(f"{path}: folder {path.parent} does not exist")
    if args.from_log:
        if args.log is not None or args.speeds is not None:
            raise UserError("--log and --speeds are for a live sweep, not with --from-log")
        rig, sweeps = _sweeps_from_logs(args.from_log, args.attitude)
    else:
        rig, sweeps = _live_sweep(args)
    result = fit_calibration(sweeps, rig, args.gravity_m_s2)
    _report(result)
    if not result.reliable:
        for problem in result.problems:
            print(f"rig calibrate: unreliable: {problem}", file=sys.stderr)
        print(f"rig calibrate: {args.output} not written", file=sys.stderr)
        return EXIT_UNRELIABLE
    created = dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    cal = result.calibration(rig.serial_number, created, rig.radius_m, software_version())
    write_calibration(args.output, cal, overwrite=args.overwrite)
    print(f"{args.output}: calibration of rig {rig.serial_number} written")
    return 0


def _live_sweep(args: argparse.Namespace) -> tuple[RigInfo, list[Sweep]]:
    attitudes = args.attitude or [None]
    if len(attitudes) != 1:
        raise UserError("--attitude: a live sweep is one pose; give it once")
    spec = args.port if args.port is not None else f"can:{args.can}"
    with open_rig(spec) as rig:
        info = rig.identify()
        levels = args.speeds or default_disc_rates(info, args.gravity_m_s2)
        for s in levels:
            if abs(s) > info.max_rate_rad_s:
                raise UserError(f"--speeds: {abs(s):g} rad/s is beyond the rig's limit of {info.max_rate_rad_s:g}")
        rates = schedule(levels)
        if not args.quiet:
            print(f"rig calibrate: {len(rates)} steps, each held {args.dwell_s:g} s of the rig's clock once the "
                  f"discs have settled ({len(rates) * args.dwell_s:g} s and more)", file=sys.stderr, flush=True)
        session = {"kind": SESSION_KIND, "disc_rates_rad_s": rates, "dwell_s": args.dwell_s,
                   "attitude_deg": None if attitudes[0] is None else list(attitudes[0]), "port": spec}
        progress = (lambda i, n, rate: None) if args.quiet else _step
        if args.log is None:
            batch = record_sweep(rig, rates, args.dwell_s, on_step=progress)
        else:
            batch = _record_logged(rig, info, rates, args, session, progress)
    if not args.quiet:
        print(f"rig calibrate: sweep done ({len(batch)} samples); fitting", file=sys.stderr, flush=True)
    return info, [Sweep(batch, attitudes[0])]


def _step(i: int, n: int, rate_rad_s: float) -> None:
    print(f"rig calibrate: step {i + 1}/{n}: discs to {rate_rad_s:+g} rad/s", file=sys.stderr, flush=True)


def _record_logged(rig, info: RigInfo, rates: list[float], args, session: dict, progress) -> SampleBatch:
    with LogWriter(args.log, source="acquire", attrs={"rig": info.to_dict(), "session": session},
                   overwrite=args.overwrite) as log:
        log.add_event("stream_start")
        batch = record_sweep(rig, rates, args.dwell_s, on_batch=log.append, on_step=progress,
                             on_command=lambda t, r: log.add_event("speed_command", t_s=t, disc_rates_rad_s=list(r)))
        log.add_event("stream_stop")
    return batch


def _sweeps_from_logs(paths: list[Path], attitudes) -> tuple[RigInfo, list[Sweep]]:
    if attitudes is not None and len(attitudes) != len(paths):
        raise UserError(f"--attitude: given {len(attitudes)} time(s) for {len(paths)} --from-log sweep(s); "
                        "give it once per log or not at all")
    rig, sweeps = None, []
    for i, path in enumerate(paths):
        with LogReader(path) as log:
            info = log.rig_info
            if info is None:
                raise UserError(f"{path}: the log has no rig description (attribute 'rig')")
            if rig is not None and info.serial_number != rig.serial_number:
                raise UserError(f"{path}: a sweep of rig {info.serial_number!r}, the others are of "
                                f"{rig.serial_number!r}")
            rig = rig or info
            batch = SampleBatch.concat(list(log.iter_batches()))
            session = log.attr("session") or {}
        attitude = attitudes[i] if attitudes is not None else _logged_attitude(session, path)
        sweeps.append(Sweep(batch, attitude))
    return rig, sweeps


def _logged_attitude(session, path: Path) -> tuple[float, float] | None:
    """The attitude recorded with a sweep (`rig calibrate --attitude ... --log`), if any."""
    att = session.get("attitude_deg") if isinstance(session, dict) else None
    if att is None:
        return None
    try:
        roll, pitch = (float(v) for v in att)
    except (TypeError, ValueError):
        raise UserError(f"{path}: session attitude_deg is not [roll, pitch]") from None
    return roll, pitch


def _report(result: FitResult) -> None:
    """The fitted values with their 1-sigma uncertainties, and any warnings."""
    if result.discs is not None:
        print(f"{'disc':<5}{'radius mm':>22}{'scale error ppm':>22}{'bias m/s^2':>24}{'phase deg':>22}{'resid':>9}")
        for axis, c in zip(AXES, result.discs):
            print(f"{axis:<5}{_pm(c.radius_m * 1e3, c.radius_sigma_m * 1e3, 6):>22}"
                  f"{_pm(c.scale_error * 1e6, c.scale_error_sigma * 1e6, 1):>22}"
                  f"{_pm(c.bias_m_s2, c.bias_sigma_m_s2, 6):>24}"
                  f"{_pm(math.degrees(c.phase_offset_rad), math.degrees(c.phase_offset_sigma_rad), 4):>22}"
                  f"{c.residual_rms_m_s2:>9.2g}")
    if result.summary is not None:
        s = result.summary
        att = "; ".join(f"roll {r:.3f} pitch {p:.3f}" + (f" (+- {sr:.3f}, {sp:.3f})" if sr or sp else "")
                        for (r, p), (sr, sp) in zip(s.attitudes_deg, s.attitudes_sigma_deg))
        print(f"{s.poses} pose(s) ({'given' if s.attitude_known else 'fitted'}: {att}), {s.dwells} dwells, "
              f"{s.samples} samples, window scatter {s.reduced_chi2:.2f} x noise")
    for w in result.warnings:
        print(f"rig calibrate: warning: {w}", file=sys.stderr)


def _pm(value: float, sigma: float, digits: int) -> str:
    return f"{value:.{digits}f} +- {sigma:.{digits}f}" if math.isfinite(sigma) else f"{value:.{digits}f} +- inf"
