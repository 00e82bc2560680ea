"""Helpers for the log file tests: a writer in another process that writes rows when told (and
can be killed mid-run), a log as format 1 was written (before checksums, HDF5 2.0's file
format, lzf), what every dataset of a file holds, and `rig` as a subprocess."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np

from test_layout import make_batch

REPO = Path(__file__).resolve().parents[1]
GUARD_S = 120.0
"""Guard against a hang only: a test waits for what a process says, never for a time."""

WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_layout import make_batch
    from daq.layout import LogContents, LogWriter
    from rigcore.riginfo import RigInfo
    w = LogWriter({path!r}, source="acquire", attrs={{"rig": RigInfo(serial_number="W-1").to_dict()}},
                  contents=LogContents(truth=True), overwrite={overwrite}, flush_interval_s=float("inf"),
                  chunk_rows=512)
    print("open", w._write_path, flush=True)
    n = 0
    for line in sys.stdin:
        word, *arg = line.split()
        if word == "rows":
            for _ in range(int(arg[0]) // 400):
                b = make_batch(n, 400)
                w.append(b)
                w.append_truth(b.accel_m_s2 + 1, b.accel_m_s2 + 2)
                w.add_event("gap", t_s=float(b.t_s[0]), from_seq=n, missing=1)
                n += 400
            w.flush()
            print("flushed", n, flush=True)
        elif word == "close":
            w.close()
            print("closed", n, flush=True)
            break
""")


class WriterProcess:
    """A LogWriter in a process of its own: `rows(n)` appends n rows (multiples of 400: rows of
    `test_layout.make_batch`, their truth, one gap event per 400) and flushes; `close()` closes
    the log complete; `kill()` SIGKILLs it. Each step waits for the process to say it is done."""

    def __init__(self, path: Path, overwrite: bool = False):
        code = WRITER.format(tests=str(Path(__file__).parent), path=str(Path(path).absolute()), overwrite=overwrite)
        self.proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        word, where = self._reply()
        assert word == "open", where
        self.write_path = Path(where)
        self.pid = self.proc.pid
        self.n = 0

    def _reply(self) -> tuple[str, str]:
        line = self.proc.stdout.readline()
        if not line:
            raise AssertionError(f"the writer ended: {self.proc.stderr.read()}")
        word, _, rest = line.strip().partition(" ")
        return word, rest

    def _say(self, text: str) -> str:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()
        word, rest = self._reply()
        return rest

    def rows(self, n: int) -> int:
        self.n = int(self._say(f"rows {n}"))
        return self.n

    def close(self) -> None:
        self._say("close")
        self.proc.wait(timeout=GUARD_S)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=GUARD_S)

    def __enter__(self) -> "WriterProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.kill()


def killed_log(path: Path, rows: int = 4000, overwrite: bool = False) -> Path:
    """A log whose writer was SIGKILLed after flushing `rows` rows; returns the file it wrote
    (with `overwrite`, the unfinished replacement `.NAME.partial-PID`)."""
    w = WriterProcess(path, overwrite=overwrite)
    try:
        w.rows(rows)
    finally:
        w.kill()
    return w.write_path


def open_any(path: Path) -> h5py.File:
    """h5py's view of a file, as a SWMR reader where it is flagged open-for-write."""
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        assert "open for write" in str(exc), exc
        return h5py.File(path, "r", swmr=True)


def contents(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of the file by its path (an object with two names: under the first)."""
    out = {}

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            out[obj.name] = obj[()]
    with open_any(path) as f:
        f.visititems(visit)
    return out


def assert_same_contents(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name].dtype == b[name].dtype, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def assert_plain_attributes(path: Path) -> None:
    """Every attribute of every object is a fixed-length string or a plain number: what every
    HDF5 reader decodes (no h5py boolean enum, no variable-length string: those live in the
    global heap, and HDF5 can hang on a damaged one)."""
    with h5py.File(path, "r") as f:
        objects = [f]
        f.visititems(lambda name, obj: objects.append(obj))
        for obj in objects:
            for key in obj.attrs:
                t = obj.attrs.get_id(key).get_type()
                assert t.get_class() in (h5py.h5t.STRING, h5py.h5t.INTEGER, h5py.h5t.FLOAT), (path, obj.name, key)
                assert not (t.get_class() == h5py.h5t.STRING and t.is_variable_str()), (path, obj.name, key)


def checksummed(path: Path) -> dict[str, bool]:
    """Every chunked dataset: whether it has the fletcher32 filter."""
    out = {}

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset) and obj.chunks:
            out[obj.name] = obj.fletcher32
    with open_any(path) as f:
        f.visititems(visit)
    return out


FORMAT1_SAMPLES = {"t": ((), "f8"), "accel": ((3,), "f8"), "angle": ((3,), "f8"), "disc_rate": ((3,), "f8"),
                   "seq": ((), "i8"), "segment": ((), "i4")}


def _text(attrs, key: str, text: str) -> None:
    raw = text.encode()
    attrs.create(key, raw, dtype=h5py.string_dtype("utf-8", max(len(raw), 1)))


def write_format1_log(path: Path, n: int = 3000, rig: dict | None = None) -> dict[str, np.ndarray]:
    """A closed log as format 1 was written (docs/hdf5-layout.md of that version): libver
    'latest' (HDF5 2.0's file format with this h5py), lzf, no checksums, `complete` a bool.
    Returns the sample columns written."""
    b = make_batch(0, n)
    cols = {"t": b.t_s, "accel": b.accel_m_s2, "angle": b.angle_rad, "disc_rate": b.disc_rate_rad_s, "seq": b.seq,
            "segment": np.zeros(n, np.int32)}
    with h5py.File(path, "x", libver="latest") as f:
        _text(f.attrs, "format", "rig-log")
        f.attrs["format_version"] = 1
        _text(f.attrs, "software_version", "0.0.1")
        _text(f.attrs, "source", "acquire")
        f.attrs["created_unix_s"] = time.time()
        _text(f.attrs, "rig", json.dumps(rig or {}))
        g = f.create_group("samples")
        for name, (shape, dtype) in FORMAT1_SAMPLES.items():
            ds = g.create_dataset(name, data=cols[name].astype(dtype), maxshape=(None, *shape), chunks=(512, *shape),
                                  compression="lzf", shuffle=True)
            _text(ds.attrs, "units", "1")
        f.create_group("truth")["t"] = g["t"]
        ev = f.create_group("events")
        for name, dtype, value in (("t", "f8", 0.5), ("host_time", "f8", 1e9), ("kind", "S32", b"stop"),
                                   ("detail", "S1024", b'{"outcome": "completed"}')):
            ev.create_dataset(name, data=np.array([value], dtype=dtype), maxshape=(None,), chunks=(256,))
        f.attrs["complete"] = True
        f.attrs["closed_unix_s"] = time.time()
    return cols


def rig(*args: str, timeout_s: float = GUARD_S) -> subprocess.CompletedProcess:
    """`rig ARGS` as a user runs it."""
    return subprocess.run([sys.executable, "-m", "daq.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s)


def one_error_line(r: subprocess.CompletedProcess, command: str, *words: str) -> str:
    """The single stderr line of a failed `rig` command, checked for `words`."""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rig {command}: error: "), r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]
