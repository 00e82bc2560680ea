"""The tables a log (or a reprocessing output) exports as, with one set of column names and units
shared by every export format and by `daq.load_log` (docs/hdf5-layout.md, "Exported names").

A log gives the table `samples` (dimension `time`), `events` (dimension `event`) and one table
per estimator method M (dimension `M_time`, columns prefixed `M_`); an estimates file gives only
the method tables. Names carry their unit (`accel_x_m_s2`); `units` is the UDUNITS spelling.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from daq.layout import ESTIMATES_FORMAT_NAME, LogReader, estimate_methods_in, read_estimates
from rigcore.constants import AXES
from rigcore.errors import LogFormatError

UNIT_SUFFIX = {"s": "s", "m/s^2": "m_s2", "rad": "rad", "rad/s": "rad_s"}
UDUNITS = {"s": "s", "m/s^2": "m s-2", "rad": "rad", "rad/s": "rad s-1", "1": "1", "": ""}


@dataclass(frozen=True)
class Column:
    """One exported column: where it comes from in the HDF5 file and what it means."""

    name: str
    source: str
    """Dataset below the table's group, e.g. 'accel'."""
    axis: int | None
    """Column of an (N, 3) dataset, or None for a 1-D one."""
    units: str
    """UDUNITS spelling ('m s-2'); '' for text."""
    long_name: str
    dtype: str


@dataclass(frozen=True)
class Table:
    """Rows of one kind: `samples`, `events`, or an estimator method's estimates."""

    name: str
    dim: str
    group: str
    """HDF5 group the columns come from ('samples', 'events', 'estimates/demod')."""
    columns: tuple[Column, ...]
    n_rows: int
    method: str | None = None

    @property
    def time_column(self) -> str:
        return self.columns[0].name


def safe_name(method: str) -> str:
    """A method name as a variable-name prefix ('quarter-turn' -> 'quarter_turn')."""
    return re.sub(r"\W", "_", method)


def _vector(prefix: str, source: str, unit: str, what: str, of: str) -> list[Column]:
    """Three columns `prefix_x_UNIT`, `prefix_y_UNIT`, `prefix_z_UNIT` of an (N, 3) dataset."""
    return [Column(f"{prefix}_{a}_{UNIT_SUFFIX[unit]}", source, i, UDUNITS[unit], f"{what}, {of} {a.upper()}", "f8")
            for i, a in enumerate(AXES)]


def sample_columns(has_truth: bool, has_reference: bool) -> tuple[Column, ...]:
    cols = [Column("time", "t", None, "s", "device time of the sample, unwrapped", "f8")]
    cols += _vector("accel", "accel", "m/s^2", "accelerometer reading", "disc about")
    cols += _vector("angle", "angle", "rad", "encoder angle of the disc relative to the body", "disc about")
    cols += _vector("disc_rate", "disc_rate", "rad/s", "measured signed disc rate relative to the body", "disc about")
    cols += [Column("seq", "seq", None, "1", "sample sequence number within its segment", "i8"),
             Column("segment", "segment", None, "1", "segment index (one more after each reboot or reconnection)",
                    "i4")]
    if has_truth:
        cols += _vector("truth_accel", "../truth/accel", "m/s^2", "true body specific force (with gravity)",
                        "body axis")
        cols += _vector("truth_omega", "../truth/omega", "rad/s", "true body rate", "body axis")
    if has_reference:
        cols += _vector("fixed_accel", "../reference/fixed_accel", "m/s^2",
                        "the same accelerometer fixed along the body (strapdown reference)", "body axis")
    return tuple(cols)


def estimate_columns(method: str) -> tuple[Column, ...]:
    p = safe_name(method)
    cols = [Column(f"{p}_time", "t", None, "s", f"{method}: time the estimate refers to (device clock)", "f8")]
    cols += _vector(f"{p}_accel", "accel", "m/s^2", f"{method}: estimated body specific force (NaN if invalid)",
                    "body axis")
    cols += _vector(f"{p}_omega", "omega", "rad/s", f"{method}: estimated body rate (NaN if not estimated)",
                    "body axis")
    cols += [Column(f"{p}_valid", "valid", None, "1", f"{method}: 1 if the estimate is valid", "u1"),
             Column(f"{p}_reason", "reason", None, "1", f"{method}: why the estimate is invalid (bit flags)", "u4")]
    return tuple(cols)


EVENT_COLUMNS = (
    Column("event_time", "t", None, "s", "device time of the event (NaN if unknown)", "f8"),
    Column("event_host_time", "host_time", None, "s", "host clock (Unix time) of the event", "f8"),
    Column("event_kind", "kind", None, "", "event kind (docs/acquisition.md)", "str"),
    Column("event_detail", "detail", None, "", "the event's details, a JSON object", "str"),
)


def reason_flags() -> tuple[list[int], str]:
    """CF `flag_masks` and `flag_meanings` of the `reason` bit flags (estimator.flags.Invalid)."""
    from estimator.flags import Invalid

    return [int(f) for f in Invalid], " ".join(f.name.lower() for f in Invalid)


class ExportSource:
    """A log or an estimates file, read table by table in row ranges. Read-only: the file is
    opened for reading (as a SWMR reader where a writer still has it)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._log: LogReader | None = None
        self._estimates: dict[str, dict[str, np.ndarray]] = {}
        if _format_of(self.path) == ESTIMATES_FORMAT_NAME:
            self.kind = "estimates"
            self._estimates = {m: read_estimates(self.path, m) for m in estimate_methods_in(self.path)}
            with h5py.File(self.path, "r") as f:
                self.attrs = {k: _attr_value(v) for k, v in f.attrs.items()}
        else:
            self.kind = "log"
            self._log = LogReader(self.path)
            self.attrs = self._log.attrs
            self._estimates = {m: self._log.estimates(m) for m in self._log.estimate_methods()}
        self.tables = self._tables()

    def _tables(self) -> list[Table]:
        out = []
        if self._log is not None:
            log = self._log
            out.append(Table("samples", "time", "samples", sample_columns(log.has_truth, log.has_reference),
                             log.n_samples))
        for m, e in self._estimates.items():
            out.append(Table(safe_name(m), f"{safe_name(m)}_time", f"estimates/{m}", estimate_columns(m),
                             len(e["t"]), method=m))
        if self._log is not None:
            out.append(Table("events", "event", "events", EVENT_COLUMNS, self._n_events()))
        return out

    def _n_events(self) -> int:
        try:
            return min(len(self._log.column(f"events/{c.source}")) for c in EVENT_COLUMNS)
        except LogFormatError:
            return 0

    @property
    def log(self) -> LogReader:
        """The log's reader (a log, not an estimates file)."""
        if self._log is None:
            raise LogFormatError(f"{self.path}: an estimates file, not a log")
        return self._log

    def table(self, name: str) -> Table:
        for t in self.tables:
            if t.name == name:
                return t
        raise LogFormatError(f"{self.path}: has no table {name!r} (tables: {', '.join(t.name for t in self.tables)})")

    def read(self, table: Table, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        """The table's columns for rows [start, stop), by exported name."""
        stop = table.n_rows if stop is None else min(stop, table.n_rows)
        raw: dict[str, np.ndarray] = {}
        out = {}
        for c in table.columns:
            if c.source not in raw:
                raw[c.source] = self._dataset(table, c.source, start, stop)
            values = raw[c.source] if c.axis is None else raw[c.source][:, c.axis]
            if c.dtype == "str":
                values = np.array([v.decode("utf-8", errors="replace") for v in values], dtype=str)
            out[c.name] = values
        return out

    def iter_chunks(self, table: Table, chunk_rows: int = 65536) -> Iterator[dict[str, np.ndarray]]:
        for a in range(0, table.n_rows, chunk_rows):
            yield self.read(table, a, a + chunk_rows)

    def _dataset(self, table: Table, source: str, start: int, stop: int) -> np.ndarray:
        if table.method is not None:
            return self._estimates[table.method][source][start:stop]
        path = source[3:] if source.startswith("../") else f"{table.group}/{source}"
        return self._log.column(path, start, stop)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()

    def __enter__(self) -> "ExportSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def device_times(t_s: np.ndarray, host_time_s: np.ndarray, batch_host_s: np.ndarray,
                 batch_t_s: np.ndarray) -> np.ndarray:
    """Device time of events: their own where known; for the others (before the first row, or
    reported by the driver) the device time at their host time, interpolated between the
    batches' arrival times and first rows (offset from the first batch before it; never below 0,
    and 0 without batches)."""
    t = np.array(t_s, dtype=np.float64)
    missing = ~np.isfinite(t)
    if not missing.any():
        return t
    host = np.asarray(host_time_s, dtype=np.float64)[missing]
    if len(batch_host_s):
        order = np.argsort(batch_host_s, kind="stable")
        bh, bt = np.asarray(batch_host_s)[order], np.asarray(batch_t_s)[order]
        mapped = np.interp(host, bh, bt)
        before = host < bh[0]
        mapped[before] = bt[0] - (bh[0] - host[before])
        t[missing] = np.maximum(mapped, 0.0)
    else:
        t[missing] = 0.0
    return t


def _format_of(path: Path) -> str | None:
    """The file's `format` attribute (None if it has none); LogFormatError if unreadable."""
    if not path.is_file():
        raise LogFormatError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            value = f.attrs.get("format")
    except (OSError, RuntimeError):
        return None  # being written, or damaged: LogReader opens the one and names the other
    return value.decode() if isinstance(value, bytes) else value


def _attr_value(value: Any) -> Any:
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if isinstance(value, str):
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    return value.item() if isinstance(value, np.generic) else value
