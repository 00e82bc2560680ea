"""`rig plot`: draw a log's channels, disc speeds and estimates (against truth where known)."""
from __future__ import annotations

import argparse
from pathlib import Path

from daq.plotting import plot_log
from rigcore.errors import UserError

HELP = "draw a log (channels, disc speeds, estimates against truth) into an image file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, metavar="RUN.h5", help="HDF5 log (rig sim or rig acquire)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.png",
                   help="image file; the format follows the suffix (.png, .pdf, .svg; none: .png); an "
                        "existing folder: RUN.png in it")
    p.add_argument("--estimates", type=Path, metavar="EST.h5", help="a rig reprocess output to draw too")
    p.add_argument("--truth", type=Path, metavar="SIM.h5",
                   help="take the truth from a rig sim log of the same scene and seed (rows matched by "
                        "sequence number)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing image")


def image_path(output: Path, log: Path) -> Path:
    """The file `-o` names: in an existing folder, the log's name as a PNG; without a suffix,
    a PNG (as matplotlib would write it, said here so that the printed name is the file's)."""
    if output.is_dir():
        return output / (log.stem + ".png")
    return output if output.suffix else output.with_suffix(".png")


def run(args: argparse.Namespace) -> int:
    out = image_path(args.output, args.log)
    if out.exists() and not args.overwrite:
        raise UserError(f"-o {out}: file exists (use --overwrite to replace it)")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise UserError(f"-o {out}: folder {out.parent} does not exist")
    try:
        panels = plot_log(args.log, out, estimates_path=args.estimates, truth_path=args.truth)
    except ValueError as exc:  # matplotlib: unknown image format
        raise UserError(f"-o {out}: {exc}") from None
    except OSError as exc:
        raise UserError(f"-o {out}: cannot write ({exc.strerror or exc})") from None
    print(f"{out}: {', '.join(panels)}")
    return 0
