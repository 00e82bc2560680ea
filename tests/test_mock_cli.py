"""`rig mock` as a user runs it: user mistakes are one line and exit 2; the first stdout line is
what to open; SIGINT/SIGTERM stop the discs and exit 0; real-time pacing; a pty disconnect
announces the next pty on the next stdout line."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from daq.layout import LogReader
from mock_hw.model import load_scene
from mock_support import (
    REPO,
    RawSerial,
    RigMockProcess,
    reference_rows,
    scene_table,
    stream_until,
    wrapped_counts_error,
    write_scene,
)
from rigcore.batch import SampleBatch
from wire import Hello, Info, Samples, SetSpeed, StartStream


@pytest.fixture
def scene_path(tmp_path):
    return write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0, duration_s=5.0))


def rig_mock(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "daq.cli", "mock", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})


def one_line_error(p: subprocess.CompletedProcess, *needles: str) -> None:
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and all(n in lines[0] for n in needles), p.stderr


def test_missing_scene_is_one_line_exit_2(tmp_path):
    one_line_error(rig_mock("--scene", str(tmp_path / "nope.toml")), "nope.toml")


def test_bad_scene_key_is_one_line_exit_2(tmp_path):
    bad = write_scene(tmp_path / "bad.toml", {**scene_table(), "rig": {"sampling": -5.0}})
    one_line_error(rig_mock("--scene", str(bad)), "bad.toml", "sampling")


def test_bad_faults_key_is_one_line_exit_2(tmp_path):
    bad = write_scene(tmp_path / "f.toml", faults={"drop_rat": 0.1})
    one_line_error(rig_mock("--scene", str(bad)), "f.toml", "[faults] drop_rat", "did you mean 'drop_rate'")
    bad = write_scene(tmp_path / "g.toml", faults={"drop_rate": 3})
    one_line_error(rig_mock("--scene", str(bad)), "g.toml", "[faults] drop_rate", "[0, 1]", "got 3")


@pytest.mark.parametrize("args, needle", [(["--drop-rate", "1.5"], "--drop-rate"),
                                          (["--stall-at", "1"], "--stall-ms"),
                                          (["--tcp", "localhost:http"], "--tcp")])
def test_bad_option_is_one_line_exit_2(scene_path, args, needle):
    one_line_error(rig_mock("--scene", str(scene_path), *args), needle)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_discs_closes_pty_and_exits_0(scene_path, tmp_path, sig):
    link = tmp_path / "rig.tty"
    mock = RigMockProcess(scene_path, ["--pty", "--link", str(link), "--realtime"], tmp_path / "log.json")
    assert mock.url == str(link) and os.readlink(link).startswith("/dev/")
    c = RawSerial(mock.url)
    c.send(Hello())
    c.next(lambda f: isinstance(f.msg, Info))
    c.send(SetSpeed((30.0, 40.0, 50.0)))
    c.send(StartStream())
    c.next(lambda f: isinstance(f.msg, Samples))
    mock.proc.send_signal(sig)  # while the host still has the discs spinning and the stream on
    _, err = mock.proc.communicate(timeout=30)
    assert mock.proc.returncode == 0, err
    c.close()
    s = json.loads(mock.log.read_text())
    stop = next(e for e in s["events"] if e["what"] == "stop requested")
    assert stop["detail"]["target_rates_rad_s"] == [30.0, 40.0, 50.0] and stop["detail"]["streaming"]
    assert s["discs_stopped"] and s["state"] != "STREAMING"
    last = err.strip().splitlines()[-1]
    # the discs were commanded to 0 and turn down under the spin-up time constant: said as such
    assert "at the end: discs stopped (commanded to 0 rad/s; still turning down from" in last
    assert "SPINNING_UP" not in last
    assert not os.path.lexists(link)  # the pty's own number may already be another program's


def test_realtime_rows_come_as_wall_time_passes_and_are_the_simulators(scene_path, tmp_path):
    mock = RigMockProcess(scene_path, ["--pty", "--realtime"], tmp_path / "log.json")
    c = RawSerial(mock.url)
    c.send(Hello())
    c.send(StartStream())
    got = []
    while sum(len(m) for _, m in got) < 300:
        msg = c.next(lambda f: isinstance(f.msg, Samples)).msg
        got.append((time.time(), msg))
    c.close()
    rc, s, err = mock.stop()
    assert rc == 0, err
    boot = next(e for e in s["events"] if e["what"] == "boot")["t_wall_s"]
    for t_recv, m in got:  # a row is never sent before its model time has come
        assert t_recv >= boot + m.t_us[-1] / 1e6 - 1e-3
    seq = np.concatenate([m.first_seq + np.arange(len(m)) for _, m in got])
    rows = np.concatenate([m.rows for _, m in got])
    np.testing.assert_array_equal(np.diff(seq), 1)
    ref, info = reference_rows(scene_path, int(seq[-1]) + 1)
    np.testing.assert_array_equal(rows["t_us"], np.rint(ref.t_s[seq] * 1e6))
    assert (np.max(np.abs(rows["accel_counts"] * info.accel_lsb_m_s2 - ref.accel_m_s2[seq]))
            <= 0.5 * info.accel_lsb_m_s2 * (1 + 1e-9))


@pytest.mark.parametrize("by_link", [False, True], ids=["pty path", "--link"])
def test_pty_disconnect_announces_what_to_open_next_on_the_next_line(scene_path, tmp_path, by_link):
    """The new pty is made while the old one is still open (so it has another number); with
    --link the link is repointed at it, printed again, and removed on exit."""
    link = tmp_path / "rig.tty"
    mock = RigMockProcess(scene_path, ["--pty", "--fast", "--disconnect-at", "0.5",
                                       *(["--link", str(link)] if by_link else [])], tmp_path / "log.json")
    first = os.readlink(link) if by_link else mock.url
    assert mock.url == (str(link) if by_link else first)
    c = RawSerial(mock.url)
    c.send(Hello())
    c.send(StartStream())
    with pytest.raises(serial.SerialException):
        while True:
            c.next(lambda f: isinstance(f.msg, Samples))
    c.close()
    new_url = mock.proc.stdout.readline().strip()
    assert new_url == mock.url if by_link else new_url.startswith("/dev/")
    assert (os.readlink(link) if by_link else new_url) != first
    c2 = RawSerial(new_url)
    c2.send(Hello())
    assert isinstance(c2.next(lambda f: isinstance(f.msg, Info)).msg, Info)
    c2.close()
    rc, s, err = mock.stop()
    assert rc == 0 and s["injected"]["disconnects"] == 1 and s["clients"] == 2, err
    assert not os.path.lexists(link)


def test_link_is_refused_for_tcp_and_over_an_existing_path(scene_path, tmp_path):
    one_line_error(rig_mock("--scene", str(scene_path), "--tcp", "--link", str(tmp_path / "x")), "--link", "--tcp")
    taken = tmp_path / "taken"
    taken.write_text("")
    one_line_error(rig_mock("--scene", str(scene_path), "--link", str(taken)), "--link", "already exists")
    assert taken.read_text() == ""
    one_line_error(rig_mock("--scene", str(scene_path), "--link", str(tmp_path / "no" / "x")), "does not exist")


def test_fast_stream_is_row_for_row_what_rig_sim_writes(scene_path, tmp_path):
    log = tmp_path / "run.h5"
    sim = subprocess.run([sys.executable, "-m", "daq.cli", "sim", str(scene_path), "-o", str(log), "--quiet"],
                         cwd=REPO, capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert sim.returncode == 0, sim.stderr
    with LogReader(log) as reader:
        written = SampleBatch.concat(list(reader.iter_batches()))
        info = reader.rig_info
    mock = RigMockProcess(scene_path, ["--pty", "--fast", "--duration", str(load_scene(scene_path).duration_s)],
                          tmp_path / "log.json")
    c = RawSerial(mock.url)
    c.send(Hello())
    c.send(StartStream())
    got = []  # no SET_SPEED: the discs do what the scene says, as in `rig sim`
    stream_until(c, "end of scene", lambda m: got.append(m.rows))
    c.close()
    assert mock.stop()[0] == 0
    rows = np.concatenate(got)
    assert len(rows) == len(written) > 0
    np.testing.assert_array_equal(rows["t_us"], np.rint(written.t_s * 1e6))
    assert (np.max(np.abs(rows["accel_counts"] * info.accel_lsb_m_s2 - written.accel_m_s2))
            <= 0.5 * info.accel_lsb_m_s2 * (1 + 1e-9))
    enc = rows["encoder_counts"] * (2 * np.pi / info.encoder_cpr)
    assert np.max(wrapped_counts_error(enc, written.angle_rad, info.encoder_cpr)) <= 0.5 + 1e-6
