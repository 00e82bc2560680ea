"""The one HDF5 log layout (docs/hdf5-layout.md): the only module that knows dataset names.

Files are written in SWMR mode, in the HDF5 1.10 file format (`LIBVER`), which every HDF5 reader
from 1.10 on opens: every dataset is created before writing starts, rows are buffered and
flushed at least every `flush_interval_s`, so a reader (or a file left by a killed writer) sees
every row up to the last flush. Every chunk carries a fletcher32 checksum.
"""
from __future__ import annotations

import functools
import inspect
import json
import os
import resource
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np
from tqdm import tqdm

from daq.logfiles import Holder, WriterLock, check_output, partial_path, writer_of
from rigcore.batch import SampleBatch
from rigcore.config import Where
from rigcore.errors import LogFormatError, LogLost, StorageFull, UserError
from rigcore.paths import check_input_file
from rigcore.riginfo import RigInfo

FORMAT_NAME = "rig-log"
ESTIMATES_FORMAT_NAME = "rig-estimates"
FORMAT_VERSION = 2
"""2: fletcher32 checksums on every chunk, the HDF5 1.10 file format, gzip, `complete` a u1.
1: no checksums, the newest file format of the library that wrote it (HDF5 2.0), lzf."""
OLD_FORMAT_VERSIONS = (1,)
"""Read, with a warning (`LogReader.warning`); `rig recover --compat` rewrites them."""

LIBVER = ("v110", "v110")
"""HDF5 file format bounds of every file written: the oldest that has SWMR, the chunk indexes of
resizable datasets it uses and checksummed metadata (HDF5 1.10), so that HDF5 1.10 to 2.0
readers open them (h5dump, HDFView, MATLAB, h5py; docs/hdf5-layout.md)."""
GZIP_LEVEL = 4
"""gzip (deflate) is in every HDF5 build; lzf is h5py's alone."""

CLOSE_RESERVE_BYTES = 1 << 20
"""Room kept free for closing a log (its last events, attributes and metadata): writing rows
stops before the output's disk or file size limit would leave less. HDF5 does not survive a
failed write (it can crash on the next flush), so a full disk is never allowed to happen."""

EVENT_KIND_BYTES = 32
EVENT_DETAIL_BYTES = 1024

_SAMPLE_COLUMNS = {
    # name: (trailing shape, dtype, unit, description)
    "t": ((), "f8", "s", "device time of the sample, unwrapped"),
    "accel": ((3,), "f8", "m/s^2", "accelerometer reading; columns = discs about X, Y, Z"),
    "angle": ((3,), "f8", "rad", "encoder angle of each disc relative to the body, [0, 2 pi)"),
    "disc_rate": ((3,), "f8", "rad/s", "measured signed disc rate relative to the body"),
    "seq": ((), "i8", "1", "sample sequence number within its segment"),
    "segment": ((), "i4", "1", "segment index: increments when the controller reboots"),
}
_TRUTH_COLUMNS = {
    "accel": ((3,), "f8", "m/s^2", "body specific force at the body origin, body axes X, Y, Z"),
    "omega": ((3,), "f8", "rad/s", "body angular rate, body axes X, Y, Z"),
}
_REFERENCE_COLUMNS = {
    "fixed_accel": ((3,), "f8", "m/s^2", "the same accelerometers fixed along body X, Y, Z (strapdown)"),
}
_BATCH_COLUMNS = {
    "host_time": ((), "f8", "s", "host clock (Unix time) when the batch arrived"),
    "first_row": ((), "i8", "1", "row of /samples where the batch starts"),
    "n_rows": ((), "i8", "1", "rows in the batch"),
}
_EVENT_COLUMNS = {
    "t": ((), "f8", "s", "device time of the event (NaN if unknown)"),
    "host_time": ((), "f8", "s", "host clock (Unix time) of the event"),
    "kind": ((), f"S{EVENT_KIND_BYTES}", "", "event kind, e.g. speed_command, gap, fault, reboot"),
    "detail": ((), f"S{EVENT_DETAIL_BYTES}", "", "JSON object with the event's details"),
}
_ESTIMATE_COLUMNS = {
    "t": ((), "f8", "s", "time the estimate refers to"),
    "accel": ((3,), "f8", "m/s^2", "estimated body specific force, body axes X, Y, Z; NaN if invalid"),
    "omega": ((3,), "f8", "rad/s", "estimated body rate, body axes X, Y, Z; NaN if not estimated"),
    "valid": ((), "u1", "1", "1 if the estimate is valid"),
    "reason": ((), "u4", "1", "bit flags saying why an estimate is invalid (estimator.flags.Invalid)"),
}


def software_version() -> str:
    try:
        return metadata.version("rig-bench")
    except metadata.PackageNotFoundError:
        return "unknown"


def _json_attr(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=True)


def storage_options(compressed: bool) -> dict[str, Any]:
    """h5py create_dataset options of every chunked dataset: fletcher32 checksums, and gzip
    (with byte shuffling) where compressed."""
    kw: dict[str, Any] = {"fletcher32": True}
    if compressed:
        kw.update(compression="gzip", compression_opts=GZIP_LEVEL, shuffle=True)
    return kw


class _Table:
    """A group of resizable datasets sharing one row count, appended through a row buffer."""

    def __init__(self, group: h5py.Group, columns: dict, chunk_rows: int, compression: str | None):
        self.group = group
        self.columns = columns
        self.n_rows = 0
        if compression not in (None, "gzip"):
            raise UserError(f"unknown compression {compression!r} (use 'gzip' or none)")
        kw = storage_options(compression == "gzip")
        for name, (shape, dtype, unit, desc) in columns.items():
            ds = group.create_dataset(
                name, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                chunks=(chunk_rows, *shape), **kw,
            )
            _set_text(ds.attrs, "units", unit)
            _set_text(ds.attrs, "description", desc)
        self._datasets = {name: group[name] for name in columns}
        """The columns' datasets, looked up once (h5py's lookup costs more than a small write)."""
        self._pending: list[dict[str, np.ndarray]] = []
        self._pending_rows = 0
        self._written_since_flush = False

    def append(self, rows: dict[str, np.ndarray]) -> None:
        n = len(next(iter(rows.values())))
        if n:
            self._pending.append(rows)
            self._pending_rows += n

    def pending_bytes(self) -> int:
        return sum(a.nbytes for p in self._pending for a in p.values())

    def chunk_bytes(self) -> int:
        """One chunk of every column: what a flush may rewrite beyond the new rows."""
        return sum(int(np.prod(ds.chunks)) * ds.dtype.itemsize for ds in (self.group[c] for c in self.columns))

    def drop_pending(self) -> int:
        """Forget the rows not written yet; returns how many."""
        n = self._pending_rows
        self._pending.clear()
        self._pending_rows = 0
        return n

    def write_pending(self) -> None:
        if not self._pending_rows:
            return
        start, stop = self.n_rows, self.n_rows + self._pending_rows
        for name, ds in self._datasets.items():
            data = np.concatenate([p[name] for p in self._pending])
            ds.resize(stop, axis=0)
            ds[start:stop] = data
        self.n_rows = stop
        self._pending.clear()
        self._pending_rows = 0
        self._written_since_flush = True

    def flush(self) -> None:
        self.write_pending()
        if self._written_since_flush:  # a table without new rows has nothing to flush
            for ds in self._datasets.values():
                ds.flush()
            self._written_since_flush = False


class _ClosesOnExit:
    """Context manager: a clean exit closes (the file is complete), an exception aborts."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _set_text(attrs: h5py.AttributeManager, key: str, text: str | bytes) -> None:
    """A string attribute, fixed-length UTF-8: variable-length strings live in a global heap, and
    HDF5 can loop forever reading a damaged one (HDFGroup/hdf5#1707), so a log has none."""
    raw = text.encode("utf-8") if isinstance(text, str) else text
    attrs.create(key, raw, dtype=h5py.string_dtype("utf-8", max(len(raw), 1)))


def _get_text(attrs: h5py.AttributeManager, key: str) -> str | None:
    """A string attribute as str (fixed- or variable-length), None if absent or not a string."""
    value = attrs.get(key)
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return value if isinstance(value, str) else None


def _write_root_attrs(f: h5py.File, format_name: str, attrs: dict[str, Any]) -> None:
    _set_text(f.attrs, "format", format_name)
    f.attrs["format_version"] = np.int64(FORMAT_VERSION)
    _set_text(f.attrs, "software_version", software_version())
    f.attrs["created_unix_s"] = time.time()
    for key, value in attrs.items():
        _set_text(f.attrs, key, _json_attr(value))


@dataclass(frozen=True)
class LogContents:
    """Which optional groups a log carries."""

    truth: bool = False
    reference: bool = False
    estimate_methods: tuple[str, ...] = ()


class LogWriter(_ClosesOnExit):
    """Writes one log. Use as a context manager; `close()` marks the file complete.

    The writer holds the log's lock (`daq.logfiles`) from start to close: a second writer is
    refused (LogBusy), even with `overwrite`. With `overwrite`, an existing regular file is only
    replaced once the new one is complete (written as `.NAME.partial-PID` and renamed on close);
    without it an existing file is an error, and nothing but a regular file is ever replaced.
    A close that finds the path no longer naming the file written raises LogLost.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        source: str,
        attrs: dict[str, Any],
        contents: LogContents = LogContents(),
        overwrite: bool = False,
        chunk_rows: int = 16384,
        compression: str | None = "gzip",
        flush_interval_s: float = 0.25,
    ):
        self.path = Path(path)
        self._lock = WriterLock(self.path)
        try:
            check_output(self.path, overwrite, locked=True)
            self._write_path = partial_path(self.path) if os.path.lexists(self.path) else self.path
            self._lock.announce(self._write_path)
            try:
                self._file = h5py.File(self._write_path, "x", libver=LIBVER)
            except (OSError, FileExistsError) as exc:
                raise UserError(f"{self.path}: cannot create the output file ({_os_reason(exc)})") from None
            self._identity = _identity(os.fstat(self._file.id.get_vfd_handle()))
            try:
                self._create(source, attrs, contents, chunk_rows, compression)
            except BaseException:
                self._file.close()
                self._write_path.unlink(missing_ok=True)
                raise
        except BaseException:
            self._lock.release()
            raise
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._segment = 0
        self.closed = False
        self.full: StorageFull | None = None
        """Set when the output ran out of room: rows are no longer written (events still are,
        from the reserve, so that a session can say why it stopped)."""
        self.rows_dropped = 0
        """Sample rows that could not be written for want of room."""
        self._chunk_bytes = sum(t.chunk_bytes() for t in self._tables.values())

    def _create(self, source: str, attrs: dict[str, Any], contents: LogContents, chunk_rows: int,
                compression: str | None) -> None:
        """Every attribute and dataset, then SWMR mode."""
        f = self._file
        _write_root_attrs(f, FORMAT_NAME, attrs)
        _set_text(f.attrs, "source", source)
        f.attrs["complete"] = np.uint8(0)
        self._tables = {"samples": _Table(f.create_group("samples"), _SAMPLE_COLUMNS, chunk_rows, compression)}
        self._tables["batches"] = _Table(f.create_group("batches"), _BATCH_COLUMNS, 1024, compression)
        self._tables["events"] = _Table(f.create_group("events"), _EVENT_COLUMNS, 256, None)
        if contents.truth:
            g = f.create_group("truth")
            self._tables["truth"] = _Table(g, _TRUTH_COLUMNS, chunk_rows, compression)
            g["t"] = f["samples/t"]  # hard link: truth is given at the sample instants
        if contents.reference:
            self._tables["reference"] = _Table(f.create_group("reference"), _REFERENCE_COLUMNS, chunk_rows, compression)
        for method in contents.estimate_methods:
            g = f.require_group("estimates").create_group(method)
            self._tables[f"estimates/{method}"] = _Table(g, _ESTIMATE_COLUMNS, 4096, compression)
        f.swmr_mode = True

    # -- appending -------------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        t = self._tables["samples"]
        return t.n_rows + t._pending_rows

    def new_segment(self) -> None:
        """Rows appended from now on belong to the next segment (after a controller reboot)."""
        self._segment += 1

    def append(self, batch: SampleBatch) -> None:
        n = len(batch)
        if not n:
            return
        if self.full is not None:
            self.rows_dropped += n
            return
        first = self.n_samples
        self._tables["samples"].append({
            "t": batch.t_s, "accel": batch.accel_m_s2, "angle": batch.angle_rad,
            "disc_rate": batch.disc_rate_rad_s, "seq": batch.seq,
            "segment": np.full(n, self._segment, dtype=np.int32),
        })
        self._tables["batches"].append({
            "host_time": np.array([batch.host_time_s]), "first_row": np.array([first]), "n_rows": np.array([n]),
        })
        self._maybe_flush()

    def append_truth(self, accel_m_s2: np.ndarray, omega_rad_s: np.ndarray) -> None:
        self._tables["truth"].append({"accel": accel_m_s2, "omega": omega_rad_s})

    def append_reference(self, fixed_accel_m_s2: np.ndarray) -> None:
        self._tables["reference"].append({"fixed_accel": fixed_accel_m_s2})

    def append_estimates(self, method: str, est) -> None:
        """Append an `estimator.Estimates` to /estimates/<method>."""
        self._tables[f"estimates/{method}"].append({
            "t": est.t_s, "accel": est.accel_m_s2, "omega": est.omega_rad_s,
            "valid": est.valid.astype(np.uint8), "reason": est.reason.astype(np.uint32),
        })

    def add_event(self, kind: str, t_s: float = float("nan"), host_time_s: float | None = None, **detail: Any) -> None:
        """Record an event (speed command, fault, gap, reboot, ...) with JSON-able details."""
        text = _json_attr(detail).encode()
        if len(text) > EVENT_DETAIL_BYTES:
            text = _json_attr({"truncated": text[: EVENT_DETAIL_BYTES - 64].decode(errors="ignore")}).encode()
        self._tables["events"].append({
            "t": np.array([t_s], dtype="f8"),
            "host_time": np.array([time.time() if host_time_s is None else host_time_s]),
            "kind": np.array([kind.encode()[:EVENT_KIND_BYTES]], dtype=f"S{EVENT_KIND_BYTES}"),
            "detail": np.array([text], dtype=f"S{EVENT_DETAIL_BYTES}"),
        })
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Make every appended row durable and visible to SWMR readers. StorageFull (once) if
        the output has no room for them: they are dropped and no more rows are written."""
        self._check_room()
        for table in self._tables.values():
            table.flush()
        self._file.flush()
        self._last_flush = time.monotonic()

    def room_bytes(self) -> int:
        """How much the output may still grow: free space on its file system for this user,
        and this process's file size limit (RLIMIT_FSIZE)."""
        st = os.statvfs(self._write_path.parent)
        room = st.f_bavail * st.f_frsize
        limit, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if limit != resource.RLIM_INFINITY:
            room = min(room, limit - self._write_path.stat().st_size)
        return room

    def _check_room(self) -> None:
        """Before writing: room for the pending data (with 10 % for compression that does not
        compress and for metadata), for rewriting the partly filled chunk of every column (a
        flush writes it again, elsewhere in the file), and the reserve for closing; else drop
        the rows."""
        if self.full is not None:
            self._drop_rows()
            return
        pending = sum(t.pending_bytes() for t in self._tables.values())
        need = int(1.1 * pending) + 2 * self._chunk_bytes + CLOSE_RESERVE_BYTES
        room = self.room_bytes()
        if room >= need:
            return
        self._drop_rows()
        written = self._tables["samples"].n_rows
        self.full = StorageFull(
            f"{self.path}: no room left for the log ({room} bytes free on its disk or under the file size "
            f"limit, {need} needed): writing stopped after {written} samples, which the file keeps")
        raise self.full

    def _drop_rows(self) -> None:
        """Forget every pending row but the events'."""
        for name, table in self._tables.items():
            if name != "events":
                dropped = table.drop_pending()
                self.rows_dropped += dropped if name == "samples" else 0

    # -- closing ---------------------------------------------------------------------------
    def close(self, final_attrs: dict[str, Any] | None = None) -> None:
        """Flush, mark complete with `final_attrs`, move the file into place and let go of the
        lock. Rows that found no room are dropped (StorageFull after closing, unless a flush
        said so before). LogLost if the path no longer names the file written (another program
        moved, replaced or removed it): nothing is then moved or marked through the path."""
        if self.closed:
            return
        self.closed = True
        marked = False
        full_before = self.full
        try:
            try:
                try:
                    self.flush()
                except StorageFull:
                    self.flush()  # the events and attributes fit the reserve
                try:  # in place: a SWMR reader (rig inspect --follow) may hold the file open
                    _mark_complete(self._file, final_attrs)
                    marked = True
                except (OSError, RuntimeError, KeyError):
                    pass  # an HDF5 that allows no new attributes in SWMR mode: reopen below
            finally:
                self._file.close()
            self._check_still_named()
            if not marked:
                with h5py.File(self._write_path, "r+", libver=LIBVER) as f:
                    _mark_complete(f, final_attrs)
            if self._write_path != self.path:
                try:
                    check_output(self.path, overwrite=True, locked=True)
                except UserError as exc:
                    raise LogLost(f"{exc}; the new log stays in {self._write_path.name}") from None
                os.replace(self._write_path, self.path)
        finally:
            self._lock.release()
        if self.full is not None and full_before is None:
            raise self.full  # found only now: the caller has not been told

    def _check_still_named(self) -> None:
        if self._still_named():
            return
        where = "" if self._write_path == self.path else f" (as {self._write_path.name}, to replace it at the close)"
        raise LogLost(f"{self.path}: the log being written{where} was moved, replaced or deleted by another program "
                      f"while this writer had it: its {self.n_samples} samples are not there")

    def _still_named(self) -> bool:
        """The write path still names the file this writer created."""
        try:
            return _identity(os.lstat(self._write_path)) == self._identity
        except OSError:
            return False

    def abort(self) -> None:
        """Close without marking complete; a temporary file (overwrite case) is removed."""
        self._end(remove=self._write_path != self.path)

    def discard(self) -> None:
        """Abort and delete the output: for errors that make the file worthless (e.g. a bad option)."""
        self._end(remove=True)

    def _end(self, remove: bool) -> None:
        """Close unmarked, remove the file if asked (only if the path still names it), let go of the lock."""
        if self.closed:
            return
        self.closed = True
        try:
            self._file.close()
        finally:
            try:
                if remove and self._still_named():
                    self._write_path.unlink(missing_ok=True)
            finally:
                self._lock.release()


def _identity(st: os.stat_result) -> tuple[int, int]:
    return st.st_dev, st.st_ino


def _mark_complete(f: h5py.File, final_attrs: dict[str, Any] | None) -> None:
    for key, value in (final_attrs or {}).items():
        _set_text(f.attrs, key, _json_attr(value))
    f.attrs["complete"] = np.uint8(1)
    f.attrs["closed_unix_s"] = time.time()


def _datasets(f: h5py.File) -> list[h5py.Dataset]:
    """Every dataset of the file once (a hard link to one seen is left out)."""
    seen: dict = {}

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            seen.setdefault(obj.id, obj)
    f.visititems(visit)
    return list(seen.values())


def _read_checked(path: Path, ds: h5py.Dataset, stop: int) -> None:
    """Read rows [0, stop) of `ds` in blocks of whole chunks; LogFormatError naming the first
    damaged chunk's rows."""
    chunk = ds.chunks[0]
    step = chunk * max(1, VERIFY_BLOCK_BYTES // max(int(np.prod(ds.chunks)) * ds.dtype.itemsize, 1))
    for a in range(0, stop, step):
        try:
            ds[a:min(a + step, stop)]
        except OSError:
            for c in range(a, min(a + step, stop), chunk):  # which chunk
                try:
                    ds[c:min(c + chunk, stop)]
                except OSError as exc:
                    what = "fails its checksum or does not decode" if ds.fletcher32 else "does not decode"
                    rows = f"rows {c}-{min(c + chunk, ds.shape[0]) - 1}"
                    raise LogFormatError(f"{path}: damaged data in {ds.name}, {rows}: the chunk {what} "
                                         f"({' '.join(_h5_reason(exc).split())})") from None
            raise


def _os_reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc)


def _h5_reason(exc: BaseException) -> str:
    """HDF5's message without its 'Unable to synchronously open file' preamble."""
    text = str(exc)
    return text[text.find("(") + 1 : text.rfind(")")] if "(" in text else text


_DAMAGE = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError, AttributeError)
"""What h5py (and the checks on what it returns) raise when a file's insides are damaged."""


def _reads_file(method):
    """LogReader methods read a file that may be damaged anywhere: whatever h5py raises for that
    becomes LogFormatError naming the file (generators too, as they are consumed)."""
    def damaged(self, exc: BaseException) -> LogFormatError:
        return LogFormatError(f"{self.path}: corrupt log ({' '.join(_h5_reason(exc).split())})")

    if inspect.isgeneratorfunction(method):
        @functools.wraps(method)
        def generator(self, *args, **kwargs):
            try:
                yield from method(self, *args, **kwargs)
            except LogFormatError:
                raise
            except _DAMAGE as exc:
                raise damaged(self, exc) from None
        return generator

    @functools.wraps(method)
    def call(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except LogFormatError:
            raise
        except _DAMAGE as exc:
            raise damaged(self, exc) from None
    return call


# ---------------------------------------------------------------------------------------------
def open_h5(path: Path) -> tuple[h5py.File, bool]:
    """`path` open for reading, and whether only as a SWMR reader: a file being written, or left
    by a killed writer, is flagged open-for-write, which only a SWMR reader passes (and HDF5
    readers other than this one refuse: `rig recover`). LogFormatError for anything else."""
    try:
        return h5py.File(path, "r"), False
    except (OSError, RuntimeError) as exc:
        # anything but the flag is damage; a SWMR open of a damaged file would retry
        if "open for write" not in str(exc):
            raise LogFormatError(f"{path}: not a readable HDF5 file ({_h5_reason(exc)})") from None
    try:
        return h5py.File(path, "r", libver="latest", swmr=True), True
    except (OSError, RuntimeError) as exc:
        raise LogFormatError(f"{path}: not a readable HDF5 file ({_h5_reason(exc)})") from None


@dataclass(frozen=True)
class Verified:
    """What `LogReader.verify` read."""

    datasets: int
    chunks: int
    unchecked: tuple[str, ...]
    """Chunked datasets without checksums (format 1): only undecodable chunks show there."""
    skipped_rows: int
    """Rows of a log being written left unread: each dataset's last chunk, which its writer rewrites."""


VERIFY_BLOCK_BYTES = 8 << 20


class LogReader:
    """Reads a log (complete, or left by a killed writer, or being written: opened as SWMR reader)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        check_input_file(self.path, LogFormatError)
        self._file, self.swmr_only = open_h5(self.path)
        """`swmr_only`: being written, or left by a killed writer (`writer()` tells which)."""
        self.warning: str | None = None
        """Set for a log in an older format version: what it lacks, and how to rewrite it."""
        try:
            self._validate()
        except LogFormatError:
            self._file.close()
            raise
        except Exception as exc:  # corrupt internals surface as assorted h5py errors
            self._file.close()
            raise LogFormatError(f"{self.path}: corrupt log ({exc})") from None

    def _validate(self) -> None:
        f = self._file
        if _get_text(f.attrs, "format") != FORMAT_NAME:
            raise LogFormatError(f"{self.path}: not a rig log (attribute 'format' is {_get_text(f.attrs, 'format')!r})")
        version = int(f.attrs.get("format_version", -1))
        if version in OLD_FORMAT_VERSIONS:
            self.warning = (f"{self.path}: format_version {version}: no checksums (damaged data goes unnoticed) and "
                            f"HDF5 2.0's file format (HDF5 1.10-1.14 readers cannot open it); "
                            f"`rig recover --compat {self.path}` rewrites it in format {FORMAT_VERSION}")
        elif version != FORMAT_VERSION:
            raise LogFormatError(f"{self.path}: format_version {version} is not supported (this is {FORMAT_VERSION})")
        for name, (shape, *_rest) in _SAMPLE_COLUMNS.items():
            key = f"samples/{name}"
            if key not in f or f[key].shape[1:] != shape:
                raise LogFormatError(f"{self.path}: dataset /{key} missing or of the wrong shape")

    # -- metadata --------------------------------------------------------------------------
    @_reads_file
    def attr(self, key: str, default: Any = None) -> Any:
        """A file attribute; JSON attributes are decoded."""
        if key not in self._file.attrs:
            return default
        value = self._file.attrs[key]
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, str) and key not in ("format", "source", "software_version"):
            try:
                return json.loads(value)
            except json.JSONDecodeError:
                raise LogFormatError(f"{self.path}: attribute {key!r} is not valid JSON") from None
        return value.item() if isinstance(value, np.generic) else value

    @property
    @_reads_file
    def attrs(self) -> dict[str, Any]:
        return {k: self.attr(k) for k in self._file.attrs}

    @property
    @_reads_file
    def rig_info(self) -> RigInfo | None:
        d = self.attr("rig")
        if d is None:
            return None
        return RigInfo.from_dict(d, Where(str(self.path), "attribute 'rig'", LogFormatError,
                                          label=lambda key: f"attribute 'rig': {key}"))

    @property
    @_reads_file
    def complete(self) -> bool:
        return bool(self._file.attrs.get("complete", False))

    def writer(self) -> Holder | None:
        """The live writer of this file (it holds the log's lock), or None."""
        return writer_of(self.path)

    @_reads_file
    def verify(self, progress: bool = False) -> Verified:
        """Read every chunk of every dataset, so that HDF5 checks each one's fletcher32 checksum;
        LogFormatError naming the dataset and rows of a damaged chunk. In a log being written,
        each dataset's last chunk is left out: its writer may be rewriting it this moment."""
        datasets = _datasets(self._file)
        live = self.swmr_only and self.writer() is not None
        chunks, skipped, unchecked = 0, 0, []
        total = sum(ds.shape[0] for ds in datasets if ds.chunks and ds.ndim)
        with tqdm(total=total, unit="rows", unit_scale=True, disable=None if progress else True,
                  desc=f"verify {self.path.name}", leave=False) as bar:
            for ds in datasets:
                if ds.chunks is None or not ds.ndim:
                    ds[()]
                    continue
                if not ds.fletcher32:
                    unchecked.append(ds.name)
                n = ds.shape[0]
                stop = (n - 1) // ds.chunks[0] * ds.chunks[0] if live and n else n
                skipped += n - stop
                _read_checked(self.path, ds, stop)
                chunks += ds.id.get_num_chunks()
                bar.update(n)
        return Verified(len(datasets), chunks, tuple(unchecked), skipped)

    @_reads_file
    def refresh(self) -> None:
        """See rows a live writer has flushed since the last look."""
        for g in ("samples", "events", "batches", "truth", "reference"):
            if g in self._file:
                for ds in self._file[g].values():
                    ds.refresh()
        for g in self._file.get("estimates", {}).values():
            for ds in g.values():
                ds.refresh()

    @property
    @_reads_file
    def n_samples(self) -> int:
        # a killed writer may leave columns of unequal length: only whole rows count
        return min(self._file[f"samples/{c}"].shape[0] for c in _SAMPLE_COLUMNS)

    @property
    @_reads_file
    def has_truth(self) -> bool:
        return "truth/accel" in self._file

    @property
    @_reads_file
    def has_reference(self) -> bool:
        return "reference/fixed_accel" in self._file

    # -- data ------------------------------------------------------------------------------
    @_reads_file
    def iter_batches(self, chunk_rows: int = 65536, start: int = 0, stop: int | None = None,
                     accel_from: str = "samples") -> Iterator[SampleBatch]:
        """Samples in chunks of `chunk_rows` (bounded memory). `accel_from="reference"` puts the
        fixed (strapdown) sensors' readings in the accel columns."""
        if accel_from == "reference" and not self.has_reference:
            raise LogFormatError(f"{self.path}: has no /reference/fixed_accel (only simulated runs carry it)")
        stop = self.n_samples if stop is None else min(stop, self.n_samples)
        s = self._file["samples"]
        accel_ds = s["accel"] if accel_from == "samples" else self._file["reference/fixed_accel"]
        for a in range(start, stop, chunk_rows):
            b = min(a + chunk_rows, stop)
            yield SampleBatch(s["t"][a:b], accel_ds[a:b], s["angle"][a:b], s["disc_rate"][a:b], s["seq"][a:b])

    @_reads_file
    def column(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """One dataset by its path below the root, e.g. 'samples/t', 'truth/accel'."""
        if name not in self._file:
            raise LogFormatError(f"{self.path}: has no /{name}")
        return self._file[name][start:stop]

    @_reads_file
    def truth(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_s, accel_m_s2, omega_rad_s) at the sample instants."""
        if not self.has_truth:
            raise LogFormatError(f"{self.path}: has no /truth (only simulated runs carry it)")
        n = min(self.n_samples, self._file["truth/accel"].shape[0], self._file["truth/omega"].shape[0])
        stop = n if stop is None else min(stop, n)
        return (self._file["samples/t"][start:stop], self._file["truth/accel"][start:stop],
                self._file["truth/omega"][start:stop])

    @_reads_file
    def segments(self) -> np.ndarray:
        return self._file["samples/segment"][: self.n_samples]

    @_reads_file
    def events(self) -> list[dict[str, Any]]:
        if "events/kind" not in self._file:
            return []
        g = self._file["events"]
        n = min(g[c].shape[0] for c in _EVENT_COLUMNS)
        out = []
        for t, ht, kind, detail in zip(g["t"][:n], g["host_time"][:n], g["kind"][:n], g["detail"][:n]):
            try:
                d = json.loads(detail.decode())
            except (json.JSONDecodeError, UnicodeDecodeError):
                d = {"unreadable": True}
            out.append({"t_s": float(t), "host_time_s": float(ht), "kind": kind.decode(errors="replace"), **d})
        return out

    @_reads_file
    def estimate_methods(self) -> list[str]:
        return list(self._file.get("estimates", {}).keys())

    @_reads_file
    def estimates(self, method: str) -> dict[str, np.ndarray]:
        key = f"estimates/{method}"
        if key not in self._file:
            raise LogFormatError(f"{self.path}: has no /{key}")
        g = self._file[key]
        n = min(g[c].shape[0] for c in g)
        return {c: g[c][:n] for c in g}

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "LogReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class EstimatesWriter(_ClosesOnExit):
    """A reprocessing output file: /estimates/<method>/... streamed in, no samples. The file
    appears under its name only once complete (written under a temporary name, then renamed)."""

    def __init__(self, path: str | os.PathLike, *, methods: list[str], attrs: dict[str, Any],
                 overwrite: bool = False):
        self.path = Path(path)
        check_output(self.path, overwrite)
        self._tmp = partial_path(self.path)
        try:
            self._file = h5py.File(self._tmp, "w", libver=LIBVER)
        except OSError as exc:
            raise UserError(f"{self.path}: cannot create the output file ({_os_reason(exc)})") from None
        f = self._file
        _write_root_attrs(f, ESTIMATES_FORMAT_NAME, attrs)
        est = f.create_group("estimates")
        self._tables = {m: _Table(est.create_group(m), _ESTIMATE_COLUMNS, 4096, "gzip") for m in methods}

    def append(self, method: str, est) -> None:
        self._append_columns(method, {
            "t": est.t_s, "accel": est.accel_m_s2, "omega": est.omega_rad_s,
            "valid": est.valid.astype(np.uint8), "reason": est.reason.astype(np.uint32),
        })

    def _append_columns(self, method: str, columns: dict[str, np.ndarray]) -> None:
        self._tables[method].append(columns)
        if self._tables[method]._pending_rows >= 4096:
            self._tables[method].write_pending()

    def close(self) -> None:
        try:
            for table in self._tables.values():
                table.write_pending()
            self._file.close()
            check_output(self.path, overwrite=True)  # still nothing but a regular file to replace
            os.replace(self._tmp, self.path)
        except (OSError, UserError) as exc:
            self._tmp.unlink(missing_ok=True)
            if isinstance(exc, UserError):
                raise
            raise UserError(f"{self.path}: cannot write ({_os_reason(exc)})") from None

    def abort(self) -> None:
        self._file.close()
        self._tmp.unlink(missing_ok=True)



def _open_estimates_file(path: str | os.PathLike) -> h5py.File:
    """A reprocessing output (format rig-estimates), open for reading; LogFormatError if not one."""
    path = Path(path)
    check_input_file(path, LogFormatError)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise LogFormatError(f"{path}: not a readable HDF5 file ({_h5_reason(exc)})") from None
    if _get_text(f.attrs, "format") != ESTIMATES_FORMAT_NAME:
        found = _get_text(f.attrs, "format")
        f.close()
        raise LogFormatError(f"{path}: not an estimates file (attribute 'format' is {found!r})")
    return f


def read_estimates(path: str | os.PathLike, method: str) -> dict[str, np.ndarray]:
    """The /estimates/<method> columns (t, accel, omega, valid, reason) of a reprocessing output
    (format rig-estimates); LogFormatError if the file is not one or lacks the method."""
    with _open_estimates_file(path) as f:
        key = f"estimates/{method}"
        if key not in f:
            raise LogFormatError(f"{path}: has no /{key}")
        g = f[key]
        n = min(g[c].shape[0] for c in _ESTIMATE_COLUMNS)
        return {c: g[c][:n] for c in _ESTIMATE_COLUMNS}


def read_estimates_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """The root attributes of a reprocessing output: JSON ones decoded, the rest as written."""
    with _open_estimates_file(path) as f:
        out = {}
        for key, value in f.attrs.items():
            text = _get_text(f.attrs, key)
            if text is None:
                out[key] = value.item() if isinstance(value, np.generic) else value
                continue
            try:
                out[key] = json.loads(text)
            except json.JSONDecodeError:
                out[key] = text  # format, software_version: plain text
        return out


_OWN_ROOT_ATTRS = ("format", "format_version", "software_version", "created_unix_s")


def concat_estimates(parts: list[Path], dst: Path, *, overwrite: bool = False,
                     chunk_rows: int = 65536) -> dict[str, int]:
    """Write at `dst` one estimates file holding, method by method, the estimates of `parts` (the
    outputs of one run over consecutive spans of a log) in order, with the first part's
    attributes; returns the estimates per method. Streams: memory does not grow with the parts."""
    with _open_estimates_file(parts[0]) as f:
        attrs = {k: json.loads(_get_text(f.attrs, k) or "null") for k in f.attrs if k not in _OWN_ROOT_ATTRS}
    methods = attrs["methods"]
    counts = dict.fromkeys(methods, 0)
    with EstimatesWriter(dst, methods=methods, attrs=attrs, overwrite=overwrite) as out:
        for part in parts:
            with _open_estimates_file(part) as f:
                for method in methods:
                    g = f[f"estimates/{method}"]
                    n = min(g[c].shape[0] for c in _ESTIMATE_COLUMNS)
                    for a in range(0, n, chunk_rows):
                        out._append_columns(method, {c: g[c][a:min(a + chunk_rows, n)] for c in _ESTIMATE_COLUMNS})
                    counts[method] += n
    return counts


def estimate_methods_in(path: str | os.PathLike) -> list[str]:
    """The methods in a reprocessing output (format rig-estimates), for `read_estimates`."""
    with _open_estimates_file(path) as f:
        return list(f.get("estimates", {}).keys())
