"""`rig acquire` on every way out but signals (tests/test_fault_signals.py): a lost link (with
and without reconnection), a spin-up timeout, and user mistakes (exit 2, one line, nothing
written over)."""
from __future__ import annotations

import os

import numpy as np
import pytest

from acquire_support import (
    ODR_HZ,
    SCENE_RATE,
    assert_rows_match_simulator,
    kinds,
    rig_mock,
    scene,  # noqa: F401 (the fixture)
)
from daq.cli import main
from daq.layout import LogReader
from mock_support import host_stopped_discs, scene_table, write_scene


def _one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rig acquire: error: "), err
    for w in words:
        assert w in lines[0], lines[0]


def test_lost_link_is_recorded_and_the_file_closed(scene, tmp_path, capsys):
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", "--disconnect-at", "1.5") as mock:
        rc = main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "60", "-o", str(out), "--quiet"])
        _, summary, _ = mock.stop()
    assert rc == 1
    assert summary["injected"]["disconnects"] == 1
    with LogReader(out) as log:
        assert log.complete
        k = kinds(log)
        assert "link_lost" in k and k[-1] == "stop" and "reconnect" not in k
        assert log.events()[-1]["outcome"] == "link_lost"
        n = log.n_samples
        assert 0 < n <= summary["rows_sent"]
        t = log.column("samples/t")
        assert t[-1] < 1.5
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(n))
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3)
    assert "link_lost" in capsys.readouterr().out


def test_reconnects_after_a_lost_link_and_records_the_full_duration(scene, tmp_path, capsys):
    out = tmp_path / "run.h5"
    # what the link held at the disconnect (up to 64 KiB, 0.8 s of rows) is lost: the first
    # segment still reaches speed (0.78 s) but not the duration (2 s)
    with rig_mock(scene, tmp_path, "tcp", "--disconnect-at", "2.5") as mock:
        # --max-loss: what the link held is lost, or not, as the disconnect falls; the loss policy
        # is tested in test_acquire_recovery.py
        rc = main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "2", "-o", str(out), "--quiet",
                   "--reconnect-s", "10", "--max-loss", "0.5"])
        _, summary, _ = mock.stop()
    assert rc == 0, "".join(capsys.readouterr())
    assert summary["clients"] == 2 and host_stopped_discs(summary)
    with LogReader(out) as log:
        assert log.complete
        ev = log.events()
        k = [e["kind"] for e in ev]
        assert k.count("link_lost") == 1 and k.count("reconnect") == 1 and k.count("stream_start") == 2
        assert k.index("link_lost") < k.index("reconnect")
        assert k.count("at_speed") == 2  # spin-up again after the reconnection
        assert ev[-1]["outcome"] == "completed" and ev[-1]["recorded_s"] >= 2.0
        seg = log.segments()
        assert set(seg) == {0, 1} and np.all(np.diff(seg) >= 0)
        seq = log.column("samples/seq")
        assert np.all(np.diff(seq[seg == 0]) == 1) and np.all(np.diff(seq[seg == 1]) == 1)
        assert seq[seg == 1][0] >= seq[seg == 0][-1] + 1  # the same boot: numbering goes on
        assert assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3, by="time") == log.n_samples


def test_spin_up_timeout_stops_the_discs_and_writes_nothing_over(tmp_path, capsys):
    slow = write_scene(tmp_path / "slow.toml", scene_table(odr_hz=ODR_HZ, spin_up_tau_s=50.0))
    out = tmp_path / "run.h5"
    out.write_bytes(b"an earlier run")
    with rig_mock(slow, tmp_path, "pty") as mock:
        rc = main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "5", "-o", str(out),
                   "--overwrite", "--spin-up-timeout", "0.5", "--quiet"])
        _, summary, _ = mock.stop()
    assert rc == 2
    _one_error_line(capsys.readouterr().err, "spin-up timeout", "0.5 s")
    assert host_stopped_discs(summary)
    assert out.read_bytes() == b"an earlier run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mock.json", "run.h5", "slow.toml"]


def test_a_speed_the_rig_refuses_is_one_line_and_writes_nothing(tmp_path, capsys):
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=ODR_HZ))  # max 200 rad/s
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        rc = main(["acquire", "--port", mock.url, "--speeds", "100,250,100", "--duration", "5", "-o", str(out),
                   "--quiet"])
        _, summary, _ = mock.stop()
    assert rc == 2
    _one_error_line(capsys.readouterr().err, "250", "200")
    assert not out.exists() and summary["discs_stopped"]


def test_user_mistakes_are_one_line_and_exit_2(tmp_path, capsys):
    existing = tmp_path / "run.h5"
    existing.write_bytes(b"keep me")
    cases = [
        (["--port", "/dev/no-such-port", "-o", str(tmp_path / "new.h5")], ["/dev/no-such-port"]),
        (["--port", "/dev/no-such-port", "-o", str(existing)], ["file exists", "--overwrite"]),
        (["--port", "/dev/no-such-port", "-o", str(tmp_path / "no" / "run.h5")], ["-o", "does not exist"]),
        (["--port", "/dev/no-such-port", "-o", str(tmp_path)], ["-o", "is a directory"]),
        (["--port", "/dev/no-such-port", "-o", str(tmp_path / "x.h5"), "--method", "nope"], ["--method", "nope"]),
        (["--port", "/dev/no-such-port", "-o", str(tmp_path / "x.h5"), "--bitrate", "500000"], ["--bitrate"]),
        (["--can", "virtual:nobody-there", "-o", str(tmp_path / "x.h5"), "--can-log", str(tmp_path / "f.asc")],
         ["no reply to HELLO"]),  # the frame log goes too
    ]
    for extra, words in cases:
        assert main(["acquire", "--speed", "100", "--duration", "1", *extra]) == 2, extra
        _one_error_line(capsys.readouterr().err, *words)
    assert existing.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["acquire", "--port", "/dev/null", "--speed", "1", "--duration", "1",
                     "-o", str(folder / "run.h5")]) == 2
    finally:
        folder.chmod(0o755)
    _one_error_line(capsys.readouterr().err, "cannot write")
