"""The emulated firmware's state machine on its own, with a hand-driven clock: watchdog timing,
speed limits, FAULT handling, state precedence, quantisation and numbering of sample rows."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mock_hw.firmware import WATCHDOG_S, Firmware
from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    ErrorCode,
    Fault,
    Frame,
    Heartbeat,
    Hello,
    Info,
    MsgType,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
)

INFO = RigInfo(max_rate_rad_s=150.0, accel_lsb_m_s2=1e-4, accel_full_scale_m_s2=50.0, encoder_cpr=4096,
               odr_hz=1000.0)


class Commands(list):
    """Records the rates the firmware commands to the model."""

    def __call__(self, rates):
        self.append(tuple(float(r) for r in rates))


def make(initial=(0.0, 0.0, 0.0)) -> tuple[Firmware, Commands]:
    cmds = Commands()
    return Firmware(INFO, cmds, initial, initial), cmds


def send(fw: Firmware, msg, t_s: float, seq: int = 7) -> list:
    return fw.handle(Frame(seq, msg), t_s)


def batch(t_s, accel, angle, rate) -> SampleBatch:
    n = len(t_s)
    return SampleBatch(np.asarray(t_s, float), np.asarray(accel, float).reshape(n, 3),
                       np.asarray(angle, float).reshape(n, 3), np.asarray(rate, float).reshape(n, 3),
                       np.arange(n, dtype=np.int64))


def test_hello_gets_info_echoing_seq_and_wrong_version_is_refused():
    fw, _ = make()
    (reply,) = send(fw, Hello(), 0.0, seq=41)
    assert reply == Info(41, INFO)
    (nak,) = send(fw, Hello(protocol_version=9), 0.0, seq=42)
    assert isinstance(nak, Nak) and (nak.ack_seq, nak.ack_type, nak.code) == (42, MsgType.HELLO,
                                                                              ErrorCode.UNSUPPORTED_VERSION)


@pytest.mark.parametrize("rates", [(150.1, 0.0, 0.0), (0.0, -151.0, 0.0), (0.0, 0.0, math.nan),
                                   (0.0, math.inf, 0.0)])
def test_speed_beyond_the_limit_is_naked_and_not_commanded(rates):
    fw, cmds = make()
    (nak,) = send(fw, SetSpeed(rates), 0.0, seq=3)
    assert (nak.ack_seq, nak.ack_type, nak.code) == (3, MsgType.SET_SPEED, ErrorCode.SPEED_OUT_OF_RANGE)
    assert cmds == [] and fw.discs_stopped


def test_speed_at_the_limit_is_accepted_and_commanded():
    fw, cmds = make()
    assert send(fw, SetSpeed((150.0, -150.0, 20.0)), 0.0, seq=4) == [Ack(4, MsgType.SET_SPEED)]
    assert cmds == [(150.0, -150.0, 20.0)]


def test_watchdog_trips_exactly_500_ms_after_the_last_host_frame():
    fw, cmds = make()
    send(fw, Hello(), 0.0)
    send(fw, SetSpeed((100.0, 100.0, 100.0)), 1.0)
    send(fw, StartStream(), 1.2)
    for t in np.arange(1.6, 3.0, 0.4):  # heartbeats 400 ms apart keep it fed
        send(fw, Heartbeat(), t)
        assert not fw.check_watchdog(t + WATCHDOG_S * 0.999)
    last = 2.8
    assert fw.watchdog_deadline() == pytest.approx(last + WATCHDOG_S)
    assert not fw.check_watchdog(last + WATCHDOG_S - 1e-6)
    assert fw.check_watchdog(last + WATCHDOG_S)
    assert cmds[-1] == (0.0, 0.0, 0.0) and fw.discs_stopped and not fw.streaming
    st = fw.status()
    assert st.state == State.FAULT and st.fault_flags & Fault.WATCHDOG and "watchdog" in st.reason
    assert fw.watchdog_deadline() is None  # disarmed: it trips once


def test_an_emulator_given_a_longer_watchdog_trips_only_after_it():
    cmds = Commands()
    fw = Firmware(INFO, cmds, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), watchdog_s=5.0)
    send(fw, Hello(), 0.0)
    send(fw, SetSpeed((100.0, 100.0, 100.0)), 1.0)
    assert not fw.check_watchdog(1.0 + 10 * WATCHDOG_S - 1e-6)
    assert fw.check_watchdog(6.0) and fw.status().reason == "watchdog: no host frame for 5000 ms"


def test_watchdog_is_disarmed_while_discs_are_stopped_and_not_streaming():
    fw, _ = make()
    send(fw, Hello(), 0.0)
    send(fw, SetSpeed((50.0, 0.0, 0.0)), 0.1)
    send(fw, SetSpeed((0.0, 0.0, 0.0)), 0.2)
    assert fw.watchdog_deadline() is None and not fw.check_watchdog(100.0)


def test_fault_refuses_motion_until_hello_which_clears_it():
    fw, cmds = make()
    send(fw, SetSpeed((10.0, 0.0, 0.0)), 0.0)
    assert fw.check_watchdog(WATCHDOG_S)
    (nak,) = send(fw, SetSpeed((10.0, 0.0, 0.0)), 1.0, seq=5)
    assert nak.code == ErrorCode.WRONG_STATE
    (nak,) = send(fw, StartStream(), 1.0, seq=6)
    assert nak.code == ErrorCode.WRONG_STATE and not fw.streaming
    assert send(fw, SetSpeed((0.0, 0.0, 0.0)), 1.0, seq=7) == [Ack(7, MsgType.SET_SPEED)]
    assert send(fw, StopStream(), 1.0, seq=8) == [Ack(8, MsgType.STOP_STREAM)]
    assert isinstance(send(fw, Hello(), 1.1)[0], Info)
    assert fw.fault_flags == 0 and fw.state != State.FAULT
    assert send(fw, SetSpeed((10.0, 0.0, 0.0)), 1.2, seq=9) == [Ack(9, MsgType.SET_SPEED)]
    assert cmds[-1] == (10.0, 0.0, 0.0)


def test_state_precedence_and_unprompted_status_on_change_only():
    fw, _ = make()
    assert fw.state == State.IDLE
    first = fw.status_if_changed()
    assert [s.state for s in first] == [State.IDLE] and fw.status_if_changed() == []
    send(fw, SetSpeed((100.0, 0.0, 0.0)), 0.0)
    assert fw.state == State.SPINNING_UP  # measured still 0
    fw.samples_for(batch([0.0], [0, 0, 9.8], [0, 0, 0], [99.5, 0, 0]), 10)
    assert fw.state == State.AT_SPEED  # within 2 %
    send(fw, StartStream(), 0.1)
    assert fw.state == State.STREAMING
    assert [s.state for s in fw.status_if_changed()] == [State.STREAMING]
    fw.check_watchdog(10.0)
    assert fw.state == State.FAULT


def test_heartbeat_gets_status_and_host_messages_of_the_rig_are_refused():
    fw, _ = make()
    (st,) = send(fw, Heartbeat(), 0.0)
    assert isinstance(st, Status) and st.state == State.IDLE
    (nak,) = send(fw, Status(State.IDLE, 0, (0.0, 0.0, 0.0)), 0.0, seq=11)
    assert (nak.ack_seq, nak.ack_type, nak.code) == (11, MsgType.STATUS, ErrorCode.UNKNOWN_TYPE)


def test_rows_are_quantised_as_the_protocol_says_and_numbered_from_boot():
    fw, _ = make()
    t = np.array([0.0, 0.0010004, 0.0019996, 0.003])
    accel = np.array([[0.00005, -0.00015, 49.99994], [1.23456, -60.0, 0.0], [0.0, 0.0, 0.0], [1, 2, 3]])
    angle = np.array([[0.0, 2 * np.pi - 1e-9, 1.0], [3.0, 0.5, 6.0], [0, 0, 0], [1, 1, 1]])
    rate = np.full((4, 3), 42.0)
    assert fw.samples_for(batch(t, accel, angle, rate), 3) == []  # not streaming: accounted, not sent
    send(fw, StartStream(), 0.0)
    msgs = fw.samples_for(batch(t, accel, angle, rate), 3)
    assert [len(m) for m in msgs] == [3, 1] and [m.first_seq for m in msgs] == [4, 7]
    rows = np.concatenate([m.rows for m in msgs])
    lsb, cpr, full = INFO.accel_lsb_m_s2, INFO.encoder_cpr, round(INFO.accel_full_scale_m_s2 / INFO.accel_lsb_m_s2)
    np.testing.assert_array_equal(rows["accel_counts"], np.clip(np.rint(accel / lsb), -full, full))
    assert rows["accel_counts"][1, 1] == -full  # -60 m/s^2 saturates at the reported 50
    np.testing.assert_array_equal(rows["encoder_counts"], np.mod(np.rint(angle / (2 * np.pi) * cpr), cpr))
    np.testing.assert_array_equal(rows["t_us"], [0, 1000, 2000, 3000])
    assert fw.fault_flags & Fault.ACCEL_SATURATED

    fw.reboot(0.0025, resume_stream=True)
    (m,) = fw.samples_for(batch(t + 0.004, accel, angle, rate), 10)
    assert m.first_seq == 0 and list(m.t_us) == [1500, 2500, 3500, 4500]  # clock restarts at the reboot
    fw.reboot(0.01, resume_stream=False)
    assert not fw.streaming and fw.discs_stopped and fw.status().reason == "rebooted"


def test_status_reports_the_last_measured_rates():
    fw, _ = make()
    fw.samples_for(batch([0.0, 0.001], [[0, 0, 0]] * 2, [[0, 0, 0]] * 2, [[1, 2, 3], [4, -5, 6]]), 10)
    assert fw.status().disc_rate_rad_s == (4.0, -5.0, 6.0)
    assert isinstance(fw.samples_for(batch([], np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3))), 1), list)
    assert not any(isinstance(m, Samples) for m in fw.samples_for(batch([0.002], [0, 0, 0], [0, 0, 0], [0, 0, 0]), 1))
