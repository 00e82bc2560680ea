"""Long logs in spans: where a log may be cut for methods whose state allows it
(`MethodSpec.restarts`), so that each span is a task of its own, and the files the spans write
before they are joined into the log's one output (docs/cluster.md, "Spans of a long log")."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from daq.layout import LogReader

PROBE_ROWS = 4096
"""Sample times read at a time when looking for the next row a span may start at."""

Restarts = Callable[[np.ndarray], np.ndarray]
"""For consecutive sample times, True where a fresh estimator may start (a method's
`MethodSpec.restarts` with its parameters bound)."""


def cut_rows(src: Path, rules: list[Restarts], span_s: float) -> list[tuple[int, int]]:
    """(start, stop) rows of consecutive spans of about `span_s` seconds covering the log, each
    starting at a row every rule allows (the first at row 0)."""
    with LogReader(src) as log:
        n = log.n_samples
        if n < 2:
            return [(0, n)]
        t = log.column("samples/t", 0, 1)[0], log.column("samples/t", n - 1, n)[0]
        rows = int(span_s * (n - 1) / (t[1] - t[0])) if t[1] > t[0] else n
        cuts = [0]
        for nominal in range(max(rows, 1), n, max(rows, 1)):
            row = _first_start(log, rules, max(nominal, cuts[-1] + 1), n)
            if row is None:
                break
            cuts.append(row)
    return list(zip(cuts, cuts[1:] + [n]))


def _first_start(log: LogReader, rules: list[Restarts], row: int, n: int) -> int | None:
    """The first row at or after `row` where every rule allows a start, or None before the end."""
    while row < n:
        stop = min(row + PROBE_ROWS, n)
        t = log.column("samples/t", row - 1, stop)  # with the row before: a rule needs it
        ok = np.logical_and.reduce([rule(t) for rule in rules])
        hits = np.flatnonzero(ok[1:])
        if len(hits):
            return row + int(hits[0])
        row = stop
    return None


def part_path(dst: Path, index: int) -> Path:
    """Where span `index` of the output `dst` is written until the spans are joined."""
    return dst.with_name(f".{dst.name}.span-{index:05d}")
