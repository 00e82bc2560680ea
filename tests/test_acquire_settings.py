"""Session settings (command line over session file, strict keys) and the stream bookkeeping
(segments, gaps, at speed, recorded time) against hand-built rows."""
from __future__ import annotations

import argparse

import numpy as np
import pytest
import tomli_w

from daq.session.book import StreamBook, at_speed_index
from daq.session.options import OPTIONS, SessionError, add_session_arguments, load_settings
from rigcore.batch import SampleBatch
from rigcore.events import EventKind, RigEvent, SeqJump


def _parse(argv: list[str]) -> dict:
    p = argparse.ArgumentParser()
    add_session_arguments(p)
    return vars(p.parse_args(argv))


def _file(tmp_path, table: dict):
    path = tmp_path / "session.toml"
    path.write_text(tomli_w.dumps(table))
    return path


FULL = {"port": "socket://localhost:5000", "speeds": [100.0, -90.0, 95.5], "duration": 12.5,
        "output": "run.h5", "method": ["quarter-turn", "kalman"], "param": {"window_turns": 4},
        "overwrite": True, "reversal_period": 3.0, "tolerance": 0.05, "spin_up_timeout": 9.0,
        "reconnect_s": 20.0, "max_loss": 0.01, "progress": True, "quiet": False, "plot": False, "cal": "cal.toml",
        "framing": "rs-fec"}


def test_every_option_can_come_from_a_session_file(tmp_path):
    assert {o.key for o in OPTIONS} - set(FULL) == {"can", "bitrate", "speed", "can_log"}  # the other forms
    s = load_settings(_parse(["--config", str(_file(tmp_path, FULL))]))
    assert s.link == "socket://localhost:5000" and s.disc_rates_rad_s == (100.0, -90.0, 95.5)
    assert s.duration_s == 12.5 and str(s.output) == "run.h5" and s.methods == ("quarter-turn", "kalman")
    assert s.estimator_params == {"window_turns": "4"} and s.overwrite and s.reversal_period_s == 3.0
    assert s.tolerance == 0.05 and s.spin_up_timeout_s == 9.0 and s.reconnect_s == 20.0 and s.progress
    assert str(s.calibration) == "cal.toml" and s.framing == "rs-fec" and s.max_loss == 0.01
    assert s.session == {**FULL, "param": {"window_turns": "4"}}
    can = load_settings(_parse(["--config", str(_file(tmp_path, {
        "can": "slcan:/dev/ttyACM0", "bitrate": 500000, "speed": -50, "duration": 1, "output": "x.h5",
        "can_log": "frames.blf"}))]))
    assert can.link == "can:slcan:/dev/ttyACM0" and can.bitrate == 500000 and can.is_can
    assert can.disc_rates_rad_s == (-50.0,) * 3 and str(can.can_log) == "frames.blf"


def test_command_line_overrides_the_file(tmp_path):
    path = _file(tmp_path, FULL)
    s = load_settings(_parse(["--config", str(path), "--can", "virtual:x", "--speed", "20", "--duration", "3",
                              "--no-overwrite", "--param", "window_turns=8", "--param", "rate_hz=5"]))
    assert s.link == "can:virtual:x"  # the file's --port is replaced, not an error
    assert s.disc_rates_rad_s == (20.0, 20.0, 20.0) and s.duration_s == 3.0 and not s.overwrite
    assert s.estimator_params == {"window_turns": "8", "rate_hz": "5"}
    assert "port" not in s.session and "speeds" not in s.session
    assert s.session["can"] == "virtual:x" and s.session["speed"] == 20.0 and s.session["reversal_period"] == 3.0


@pytest.mark.parametrize("table, words", [
    ({**FULL, "durration": 3}, ["key 'durration': unknown key", "did you mean 'duration'"]),
    ({**FULL, "duration": -1}, ["key 'duration': must be > 0, got -1"]),
    ({**FULL, "speeds": [1, 2]}, ["key 'speeds'", "three"]),
    ({**FULL, "speed": 3}, ["'speed' and 'speeds'"]),
    ({**FULL, "overwrite": "yes"}, ["key 'overwrite'", "true or false"]),
    ({**FULL, "tolerance": 1.5}, ["key 'tolerance': must be in (0, 1), got 1.5"]),
    ({**FULL, "max_loss": 1.5}, ["key 'max_loss': must be in [0, 1], got 1.5"]),
    ({**FULL, "can": "nocolon"}, ["key 'can'", "INTERFACE:CHANNEL"]),
    ({k: v for k, v in FULL.items() if k != "duration"}, ["missing --duration", "'duration' in"]),
    ({**FULL, "bitrate": 500000}, ["key 'bitrate'", "CAN link"]),
    ({**FULL, "speeds": [0, 0, 0]}, ["key 'speeds'", "at least one disc"]),
])
def test_bad_session_files_name_the_file_and_key(tmp_path, table, words):
    path = _file(tmp_path, table)
    with pytest.raises(SessionError) as err:
        load_settings(_parse(["--config", str(path)]))
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg
    for w in words:
        assert w in msg


def test_unreadable_session_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = = 3")
    for path, words in ((bad, ["invalid TOML"]), (tmp_path / "none.toml", ["cannot read"])):
        with pytest.raises(SessionError, match="|".join(words)) as err:
            load_settings(_parse(["--config", str(path)]))
        assert str(path) in str(err.value)


def test_missing_settings_name_the_option():
    with pytest.raises(SessionError, match="missing --port or --can"):
        load_settings(_parse(["--speed", "1", "--duration", "1", "-o", "x.h5"]))
    with pytest.raises(SessionError, match="missing --speed or --speeds"):
        load_settings(_parse(["--port", "p", "--duration", "1", "-o", "x.h5"]))


def test_bad_command_line_values_are_argparse_errors(capsys):
    for argv in (["--duration", "0"], ["--speeds", "1,2"], ["--tolerance", "2"], ["--bitrate", "1.5"],
                 ["--port", "x", "--can", "a:b"]):
        with pytest.raises(SystemExit) as ex:
            _parse(argv)
        assert ex.value.code == 2
    capsys.readouterr()


# --- stream bookkeeping ---------------------------------------------------------------------
ODR = 100.0


def rows(seq0: int, n: int, rate=100.0, t0: float | None = None) -> SampleBatch:
    seq = np.arange(seq0, seq0 + n)
    t = (seq if t0 is None else t0 * ODR + np.arange(n)) / ODR
    z = np.zeros((n, 3))
    r = np.broadcast_to(np.asarray(rate, dtype=float), (n, 3)).copy() if np.ndim(rate) < 2 else np.asarray(rate)
    return SampleBatch(t, z, z.copy(), r, seq)


def test_at_speed_index_uses_signed_targets_and_the_1_rad_s_floor():
    rates = np.array([[90.0, -90, 10], [98.1, -98.1, 10.5], [98.1, 98.1, 10.5], [99, -99, 11.1]])
    assert at_speed_index(rates, (100, -100, 10), 0.02) == 1  # 2 % of 100, and 1 rad/s for the slow disc
    assert at_speed_index(rates, (100, 100, 10), 0.02) == 2  # a disc turning the wrong way is not at speed
    assert at_speed_index(rates, (100, -100, 10), 0.001) is None


def driver_event(kind: EventKind, last_seq: int, first_seq: int, first_t_s: float) -> RigEvent:
    """A gap or reboot as the driver reports it (rows of `rows`: at ODR, t = seq / ODR before it)."""
    return RigEvent(0.0, kind, "", SeqJump(last_seq, last_seq / ODR, first_seq, first_t_s))


def test_gaps_reboots_and_recorded_time():
    """The driver's gaps and reboots in the book's counts, segments and recorded time; across a
    reconnection (which no driver sees) the book finds the gap itself."""
    book = StreamBook(0.02)
    ramp = np.linspace(0, 100, 50)[:, None].repeat(3, axis=1)
    f = book.observe(rows(0, 50, ramp), (100, 100, 100))
    assert [x.kind for x in f] == ["at_speed"] and f[0].t_s == 49 / ODR  # the ramp ends on target
    assert book.recorded_s == 0.0 and book.spin_up_s == pytest.approx(0.49)
    assert book.observe(rows(50, 100), (100,) * 3) == []
    assert book.recorded_s == pytest.approx(1.0)
    f = book.observe(rows(157, 43), (100,) * 3, [driver_event(EventKind.GAP, 149, 157, 1.57)])  # seq 150..156 lost
    assert [(x.kind, x.detail["from_seq"], x.detail["missing"]) for x in f] == [("gap", 150, 7)]
    assert f[0].t_s == 1.57 and f[0].detail["after_t_s"] == 1.49 and book.gaps == 1 and book.lost_rows == 7
    assert book.recorded_s == pytest.approx(1.5)  # the lost rows' time still passed
    f = book.observe(rows(0, 30), (100,) * 3, [driver_event(EventKind.REBOOT, 199, 0, 0.0)])  # sequence, clock restart
    assert [x.kind for x in f] == ["reboot", "at_speed"] and book.segment == 1
    assert f[0].detail == {"segment": 1, "last_seq": 199, "first_seq": 0}
    assert book.recorded_s == pytest.approx(1.5 + 0.29)
    book.new_stream()  # a reconnection: the rows go on, spin-up again
    assert book.segment == 2 and not book.at_speed and book.recorded_s == pytest.approx(1.79)
    f = book.observe(rows(400, 20, t0=4.0), (100,) * 3)  # seq 30..399 lost while the link was down
    assert [x.kind for x in f] == ["gap", "at_speed"] and book.recorded_s == pytest.approx(1.79 + 0.19)
    assert f[0].detail == {"from_seq": 30, "missing": 370, "after_t_s": 0.29, "segment": 2, "across_reconnect": True}
    assert book.gaps == 2 and book.lost_rows == 7 + 370 and book.reconnect_lost_rows == 370
    assert book.rows == 50 + 100 + 43 + 30 + 20
