"""`scripts/paper_figures`: run the Table 1 scene and three rate-table scenes through `rig sim` and
`rig reprocess`, then write the figures and docs/paper-reproduction.md from the numbers."""
from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

import tomli_w

from daq.cli import main as rig
from daq.commands.reprocess import reprocess_file

from .figures import fig_accel, fig_error, fig_indices, fig_noise, fig_rate
from .numbers import CALIBRATION_S, ROOT, TABLE1, load_run, rate_numbers, rate_scene_toml, table1_numbers
from .report import write_doc


def run_rig(argv: list[str]) -> None:
    status = rig(argv)
    if status != 0:
        sys.exit(f"paper_figures: rig {shlex.join(argv)} failed (status {status})")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="scripts/paper_figures", description=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "docs", metavar="DIR",
                    help="where paper-reproduction.md and figures/ go (default docs)")
    ap.add_argument("--duration", type=float, metavar="S", help="length of the Table 1 run (default the scene's)")
    ap.add_argument("--work", type=Path, metavar="DIR", help="keep the logs and estimates here (default a temp dir)")
    args = ap.parse_args(argv)
    if args.duration is not None and not args.duration > 1.0:
        ap.error("--duration must be more than 1 s")
    command = shlex.join(["scripts/paper_figures", *argv])
    t0 = time.perf_counter()
    figures = args.out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="paper_figures-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        log, est = work / "table1.h5", work / "table1.est.h5"
        run_rig(["sim", str(TABLE1), "-o", str(log), "--quiet", "--overwrite",
                 *(["--duration", repr(args.duration)] if args.duration else [])])
        run_rig(["reprocess", str(log), "--method", "quarter-turn", "--method", "strapdown", "-o", str(est),
                 "--quiet", "--overwrite"])
        run1 = load_run(log, est, ["quarter-turn", "strapdown"])
        rate_runs, rate_scene = [], {}
        for axis in "xyz":
            rate_scene = rate_scene_toml(axis)
            toml, rlog, rest = work / f"rate-{axis}.toml", work / f"rate-{axis}.h5", work / f"rate-{axis}.est.h5"
            toml.write_text(tomli_w.dumps(rate_scene))
            run_rig(["sim", str(toml), "-o", str(rlog), "--quiet", "--overwrite"])
            reprocess_file(rlog, rest, ["quarter-turn"], {"calibration_s": CALIBRATION_S}, overwrite=True,
                           progress=False)
            rate_runs.append(load_run(rlog, rest, ["quarter-turn"]))
    n = table1_numbers(run1)
    rate = rate_numbers(rate_runs)
    fig_accel(run1, n, figures / "paper-accel.png")
    fig_error(n, figures / "paper-error.png")
    fig_noise(n, figures / "paper-noise.png")
    fig_indices(n, figures / "paper-sample-indices.png")
    fig_rate(rate, figures / "paper-rate.png")
    doc = args.out / "paper-reproduction.md"
    write_doc(doc, n, rate, run1.scene, rate_scene, command, time.perf_counter() - t0)
    print(f"wrote {doc} and {figures}/paper-*.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
