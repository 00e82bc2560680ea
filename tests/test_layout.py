"""The HDF5 log layout: round trip, crash safety under SIGKILL, overwrite rules, corrupt files."""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from daq.layout import LogContents, LogReader, LogWriter
from rigcore.batch import SampleBatch
from rigcore.errors import LogFormatError, UserError
from rigcore.riginfo import RigInfo


def make_batch(start: int, n: int) -> SampleBatch:
    """Deterministic rows: every value is a function of its row index."""
    i = np.arange(start, start + n)
    t = i * 250e-6
    accel = np.stack([np.sin(i * 0.1), np.cos(i * 0.1), i * 1e-3], axis=1)
    angle = np.mod(np.stack([t * 100, t * 100 + 1, t * 100 + 2], axis=1), 2 * np.pi)
    rate = np.full((n, 3), 100.0)
    return SampleBatch(t, accel, angle, rate, i.astype(np.int64), host_time_s=1e9 + start)


def test_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    rig = RigInfo(serial_number="T-1")
    with LogWriter(path, source="sim", attrs={"rig": rig.to_dict(), "scene": {"k": [1, 2]}},
                   contents=LogContents(truth=True, reference=True), chunk_rows=100) as w:
        for start in range(0, 1000, 137):
            b = make_batch(start, min(137, 1000 - start))
            w.append(b)
            w.append_truth(b.accel_m_s2 + 1, b.accel_m_s2 + 2)
            w.append_reference(b.accel_m_s2 + 3)
        w.add_event("gap", t_s=0.5, missing=3)
    with LogReader(path) as r:
        assert r.complete and r.n_samples == 1000
        assert r.rig_info == rig
        assert r.attr("scene") == {"k": [1, 2]}
        whole = SampleBatch.concat(list(r.iter_batches(chunk_rows=333)))
        ref = make_batch(0, 1000)
        for name in ("t_s", "accel_m_s2", "angle_rad", "disc_rate_rad_s", "seq"):
            np.testing.assert_array_equal(getattr(whole, name), getattr(ref, name))
        t, acc, om = r.truth()
        np.testing.assert_array_equal(t, ref.t_s)
        np.testing.assert_array_equal(acc, ref.accel_m_s2 + 1)
        fixed = SampleBatch.concat(list(r.iter_batches(accel_from="reference")))
        np.testing.assert_array_equal(fixed.accel_m_s2, ref.accel_m_s2 + 3)
        (ev,) = r.events()
        assert ev["kind"] == "gap" and ev["missing"] == 3 and ev["t_s"] == 0.5
        assert r.column("batches/n_rows").sum() == 1000


def test_existing_file_needs_overwrite_and_survives_a_failed_replacement(tmp_path):
    path = tmp_path / "run.h5"
    with LogWriter(path, source="sim", attrs={}) as w:
        w.append(make_batch(0, 10))
    with pytest.raises(UserError, match="exists"):
        LogWriter(path, source="sim", attrs={})
    with pytest.raises(RuntimeError):
        with LogWriter(path, source="sim", attrs={}, overwrite=True) as w:
            w.append(make_batch(0, 5))
            raise RuntimeError("session failed")
    with LogReader(path) as r:  # the old file is untouched
        assert r.n_samples == 10 and r.complete
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]
    with LogWriter(path, source="sim", attrs={}, overwrite=True) as w:
        w.append(make_batch(0, 5))
    with LogReader(path) as r:
        assert r.n_samples == 5


def test_unwritable_path(tmp_path):
    with pytest.raises(UserError, match="cannot create"):
        LogWriter(tmp_path / "no" / "such" / "dir.h5", source="sim", attrs={})


@pytest.mark.parametrize("damage", ["garbage", "truncated", "not-a-log", "bad-json", "bad-version"])
def test_corrupt_files_give_format_errors(tmp_path, damage):
    path = tmp_path / "bad.h5"
    if damage == "garbage":
        path.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 8)
    elif damage == "not-a-log":
        with h5py.File(path, "w") as f:
            f["x"] = 1
    else:
        with LogWriter(path, source="sim", attrs={"rig": RigInfo().to_dict()}) as w:
            w.append(make_batch(0, 50000))
        if damage == "truncated":
            data = path.read_bytes()
            path.write_bytes(data[: len(data) // 3])
        else:
            with h5py.File(path, "r+") as f:
                if damage == "bad-json":
                    f.attrs["rig"] = "{not json"
                else:
                    f.attrs["format_version"] = 99
    with pytest.raises(LogFormatError):
        with LogReader(path) as r:
            r.rig_info
            list(r.iter_batches())


WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_layout import make_batch
    from daq.layout import LogWriter
    w = LogWriter({path!r}, source="acquire", attrs={{}}, flush_interval_s=0.0, chunk_rows=512)
    start = 0
    while True:
        w.append(make_batch(start, 400))
        start += 400
        w.flush()
        print(start, flush=True)
""")


def test_sigkill_leaves_a_readable_file_with_every_flushed_row(tmp_path):
    path = tmp_path / "killed.h5"
    code = WRITER.format(tests=str(__import__("pathlib").Path(__file__).parent), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    flushed = 0
    for line in proc.stdout:  # synchronise on what the writer says it flushed
        flushed = int(line)
        if flushed >= 40000:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with LogReader(path) as r:
        assert not r.complete
        n = r.n_samples
        assert n >= flushed
        got = SampleBatch.concat(list(r.iter_batches()))
        ref = make_batch(0, n)
        np.testing.assert_array_equal(got.accel_m_s2, ref.accel_m_s2)
        np.testing.assert_array_equal(got.seq, ref.seq)
