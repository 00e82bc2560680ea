"""Writers and what they may write over: a log's writer holds its lock from start to close, a
second writer is refused (even with --overwrite, exit 2); --overwrite replaces only a regular
file (never a device node, a FIFO or a symbolic link, for `rig sim` and `rig acquire`); a
writer whose path no longer names its file at the close fails loudly (exit 4)."""
from __future__ import annotations

import os
import signal
import stat

import numpy as np
import pytest

from acquire_support import AcquireProcess, rig_mock
from daq.layout import LogReader, LogWriter
from daq.logfiles import LogBusy, holder, lock_path
from log_support import WriterProcess, one_error_line, rig
from mock_support import scene_table, write_scene
from rigcore.errors import LogLost, UserError
from test_layout import make_batch

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("lock") / "scene.toml", scene_table(odr_hz=1000.0, duration_s=1.0))


def test_the_lock_is_held_from_start_to_close_and_seen_by_others(tmp_path):
    path = tmp_path / "run.h5"
    assert holder(path) is None
    with WriterProcess(path) as w:
        w.rows(800)
        h = holder(path)
        assert h is not None and h.pid == w.pid and h.write_path == path
        with pytest.raises(LogBusy, match=rf"{path}: being written by process {w.pid}"):
            LogWriter(path, source="sim", attrs={}, overwrite=True)
        w.close()
    assert holder(path) is None and not lock_path(path).exists()
    with LogReader(path) as r:
        assert r.complete and r.n_samples == 800


def test_two_writers_in_one_process_are_refused_too(tmp_path):
    path = tmp_path / "run.h5"
    with LogWriter(path, source="sim", attrs={}) as w:
        w.append(make_batch(0, 10))
        with pytest.raises(LogBusy):
            LogWriter(path, source="sim", attrs={}, overwrite=True)
    with LogWriter(path, source="sim", attrs={}, overwrite=True) as w:  # the lock went with the close
        w.append(make_batch(0, 5))
    with LogReader(path) as r:
        assert r.n_samples == 5


def test_a_killed_writer_leaves_no_lock_held(tmp_path):
    path = tmp_path / "run.h5"
    w = WriterProcess(path)
    w.rows(400)
    w.kill()
    assert lock_path(path).exists() and holder(path) is None  # the kernel let go with the process
    with pytest.raises(UserError, match="file exists"):  # the killed log is not replaced unasked
        LogWriter(path, source="sim", attrs={})


def test_a_second_session_with_overwrite_is_refused_and_the_first_keeps_its_rows(scene, tmp_path):
    out = tmp_path / "same.h5"
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
    with rig_mock(scene, tmp_path / "a", "pty", fast=False) as mock_a, rig_mock(scene, tmp_path / "b", "pty") as mock_b:
        a = AcquireProcess(["--port", mock_a.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            a.wait_for(lambda phase, n: phase == "recording")
            b = rig("acquire", "--port", mock_b.url, "--speed", "100", "--duration", "1", "-o", str(out),
                    "--overwrite", "--quiet")
            one_error_line(b, "acquire", str(out), f"being written by process {a.proc.pid}", "--overwrite")
            assert b.returncode == 2 and b.stdout == ""
            sim = rig("sim", str(scene), "-o", str(out), "--overwrite", "--quiet")
            one_error_line(sim, "sim", f"being written by process {a.proc.pid}")
            assert sim.returncode == 2
            a.wait_for(lambda phase, n: n >= 2000)
            a.proc.send_signal(signal.SIGINT)
            rc, stdout, err = a.finish()
        finally:
            a.kill()
    assert rc == 130, err
    with LogReader(out) as log:  # the first session's rows, all of them
        assert log.complete and log.attr("source") == "acquire"
        assert log.events()[-1]["samples"] == log.n_samples >= 2000
        assert np.all(np.diff(log.column("samples/seq")) == 1)
    assert sorted(p.name for p in tmp_path.glob(".same.h5*")) == []


def _special_file(path, kind: str):
    """A FIFO, a character device (/dev/null's numbers) or a symbolic link at `path`; returns a
    check that it is still there as it was."""
    if kind == "fifo":
        os.mkfifo(path)
        return lambda: stat.S_ISFIFO(os.lstat(path).st_mode)
    if kind == "chardev":
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except PermissionError:
            pytest.skip("making a device node needs CAP_MKNOD (root), which this user lacks")
        return lambda: stat.S_ISCHR(os.lstat(path).st_mode) and os.lstat(path).st_rdev == os.makedev(1, 3)
    target = path.with_name("target.h5")
    target.write_bytes(b"not to be touched")
    path.symlink_to(target.name)
    return lambda: os.path.islink(path) and target.read_bytes() == b"not to be touched"


@pytest.mark.parametrize("kind", ["fifo", "chardev", "symlink"])
@pytest.mark.parametrize("command", ["sim", "acquire"])
def test_overwrite_replaces_only_a_regular_file(scene, tmp_path, kind, command):
    out = tmp_path / "node.h5"
    unchanged = _special_file(out, kind)
    if command == "sim":
        r = rig("sim", str(scene), "-o", str(out), "--overwrite", "--quiet")
    else:
        with rig_mock(scene, tmp_path, "pty") as mock:
            r = rig("acquire", "--port", mock.url, "--speed", "100", "--duration", "0.5", "-o", str(out),
                    "--overwrite", "--quiet")
    assert r.returncode == 2, r.stdout + r.stderr
    one_error_line(r, command, str(out), "not a regular file", "never written over")
    assert unchanged()
    assert not list(tmp_path.glob(".node.h5*"))  # no replacement, no lock left


def test_without_overwrite_a_fifo_is_not_called_a_file_to_overwrite(scene, tmp_path):
    out = tmp_path / "pipe.h5"
    os.mkfifo(out)
    r = rig("sim", str(scene), "-o", str(out), "--quiet")
    one_error_line(r, "sim", "is a FIFO, not a regular file")
    assert r.returncode == 2 and stat.S_ISFIFO(os.lstat(out).st_mode)


@pytest.mark.parametrize("change", ["renamed", "deleted", "replaced"])
def test_a_writer_whose_path_no_longer_names_its_file_fails_loudly(tmp_path, change):
    path, other = tmp_path / "run.h5", tmp_path / "other.h5"
    w = LogWriter(path, source="acquire", attrs={})
    w.append(make_batch(0, 100))
    w.flush()
    if change == "renamed":
        os.rename(path, other)
    elif change == "deleted":
        path.unlink()
    else:
        other.write_bytes(b"another program's file")
        os.replace(other, path)
    with pytest.raises(LogLost, match=rf"{path}: the log being written was moved, replaced or deleted .*100 samples"):
        w.close()
    assert holder(path) is None
    if change == "renamed":  # the file itself is whole, under its new name
        with LogReader(other) as r:
            assert r.n_samples == 100 and r.complete
    elif change == "replaced":
        assert path.read_bytes() == b"another program's file"  # never marked or moved through the path


def test_a_replacement_whose_file_went_leaves_the_old_log(tmp_path):
    path = tmp_path / "run.h5"
    with LogWriter(path, source="sim", attrs={}) as w:
        w.append(make_batch(0, 10))
    before = path.read_bytes()
    w = LogWriter(path, source="acquire", attrs={}, overwrite=True)
    w.append(make_batch(0, 50))
    (partial,) = tmp_path.glob(".run.h5.partial-*")
    partial.rename(tmp_path / "elsewhere.h5")
    with pytest.raises(LogLost, match=r"as \.run\.h5\.partial-\d+, to replace it"):
        w.close()
    assert path.read_bytes() == before


def test_acquire_fails_loudly_when_its_log_is_replaced_during_the_run(scene, tmp_path):
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            acq.wait_for(lambda phase, n: phase == "recording")
            (tmp_path / "other").write_bytes(b"another program's file")
            os.replace(tmp_path / "other", out)
            acq.proc.send_signal(signal.SIGINT)
            rc, stdout, err = acq.finish()
        finally:
            acq.kill()
    assert rc == 4, err
    errors = [line for line in err.splitlines() if line.startswith("rig acquire: error:")]
    assert len(errors) == 1 and "moved, replaced or deleted by another program" in errors[0], err
    assert "Traceback" not in err
    assert out.read_bytes() == b"another program's file"
