"""The CAN driver against a scripted rig on a python-can `virtual` bus in the same process, with
classic row frames and CAN FD ones."""
import dataclasses
import math
import uuid

import numpy as np
import pytest

from drivers import open_rig, parse_can_spec
from drivers.can_rig import CanRig
from drivers.testing import CanPeer, ack, info_reply, nak
from rigcore.errors import LinkError, RigRefused
from rigcore.riginfo import RigInfo
from wire import ErrorCode, Hello, Samples, SetSpeed, StartStream, State, Status, StopStream, encode_can

RIG = RigInfo(serial_number="CAN-1", accel_lsb_m_s2=2**-16, encoder_cpr=4096, odr_hz=1000.0, max_rate_rad_s=120.0)
CLOSE = [(SetSpeed((0.0, 0.0, 0.0)), [ack()]), (StopStream(), [ack()])]


def channel():
    return f"rig-test-{uuid.uuid4().hex}"


def rows(first_seq, n, t0_us):
    acc = np.array([[1.0, -9.5, 0.25]]) / RIG.accel_lsb_m_s2
    enc = np.array([[0, 1024, 2048]])
    return Samples.build(first_seq, t0_us + 1000 * np.arange(n), np.repeat(acc, n, 0), np.repeat(enc, n, 0),
                         np.full((n, 3), 100.0))


def can_rig(ch, **kw):
    kw.setdefault("heartbeat_period_s", None)
    kw.setdefault("reply_timeout_s", 2.0)
    return CanRig("virtual", ch, **kw)


def test_session_over_virtual_can():
    ch = channel()
    script = [
        (Hello(), [info_reply(RIG)]),
        (SetSpeed((100.0, -100.0, 50.0)), [ack()]),
        (StartStream(), [ack(), rows(65530, 12, 2**32 - 5000)]),  # both 16-bit seq and clock wrap
        (StopStream(), [ack()]),
        *CLOSE,
    ]
    with CanPeer(script, ch) as peer:
        with can_rig(ch) as rig:
            assert rig.identify() == RIG
            rig.set_disc_rates((100.0, -100.0, 50.0))
            rig.start_stream()
            got = []
            for b in rig.batches(idle_timeout_s=5.0):
                got.append(b)
                if sum(map(len, got)) >= 12:
                    break
            rig.stop_stream()
        peer.check()
    seq = np.concatenate([b.seq for b in got])
    np.testing.assert_array_equal(seq, 65530 + np.arange(12))
    t = np.concatenate([b.t_s for b in got])
    np.testing.assert_allclose(t, (2**32 - 5000 + 1000 * np.arange(12)) / 1e6, rtol=0, atol=1e-9)
    accel = np.concatenate([b.accel_m_s2 for b in got])
    np.testing.assert_array_equal(accel, np.tile([1.0, -9.5, 0.25], (12, 1)))
    np.testing.assert_allclose(np.concatenate([b.angle_rad for b in got]), np.tile([0, math.pi / 2, math.pi], (12, 1)))
    rates = np.concatenate([b.disc_rate_rad_s for b in got])
    assert np.all(rates[2:] == 100.0)  # every disc's rate is known after three rows
    assert rig.stats.gaps == 0 and rig.stats.link["incomplete_rows"] == 0


def test_lost_frame_is_a_gap_of_one_row():
    ch = channel()
    script = [(Hello(), [info_reply(RIG)]), (StartStream(), [ack()]), *CLOSE]
    frames = encode_can(rows(0, 10, 0), 0)
    del frames[4 * 3 + 2]  # row 3 loses its DISC_Y frame
    with CanPeer(script, ch) as peer:
        with can_rig(ch) as rig:
            rig.start_stream()
            for cid, data in frames:
                peer.write_frame(cid, data)
            got = []
            for b in rig.batches(idle_timeout_s=5.0):
                got.append(b)
                if sum(map(len, got)) >= 9:
                    break
        peer.check()
    np.testing.assert_array_equal(np.concatenate([b.seq for b in got]), [0, 1, 2, 4, 5, 6, 7, 8, 9])
    s = rig.stats
    assert (s.gaps, s.lost_rows, s.link["incomplete_rows"]) == (1, 1, 1)
    assert {e.kind for e in rig.events} >= {"gap", "decoder_error"}


RIG_FD = dataclasses.replace(RIG, extra={"can_rows": "fd", "can_data_bitrate": 5_000_000})


def test_fd_rows_over_virtual_can_fd():
    """Rows in ROWS_FD frames: every row whole, with all three disc rates from the first one."""
    ch = channel()
    script = [(Hello(), [info_reply(RIG_FD)]), (StartStream(), [ack()]), *CLOSE]
    sent = rows(65531, 11, 2**32 - 5000)
    with CanPeer(script, ch) as peer:
        with can_rig(ch, fd=True) as rig:
            assert rig.identify() == RIG_FD and rig.fd
            rig.start_stream()
            for cid, data in encode_can(sent, 0, fd=True):
                peer.write_frame(cid, data)
            got = []
            for b in rig.batches(idle_timeout_s=5.0):
                got.append(b)
                if sum(map(len, got)) >= 11:
                    break
        peer.check()
    np.testing.assert_array_equal(np.concatenate([b.seq for b in got]), 65531 + np.arange(11))
    np.testing.assert_allclose(np.concatenate([b.t_s for b in got]), (2**32 - 5000 + 1000 * np.arange(11)) / 1e6,
                               rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.concatenate([b.accel_m_s2 for b in got]), np.tile([1.0, -9.5, 0.25], (11, 1)))
    np.testing.assert_allclose(np.concatenate([b.disc_rate_rad_s for b in got]), 100.0, atol=1e-4)
    assert rig.stats.gaps == 0 and rig.stats.link["frames_ok"] >= 6


def test_fd_rig_on_a_classic_bus_is_refused_saying_how_to_open_it():
    ch = channel()
    with CanPeer([(Hello(), [info_reply(RIG_FD)]), *CLOSE], ch) as peer:
        with can_rig(ch) as rig:
            assert not rig.fd
            with pytest.raises(LinkError, match=r"rows as CAN FD frames \(data phase 5 Mbit/s\).*fd=true"):
                rig.identify()
        peer.check()


def test_nak_and_status_over_can():
    ch = channel()
    status = Status(State.FAULT, 0x1, (0.5, 0.0, -0.5), "")
    script = [(Hello(), [info_reply(RIG), status]), (StartStream(), [nak(ErrorCode.WRONG_STATE)]), *CLOSE]
    with CanPeer(script, ch) as peer:
        with can_rig(ch) as rig:
            rig.identify()
            with pytest.raises(RigRefused, match="rig refused START_STREAM: command not allowed"):
                rig.start_stream()
        peer.check()
    assert rig.last_status.fault_flags == 1 and rig.last_status.disc_rate_rad_s == (0.5, 0.0, -0.5)
    assert [(e.kind, e.detail) for e in rig.events] == [("watchdog", "WATCHDOG")]


def test_speed_beyond_limit_refused_before_sending():
    ch = channel()
    with CanPeer([(Hello(), [info_reply(RIG)]), *CLOSE], ch) as peer:
        with can_rig(ch) as rig:
            rig.identify()
            with pytest.raises(RigRefused, match="limit of 120.0 rad/s"):
                rig.set_disc_rates((0.0, 121.0, 0.0))
        peer.check()


def test_open_rig_can_spec_and_bus_options():
    assert parse_can_spec("can:slcan:/dev/pts/4?sleep_after_open=0&tty_baudrate=115200") == (
        "slcan", "/dev/pts/4", {"sleep_after_open": 0, "tty_baudrate": 115200})
    assert parse_can_spec("can:socketcand:host:29536") == ("socketcand", "host:29536", {})
    with pytest.raises(LinkError, match="can:INTERFACE:CHANNEL"):
        parse_can_spec("can:virtual")
    ch = channel()
    with CanPeer([(Hello(), [info_reply(RIG)]), *CLOSE], ch) as peer:
        with open_rig(f"can:virtual:{ch}?receive_own_messages=false", heartbeat_period_s=None) as rig:
            assert rig.identify() == RIG
        peer.check()


def test_missing_can_interface_is_a_link_error():
    with pytest.raises(LinkError, match="cannot open"):
        open_rig("can:slcan:/dev/no-such-adapter?sleep_after_open=0")
