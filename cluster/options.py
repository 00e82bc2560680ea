"""The command-line options that say where a command's tasks run: `-j N` and `--scheduler`."""
from __future__ import annotations

import argparse

from .backend import Where


def add_arguments(p: argparse.ArgumentParser, unit: str) -> None:
    """-j N and --scheduler ADDRESS; `unit` names what a task is (e.g. "logs")."""
    p.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                   help=f"{unit} processed in parallel by N worker processes of this machine (Dask; default 1: "
                        "in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"process the {unit} on a Dask cluster: its scheduler's tcp://HOST:PORT or scheduler file "
                        "(docs/cluster.md)")


def where_from_args(args: argparse.Namespace) -> Where:
    return Where(scheduler=args.scheduler, jobs=args.jobs)
