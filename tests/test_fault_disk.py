"""A full disk during a session: `rig acquire` under a file size limit (RLIMIT_FSIZE, set in the
child before it runs; SIGXFSZ ignored so a write beyond it fails instead of killing it). The
log stops taking rows before HDF5 would meet the failed write (it does not survive one), the
session says why (its summary line, and the loss line if rows were taken but not written;
exit 1), the discs are commanded to stop, and the file is closed complete and readable, holding
every row written up to then; the free-space side of the check is shown with a file system
reporting little room."""
from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
from collections import namedtuple

import numpy as np
import pytest

from daq.layout import CLOSE_RESERVE_BYTES, LogReader, LogWriter
from fault_support import GUARD_S, RATE_RAD_S, Outcome, check_rows, events, fault_scene, report, rig_command, rig_env
from mock_support import REPO, RigMockProcess, host_stopped_discs
from rigcore.batch import SampleBatch
from rigcore.errors import StorageFull

pytestmark = pytest.mark.timeout(180)
ODR_HZ = 4000.0
LIMIT_BYTES = 24 << 20
"""As fast as possible the session takes ~80 000 rows (7 MB before compression) between flushes:
the limit leaves room for a few of them."""


def file_size_limit(limit_bytes: int):
    """preexec_fn: the child may write files up to `limit_bytes`; a write beyond fails (EFBIG)."""
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    return apply


def test_a_full_disk_stops_the_session_cleanly_and_keeps_the_file(tmp_path):
    scene = fault_scene(tmp_path / "scene.toml", ODR_HZ)
    out = tmp_path / "run.h5"
    # not about the watchdog: room for a host that a busy machine holds up
    mock = RigMockProcess(scene, ["--pty", "--fast", "--watchdog-ms", "5000"], tmp_path / "mock.json")
    try:
        acq = subprocess.run(rig_command("acquire", "--port", mock.url, "--speed", str(RATE_RAD_S), "-o", str(out),
                                         "--duration", "600", "--quiet", "--method", "none"),
                             cwd=REPO, env=rig_env(), capture_output=True, text=True, timeout=GUARD_S,
                             preexec_fn=file_size_limit(LIMIT_BYTES))
        _, summary, _ = mock.stop()
    finally:
        if mock.proc.poll() is None:
            mock.proc.kill()
    assert acq.returncode == 1, acq.stderr
    assert acq.stderr == ""  # no traceback, no HDF5 error stack
    line, *loss = acq.stdout.strip().splitlines()
    assert "disk_full" in line and "no room left for the log" in line and str(out) in line
    written = int(re.search(r"writing stopped after (\d+) samples", line)[1])
    assert host_stopped_discs(summary), summary["events"][-3:]
    assert out.stat().st_size <= LIMIT_BYTES
    with LogReader(out) as log:
        assert log.complete
        n = log.n_samples
        assert n == written > 0
        np.testing.assert_array_equal(log.column("samples/seq", 0, n), np.arange(n))
        check_rows(log, scene)
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "disk_full" and stop["samples"] == n
        assert n + stop["rows_not_written"] <= summary["rows_sent"]
        not_written = stop["rows_not_written"]
        assert stop["lost_rows"] == not_written
        # rows taken but not written are lost, and said so (there may be none: the limit can fall
        # between two flushes with nothing pending)
        assert bool(loss) == (not_written > 0)
        for verdict in loss:
            assert verdict.startswith(f"{out}: LOSS: {not_written} of {n + not_written} rows lost")
            assert f"{not_written} not written (no room" in verdict
    size = out.stat().st_size
    report(Outcome(
        fault=f"disk full (file size limit {LIMIT_BYTES >> 20} MiB)", link="serial (pty)", order=60,
        injected=f"RLIMIT_FSIZE {LIMIT_BYTES} bytes on rig acquire",
        detected=f"writing stopped {(LIMIT_BYTES - size) / 2**20:.1f} MiB short of the limit (the next flush would "
                 "not have fitted with the reserve): 'disk_full' outcome, exit 1; "
                 + ("the summary line and the loss line" if not_written else "the summary line"),
        samples_sent=summary["rows_sent"], samples_stored=n, samples_lost=summary["rows_sent"] - n,
        recovery=f"none (needs room): discs stopped, file closed complete at {size} bytes; "
                 f"{not_written} rows received after the last write not stored",
        extra={}))


def test_rig_sim_without_room_is_one_line_and_exit_2(tmp_path):
    scene = fault_scene(tmp_path / "scene.toml", ODR_HZ)
    out = tmp_path / "sim.h5"
    sim = subprocess.run(rig_command("sim", str(scene), "-o", str(out), "--duration", "20", "--quiet"), cwd=REPO,
                         env=rig_env(), capture_output=True, text=True, timeout=GUARD_S,
                         preexec_fn=file_size_limit(2 << 20))
    assert sim.returncode == 2
    (line,) = sim.stderr.strip().splitlines()
    assert line.startswith("rig sim: error: ") and "no room left for the log" in line
    with LogReader(out) as log:  # what was written is a readable, closed log
        assert log.complete


Statvfs = namedtuple("Statvfs", "f_bavail f_frsize")


def test_little_free_space_on_the_disk_stops_the_rows_too(tmp_path, monkeypatch):
    path = tmp_path / "run.h5"
    w = LogWriter(path, source="acquire", attrs={}, flush_interval_s=float("inf"), chunk_rows=256)
    z = np.zeros((1000, 3))
    batch = SampleBatch(np.arange(1000.0), z, z, z, np.arange(1000))
    w.append(batch)
    w.flush()  # room enough
    free = {"bytes": w.room_bytes()}
    monkeypatch.setattr(os, "statvfs", lambda p: Statvfs(free["bytes"] // 4096, 4096))
    free["bytes"] = CLOSE_RESERVE_BYTES  # the disk filled up meanwhile (another writer)
    w.append(batch)
    with pytest.raises(StorageFull, match="no room left"):
        w.flush()
    w.append(batch)  # dropped
    w.add_event("stop", outcome="disk_full")  # events still go in, from the reserve
    w.close()  # told already: no second error
    assert w.rows_dropped == 2000
    with LogReader(path) as r:
        assert r.complete and r.n_samples == 1000
        assert [e["kind"] for e in r.events()] == ["stop"]
