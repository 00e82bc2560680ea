"""`rig acquire` on every way out: SIGINT/SIGTERM, SIGKILL, a lost link (with and without
reconnection), a spin-up timeout, and user mistakes (exit 2, one line, nothing written over)."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from acquire_support import AcquireProcess, assert_rows_match_simulator, kinds, rig_mock
from daq.cli import main
from daq.layout import LogReader
from mock_support import host_stopped_discs, scene_table, write_scene

ODR_HZ = 2000.0
SCENE_RATE = 100.0
"""The scene spins up from rest to this: commanding it keeps the rows those of `rig sim`
whenever the command arrives (real-time runs)."""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("faults") / "scene.toml", scene_table(odr_hz=ODR_HZ))


def _one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rig acquire: error: "), err
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_discs_and_closes_a_complete_file(sig, scene, tmp_path):
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            acq.wait_for(lambda phase, n: phase == "recording" and n >= 3000)
            acq.proc.send_signal(sig)
            rc, stdout, err = acq.finish()
        finally:
            acq.kill()
        mrc, summary, _ = mock.stop()
    assert rc == 128 + sig, err
    assert host_stopped_discs(summary), summary["events"][-3:]
    with LogReader(out) as log:
        assert log.complete
        assert log.n_samples == summary["rows_sent"] >= 3000
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(log.n_samples))
        stop = log.events()[-1]
        assert stop["kind"] == "stop" and stop["outcome"] == "interrupted"
        assert signal.Signals(sig).name in stop["reason"]
        assert stop["recorded_s"] < 600
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3)
    assert "interrupted" in stdout


@pytest.mark.parametrize("first, second, after_s", [(signal.SIGTERM, signal.SIGTERM, 0.01),
                                                     (signal.SIGINT, signal.SIGINT, 0.06),
                                                     (signal.SIGTERM, signal.SIGINT, 0.15)])
def test_a_second_signal_keeps_the_session_record(first, second, after_s, scene, tmp_path):
    """A second signal 10-150 ms after the first (an impatient Ctrl-C) cuts the waits short;
    the session still records the stream's stop and its outcome, prints its summary, stops the
    discs and exits with the status of the first signal."""
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            seen = int(acq.wait_for(lambda phase, n: phase == "recording" and n >= 3000)["samples"])
            acq.proc.send_signal(first)
            time.sleep(after_s)  # the interval between the two signals: the fault injected
            acq.proc.send_signal(second)
            rc, stdout, err = acq.finish()
        finally:
            acq.kill()
        _, summary, _ = mock.stop()
    assert rc == 128 + first, err
    assert "Traceback" not in err
    assert host_stopped_discs(summary), summary["events"][-3:]
    assert f"interrupted: {signal.Signals(first).name}" in stdout.strip().splitlines()[-1]
    with LogReader(out) as log:
        assert log.complete
        k = kinds(log)
        assert "stream_stop" in k and k[-1] == "stop"
        stop = log.events()[-1]
        assert stop["outcome"] == "interrupted" and signal.Signals(first).name in stop["reason"]
        assert stop["samples"] == log.n_samples >= seen
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(log.n_samples))
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3)


def test_sigkill_leaves_every_sample_up_to_a_second_before_the_kill(scene, tmp_path, capsys):
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            acq.wait_for(lambda phase, n: n > 0)  # the file exists
            with LogReader(out) as follower:
                while True:  # follow the file's growth (SWMR reader)
                    follower.refresh()
                    seen = follower.n_samples
                    if seen >= 2 * ODR_HZ:
                        break
                    time.sleep(0.02)  # polling period of the follower
            acq.proc.send_signal(signal.SIGKILL)
            t_kill = time.time()
            acq.proc.wait()
        finally:
            acq.kill()
        mrc, summary, _ = mock.stop()
    # the emulator saw the link close with the discs commanded: its own safe stop stopped them
    assert summary["discs_stopped"]
    with LogReader(out) as log:
        assert not log.complete
        n = log.n_samples
        assert n >= seen
        host_time = log.column("batches/host_time")
        last_row = log.column("batches/first_row")[-1] + log.column("batches/n_rows")[-1]
        assert host_time[-1] >= t_kill - 1.0  # rows received up to 1 s before the kill are there
        assert last_row <= n
        assert np.all(np.diff(log.column("samples/seq", 0, n)) == 1)  # real time: from the stream's start on
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3, counts=1.0)
    assert main(["inspect", str(out)]) == 0
    assert "INCOMPLETE" in capsys.readouterr().out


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
        rc = main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "2", "-o", str(out), "--quiet",
                   "--reconnect-s", "10"])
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
