"""Fuzzing the HDF5 log reader with damaged files: logs (compressed as `rig acquire` writes them,
uncompressed as `rig sim` does, and one left open by a killed writer) with bytes flipped, zeroed
or cut off. Reading everything a log holds either works or raises LogFormatError (one line
naming the file); nothing else escapes and nothing hangs."""
from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, strategies as st

from daq.layout import LogContents, LogReader, LogWriter
from fuzz_support import fuzz_settings
from rigcore.batch import SampleBatch
from rigcore.errors import LogFormatError
from rigcore.riginfo import RigInfo

pytestmark = pytest.mark.timeout(120)
FUZZ = fuzz_settings(60)
N_ROWS = 3000


def rows(start: int, n: int) -> SampleBatch:
    i = np.arange(start, start + n)
    t = i * 250e-6
    accel = np.stack([np.sin(i * 0.1), np.cos(i * 0.1), i * 1e-3], axis=1)
    angle = np.mod(np.stack([t * 100, t * 100 + 1, t * 100 + 2], axis=1), 2 * np.pi)
    return SampleBatch(t, accel, angle, np.full((n, 3), 100.0), i.astype(np.int64), host_time_s=1e9 + start)


def estimates(n: int) -> SimpleNamespace:
    """What `LogWriter.append_estimates` takes (an `estimator.Estimates`' fields)."""
    return SimpleNamespace(t_s=np.arange(n) * 0.01, accel_m_s2=np.ones((n, 3)), omega_rad_s=np.full((n, 3), np.nan),
                           valid=np.ones(n, bool), reason=np.zeros(n, np.uint32))


def write_log(path: Path, compression: str | None) -> None:
    contents = LogContents(truth=True, reference=True, estimate_methods=("demod",))
    with LogWriter(path, source="acquire", attrs={"rig": RigInfo().to_dict(), "session": {"speed": 100.0}},
                   contents=contents, chunk_rows=256, compression=compression) as w:
        for start in range(0, N_ROWS, 300):
            b = rows(start, 300)
            w.append(b)
            w.append_truth(b.accel_m_s2 + 1, b.accel_m_s2 + 2)
            w.append_reference(b.accel_m_s2 + 3)
            w.add_event("gap", t_s=float(b.t_s[0]), from_seq=start, missing=1)
            if start == N_ROWS // 2:
                w.new_segment()
        w.append_estimates("demod", estimates(40))


KILLED_WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_fuzz_log import rows
    from daq.layout import LogWriter
    w = LogWriter({path!r}, source="acquire", attrs={{}}, flush_interval_s=0.0, chunk_rows=256)
    for start in range(0, {n}, 300):
        w.append(rows(start, 300))
        w.add_event("gap", missing=1)
        w.flush()
    print("flushed", flush=True)
    sys.stdin.read()
""")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """Each undamaged log (by name; damaged copies are made from these)."""
    d = tmp_path_factory.mktemp("logs")
    write_log(d / "acquired.h5", "gzip")
    write_log(d / "simulated.h5", None)
    killed = d / "killed.h5"
    code = KILLED_WRITER.format(tests=str(Path(__file__).parent), path=str(killed), n=N_ROWS)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "flushed"  # every row is flushed: now kill it
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return {p.stem: p for p in (d / "acquired.h5", d / "simulated.h5", killed)}


def read_everything(path: Path) -> int:
    """Every attribute, row, event and estimate of the log; the number of sample rows read."""
    with LogReader(path) as r:
        r.attrs, r.rig_info, r.complete
        n = sum(len(b) for b in r.iter_batches(700))
        r.segments()
        r.events()
        if r.has_truth:
            r.truth()
        if r.has_reference:
            sum(len(b) for b in r.iter_batches(700, accel_from="reference"))
        for m in r.estimate_methods():
            r.estimates(m)
        r.column("batches/n_rows")
        r.refresh()
        return n


def test_undamaged_logs_read_whole(logs, tmp_path):
    for name, original in logs.items():
        path = tmp_path / f"{name}.h5"
        shutil.copyfile(original, path)
        assert read_everything(path) == N_ROWS
        with LogReader(path) as r:
            assert r.complete == (name != "killed")
            np.testing.assert_array_equal(SampleBatch.concat(list(r.iter_batches())).seq, np.arange(N_ROWS))


damage = st.lists(st.tuples(st.sampled_from(["flip", "zero", "truncate"]), st.floats(0.0, 1.0), st.integers(0, 255)),
                  min_size=1, max_size=6)


@FUZZ
@given(st.sampled_from(["acquired", "simulated", "killed"]), damage)
def test_damaged_logs_read_or_raise_log_format_error(logs, tmp_path_factory, which, ops):
    data = bytearray(logs[which].read_bytes())
    for kind, where, value in ops:
        pos = int(where * (len(data) - 1))
        if kind == "flip":
            data[pos] ^= value or 1
        elif kind == "zero":
            data[pos:pos + 1 + value * 4] = bytes(len(data[pos:pos + 1 + value * 4]))
        else:
            del data[max(pos, 1):]
    path = tmp_path_factory.mktemp("damaged") / "log.h5"
    path.write_bytes(bytes(data))
    try:
        read_everything(path)
    except LogFormatError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
