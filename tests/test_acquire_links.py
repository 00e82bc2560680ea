"""Whole `rig acquire` sessions against the emulator (as fast as possible) over every link: pty
and TCP (`rig mock` subprocess), slcan over a pty (`rig mock` subprocess) and python-can virtual
(in process). Spin-up, record, stop; every recorded row checked against the Simulator."""
from __future__ import annotations

import can
import numpy as np
import pytest
import tomli_w

from acquire_support import assert_rows_match_simulator, link_args, raw_counts_exact, rig_mock
from daq.cli import main
from daq.layout import LogReader, read_estimates
from mock_hw.emulator import EmulatorConfig
from mock_hw.model import load_scene
from mock_hw.serve import virtual_rig
from mock_support import host_stopped_discs, reference_rows, scene_table, write_scene
from wire import CanId

RATES = (100.0, -90.0, 95.0)
DURATION_S = 1.5
SERIAL_ODR_HZ = 2000.0
CAN_ODR_HZ = 250.0
"""python-can's slcan client reads a byte at a time: a low rate keeps the CAN runs short."""


@pytest.fixture(scope="module")
def serial_scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("acq") / "scene.toml", scene_table(odr_hz=SERIAL_ODR_HZ))


@pytest.fixture(scope="module")
def can_scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("acq") / "scene.toml", scene_table(odr_hz=CAN_ODR_HZ))


def _speeds() -> list[str]:
    return ["--speeds", ",".join(f"{r:g}" for r in RATES)]


def _check_session_log(log: LogReader, scene, given: dict) -> None:
    """What every completed session log holds."""
    assert log.complete and log.attr("source") == "acquire"
    assert log.rig_info == reference_rows(scene, 0)[1]  # what the rig said in identify()
    assert log.attr("session") == given
    n = log.n_samples
    np.testing.assert_array_equal(log.column("samples/seq", 0, n), np.arange(n))  # no gap, no repeat
    assert set(log.segments()) == {0}
    assert raw_counts_exact(log)
    assert assert_rows_match_simulator(log, scene, RATES) == n
    first, rows = log.column("batches/first_row"), log.column("batches/n_rows")
    np.testing.assert_array_equal(first, np.concatenate([[0], np.cumsum(rows)[:-1]]))
    assert rows.sum() == n and np.all(np.diff(log.column("batches/host_time")) >= 0)
    notes = [e for e in log.events() if e["kind"] == "estimator"]  # the live estimator's notices
    assert all(isinstance(e["message"], str) and e["message"] for e in notes)
    ev = [e for e in log.events() if e["kind"] != "estimator"]
    k = [e["kind"] for e in ev]
    assert k[:2] == ["speed_command", "stream_start"] and k[-2:] == ["speed_command", "stop"]
    assert ev[0]["disc_rates_rad_s"] == list(RATES) and ev[-2]["disc_rates_rad_s"] == [0, 0, 0]
    assert k.count("at_speed") == 1 and "stream_stop" in k
    at = ev[k.index("at_speed")]
    # the first row with every disc within 2 % (at least 1 rad/s) of its command
    rate = log.column("samples/disc_rate", 0, n)
    ok = np.all(np.abs(rate - RATES) <= np.maximum(0.02 * np.abs(RATES), 1.0), axis=1)
    t = log.column("samples/t", 0, n)
    assert at["t_s"] == t[np.argmax(ok)] and not ok[0]
    assert t[-1] - at["t_s"] >= DURATION_S  # recorded for the duration once at speed
    assert ev[-1]["outcome"] == "completed" and ev[-1]["samples"] == n


@pytest.mark.parametrize("link", ["pty", "tcp"])
def test_serial_session_records_every_row_the_emulator_sent(link, serial_scene, tmp_path, capsys):
    out = tmp_path / "run.h5"
    with rig_mock(serial_scene, tmp_path, link) as mock:
        rc = main(["acquire", *link_args(link, mock.url), *_speeds(), "--duration", str(DURATION_S),
                   "-o", str(out), "--quiet"])
        assert rc == 0, "".join(capsys.readouterr())
        mrc, summary, err = mock.stop()
    assert mrc == 0, err
    assert host_stopped_discs(summary), summary["events"][-3:]
    with LogReader(out) as log:
        assert log.n_samples == summary["rows_sent"] > DURATION_S * SERIAL_ODR_HZ
        _check_session_log(log, serial_scene, {"port": mock.url, "speeds": list(RATES), "duration": DURATION_S,
                                               "output": str(out), "quiet": True})
    assert capsys.readouterr().out.startswith(f"{out}: {summary['rows_sent']} samples")


def _can_log_rows(path) -> tuple[list[int], int]:
    """From a CAN frame log: the 16-bit sequence numbers of the complete rows received (a DISC_Z
    frame ends a row), and the number of SET_SPEED frames sent."""
    rows, set_speed = [], 0
    for m in can.LogReader(str(path)):
        if m.is_rx and m.arbitration_id == CanId.DISC_Z:
            rows.append(int.from_bytes(m.data[:2], "little"))
        if not m.is_rx and m.arbitration_id == CanId.SET_SPEED:
            set_speed += 1
    return rows, set_speed


def _check_can_session(out, frames, scene, spec: str, rows_sent: int) -> None:
    with LogReader(out) as log:
        n = log.n_samples
        _check_session_log(log, scene, {"can": spec, "speeds": list(RATES), "duration": DURATION_S,
                                        "output": str(out), "quiet": True, "can_log": str(frames)})
        logged = log.events()[-1]["can_frames_logged"]
    rows, set_speed = _can_log_rows(frames)
    assert set_speed == 2  # the command and the stop
    # every row the emulator sent crossed the bus and was recorded, in order, including the rows
    # queued behind the stop's acknowledgement (CAN sends replies ahead of queued rows)
    assert rows == [s % 65536 for s in range(n)]
    assert n == rows_sent
    assert logged >= 4 * len(rows)


def test_slcan_session_and_can_frame_log(can_scene, tmp_path, capsys):
    out, frames = tmp_path / "run.h5", tmp_path / "frames.asc"
    with rig_mock(can_scene, tmp_path, "slcan") as mock:
        spec = f"slcan:{mock.url}?sleep_after_open=0"
        rc = main(["acquire", "--can", spec, *_speeds(), "--duration", str(DURATION_S), "-o", str(out),
                   "--can-log", str(frames), "--quiet"])
        assert rc == 0, "".join(capsys.readouterr())
        mrc, summary, err = mock.stop()
    assert mrc == 0, err
    assert host_stopped_discs(summary)
    _check_can_session(out, frames, can_scene, spec, summary["rows_sent"])


def test_virtual_can_session_from_a_session_file(can_scene, tmp_path, capsys):
    """The settings come from a session file; the command line overrides two of them."""
    channel = "acq-virtual"
    out, frames = tmp_path / "run.h5", tmp_path / "frames.blf"
    session = tmp_path / "session.toml"
    session.write_text(tomli_w.dumps({"can": f"virtual:{channel}", "speed": 50.0, "duration": 99.0,
                                      "output": str(out), "quiet": True, "can_log": str(frames)}))
    emu = virtual_rig(load_scene(can_scene), channel, EmulatorConfig(realtime=False), unbounded=True).start()
    try:
        rc = main(["acquire", "--config", str(session), *_speeds(), "--duration", str(DURATION_S)])
        assert rc == 0, "".join(capsys.readouterr())
    finally:
        emu.stop()
    summary = emu.emulator.summary()
    assert host_stopped_discs(summary)
    _check_can_session(out, frames, can_scene, f"virtual:{channel}", summary["rows_sent"])


def test_live_estimates_equal_reprocessing_the_log(serial_scene, tmp_path, capsys):
    """The live estimator sees the same rows as `rig reprocess` later: same estimates."""
    out = tmp_path / "run.h5"
    with rig_mock(serial_scene, tmp_path, "pty") as mock:
        rc = main(["acquire", "--port", mock.url, *_speeds(), "--duration", "2", "-o", str(out), "--quiet",
                   "--method", "quarter-turn", "--method", "demod", "--param", "window_turns=2"])
        assert rc == 0, "".join(capsys.readouterr())
        mock.stop()
    est_qt, est_demod = tmp_path / "qt.est.h5", tmp_path / "demod.est.h5"
    assert main(["reprocess", str(out), "-o", str(est_qt), "--method", "quarter-turn", "--quiet"]) == 0
    assert main(["reprocess", str(out), "-o", str(est_demod), "--method", "demod", "--window-turns", "2",
                 "--quiet"]) == 0
    with LogReader(out) as log:
        assert log.attr("session")["param"] == {"window_turns": "2"}
        for m, path in (("quarter-turn", est_qt), ("demod", est_demod)):
            live, again = log.estimates(m), read_estimates(path, m)
            assert len(live["t"]) == len(again["t"]) > 10
            np.testing.assert_array_equal(live["valid"], again["valid"])
            np.testing.assert_allclose(live["accel"], again["accel"], rtol=0, atol=1e-9, equal_nan=True)
            assert np.isfinite(live["accel"][live["valid"] == 1]).all()
