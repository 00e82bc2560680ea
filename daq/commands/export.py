"""`rig export`: a log (or a reprocessing output) into a format other tools read, chosen by the
output's suffix: .mcap (Foxglove), .parquet (Arrow, pandas), .nc (netCDF4, xarray), .csv."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from tqdm import tqdm

from daq.export.formats import ONE_TABLE, WRITERS
from daq.export.tables import ExportSource, Table
from rigcore.errors import UserError

HELP = "export a log or an estimates file to MCAP, Parquet, netCDF or CSV (format from the suffix)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, metavar="LOG.h5", help="HDF5 log (rig sim, rig acquire) or estimates file "
                   "(rig reprocess)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT",
                   help="output file: .mcap, .parquet, .nc or .csv")
    p.add_argument("--table", metavar="NAME",
                   help=".parquet and .csv hold one table: samples (a log's default), events, or an estimator "
                        "method (an estimates file's default when it holds one)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def output_format(out: Path) -> str:
    suffix = out.suffix.lower()
    if suffix not in WRITERS:
        raise UserError(f"-o {out}: unknown format {suffix or '(no suffix)'!r} "
                        f"(use {', '.join(WRITERS)})")
    return suffix


def _check_output(log: Path, out: Path, overwrite: bool) -> None:
    if out.is_dir():
        raise UserError(f"-o {out}: is a directory")
    if out.exists() and log.exists() and os.path.samefile(out, log):
        raise UserError(f"-o {out}: is the input file (an export never modifies its input)")
    if out.exists() and not overwrite:
        raise UserError(f"-o {out}: file exists (use --overwrite to replace it)")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise UserError(f"-o {out}: folder {folder} does not exist")


def chosen_tables(src: ExportSource, fmt: str, name: str | None) -> list[Table]:
    """Every table for .mcap and .nc; one for .parquet and .csv."""
    if fmt not in ONE_TABLE:
        if name is not None:
            raise UserError(f"--table: applies to .parquet and .csv ({fmt} holds every table)")
        return src.tables
    if name is not None:
        return [src.table(name)]
    if src.kind == "log":
        return [src.table("samples")]
    if len(src.tables) == 1:
        return src.tables
    raise UserError(f"{src.path}: holds the estimates of several methods: choose one with --table "
                    f"({', '.join(t.name for t in src.tables)})")


def export(log: Path, out: Path, *, table: str | None = None, overwrite: bool = False,
           progress: bool = True) -> list[Table]:
    """Write `out` from `log`; returns the tables written. The output appears only once
    complete (written under a temporary name beside it, then renamed); the input is only read."""
    fmt = output_format(out)
    _check_output(log, out, overwrite)
    with ExportSource(log) as src:
        tables = chosen_tables(src, fmt, table)
        tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
        try:
            with tqdm(total=sum(t.n_rows for t in tables), unit="rows", unit_scale=True, leave=False,
                      disable=None if progress else True, desc=out.name) as bar:
                WRITERS[fmt](src, tables, tmp, bar.update)
            os.replace(tmp, out)
        except OSError as exc:
            raise UserError(f"-o {out}: cannot write ({exc.strerror or exc})") from None
        finally:
            tmp.unlink(missing_ok=True)
    return tables


def run(args: argparse.Namespace) -> int:
    tables = export(args.log, args.output, table=args.table, overwrite=args.overwrite, progress=not args.quiet)
    print(f"{args.output}: " + ", ".join(f"{t.name} ({t.n_rows} rows)" for t in tables))
    return 0
