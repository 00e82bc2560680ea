"""The `rig` command: dispatches to one module per subcommand and turns user errors into one
line on stderr and exit status 2."""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from typing import NoReturn

from rigcore.errors import UserError

SUBCOMMANDS = {
    "sim": "daq.commands.sim",
    "reprocess": "daq.commands.reprocess",
    "inspect": "daq.commands.inspect",
    "recover": "daq.commands.recover",
    "calibrate": "daq.commands.calibrate",
    "acquire": "daq.commands.acquire",
    "plot": "daq.commands.plot",
    "view": "daq.commands.view",
    "export": "daq.commands.export",
    "mock": "mock_hw.cli",
    "bench": "daq.commands.bench",
}
"""Subcommand name -> module; the module is imported only to build the parser."""


NEGATIVE_NUMBER = re.compile(r"^-\.?\d")
"""An argument that starts like a negative number is a value, not an option: `--speed -1e9`,
`--speeds -100,100,100` (argparse before Python 3.13 takes only `-5` and `-.5` as numbers)."""


class _Parser(argparse.ArgumentParser):
    """argparse that exits with status 2 and a one-line message (argparse's own convention), and
    reads negative numbers of any form as values."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `only`, just that subcommand's module is imported (faster start-up)."""
    parser = _Parser(prog="rig", description="Bench software for the rotating-accelerometer IMU rig.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, module_name in SUBCOMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name)
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    first = argv[0] if argv else None
    args = build_parser(first if first in SUBCOMMANDS else None).parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"rig {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `rig inspect run.h5 | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
