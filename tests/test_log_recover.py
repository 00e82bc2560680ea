"""`rig recover`: a log left by a killed writer (only a SWMR reader opens it) becomes readable by
any HDF5 reader with every row the SWMR reader saw; `rig inspect` says to run it; the
unfinished replacement a killed --overwrite left is named by inspect and adopted by
`recover --adopt`; format-1 logs still open (with a warning) and `--compat` rewrites them."""
from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from daq.commands.sim import simulate_to_log
from daq.layout import FORMAT_VERSION, LogReader
from log_support import (
    WriterProcess,
    assert_same_contents,
    checksummed,
    contents,
    killed_log,
    one_error_line,
    rig,
    write_format1_log,
)
from mock_hw.model import load_scene
from mock_support import scene_table, write_scene
from rigcore.riginfo import RigInfo

pytestmark = pytest.mark.timeout(180)


def plain_open_fails(path) -> bool:
    """What any HDF5 reader but a SWMR one does with a file a killed writer left."""
    try:
        h5py.File(path, "r").close()
    except OSError as exc:
        assert "open for write" in str(exc)
        return True
    return False


def test_recover_makes_a_killed_log_readable_keeping_every_row(tmp_path):
    path = killed_log(tmp_path / "run.h5", rows=4000)
    assert plain_open_fails(path)
    seen = contents(path)  # what a SWMR reader sees
    assert len(seen["/samples/t"]) == 4000
    with h5py.File(path, "r", swmr=True) as f:
        attrs_before = dict(f.attrs)

    shown = rig("inspect", str(path))
    assert shown.returncode == 0, shown.stderr
    assert f"its writer was killed; only a SWMR reader opens it: `rig recover {path}`" in shown.stdout

    r = rig("recover", str(path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (f"{path}: rewritten in place with every row (4000 samples, 10 events); it opens in any "
                                "HDF5 reader (1.10 or newer); still marked incomplete: its writer did not close it")
    assert not plain_open_fails(path)
    assert_same_contents(contents(path), seen)
    with h5py.File(path, "r") as f:
        assert f["truth/t"] == f["samples/t"]  # still one dataset under two names
        for key, value in attrs_before.items():
            if key not in ("format_version", "complete"):
                assert f.attrs[key] == value, key
        assert f.attrs["complete"] == 0 and f.attrs["format_version"] == FORMAT_VERSION
        note = json.loads(f.attrs["recovered"])
        assert note["from"] == "run.h5" and note["reason"] == "its writer was killed"
    assert all(checksummed(path).values())
    with LogReader(path) as log:
        assert not log.complete and log.n_samples == 4000 and log.warning is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]  # no lock, no temporary file left

    again = rig("recover", str(path))
    assert again.returncode == 0 and "nothing to recover" in again.stdout


def test_recover_refuses_a_log_being_written(tmp_path):
    path = tmp_path / "run.h5"
    with WriterProcess(path) as w:
        w.rows(800)
        r = rig("recover", str(path))
        assert r.returncode == 2
        one_error_line(r, "recover", f"being written by process {w.pid}", "once its writer is gone")
        w.rows(400)  # the writer went on undisturbed
        w.close()
    with LogReader(path) as log:
        assert log.complete and log.n_samples == 1200


def test_a_killed_overwrite_is_named_by_inspect_and_adopted_by_recover(tmp_path):
    scene = load_scene(write_scene(tmp_path / "s.toml", scene_table(odr_hz=500.0, duration_s=1.0)))
    path = tmp_path / "run.h5"
    simulate_to_log(scene, path, progress=False)
    old = path.read_bytes()
    partial = killed_log(path, rows=2000, overwrite=True)
    assert partial.name.startswith(".run.h5.partial-") and path.read_bytes() == old
    seen = contents(partial)

    shown = rig("inspect", str(path))
    assert shown.returncode == 0, shown.stderr
    (line,) = [x for x in shown.stdout.splitlines() if x.startswith("newer ")]
    assert partial.name in line and "2000 samples" in line and f"`rig recover {path} --adopt`" in line

    plain = rig("recover", str(path))
    assert plain.returncode == 0 and "--adopt" in plain.stdout and path.read_bytes() == old

    r = rig("recover", str(path), "--adopt", "--quiet")
    assert r.returncode == 0, r.stderr
    assert f"rewritten from {partial.name}" in r.stdout and "2000 samples" in r.stdout
    assert not partial.exists() and not plain_open_fails(path)
    assert_same_contents(contents(path), seen)
    with LogReader(path) as log:
        assert log.attr("source") == "acquire" and log.n_samples == 2000 and not log.complete
    nothing = rig("recover", str(path), "--adopt")
    assert nothing.returncode == 2
    one_error_line(nothing, "recover", "no unfinished replacement")


def test_format_1_logs_open_with_a_warning_and_compat_rewrites_them(tmp_path):
    path = tmp_path / "old.h5"
    cols = write_format1_log(path, rig=RigInfo(serial_number="OLD-1").to_dict())
    with LogReader(path) as log:
        assert log.complete and log.n_samples == len(cols["t"])
        assert "format_version 1" in log.warning and f"rig recover --compat {path}" in log.warning
        np.testing.assert_array_equal(log.column("samples/accel"), cols["accel"])
        assert log.rig_info.serial_number == "OLD-1"
    shown = rig("inspect", str(path))
    assert shown.returncode == 0
    (warning,) = shown.stderr.strip().splitlines()
    assert warning.startswith("rig inspect: warning: ") and "format_version 1" in warning
    assert "no checksums" in shown.stdout

    before = contents(path)
    asked = rig("recover", str(path))
    assert asked.returncode == 0 and "--compat rewrites it" in asked.stdout
    assert contents(path).keys() == before.keys()

    r = rig("recover", "--compat", str(path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_same_contents(contents(path), before)
    with h5py.File(path, "r") as f:
        assert f.attrs["format_version"] == FORMAT_VERSION and f.attrs["complete"] == 1
        assert f.attrs["complete"].dtype == np.uint8  # a number every reader decodes, not h5py's bool enum
        assert f["samples/accel"].compression == "gzip"  # lzf is h5py's own filter
        assert json.loads(f.attrs["recovered"])["from_format_version"] == 1
    assert all(checksummed(path).values())
    with LogReader(path) as log:
        assert log.warning is None and log.complete


def test_an_unfinished_replacement_older_than_the_log_is_not_offered_for_adoption(tmp_path):
    path = tmp_path / "run.h5"
    killed_log(path, rows=400)  # a log (killed, not yet recovered) to replace
    partial = killed_log(path, rows=800, overwrite=True)
    assert rig("recover", str(path), "--quiet").returncode == 0  # the log is newer than the partial now
    os.utime(partial, (1e9, 1e9))
    shown = rig("inspect", str(path))
    (line,) = [x for x in shown.stdout.splitlines() if partial.name in x]
    assert line.startswith("older ") and "--adopt" not in line
    r = rig("recover", str(path), "--adopt")
    assert r.returncode == 2
    one_error_line(r, "recover", f"{partial.name} is older than it")
    assert partial.exists()
    with LogReader(path) as log:
        assert log.n_samples == 400
