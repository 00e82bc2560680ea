"""Protocol conformance of the serial driver: scripted exchanges with a rig peer behind a pty."""
import math

import numpy as np
import pytest

from drivers import open_rig
from drivers.serial_rig import SerialRig
from drivers.testing import PtyPeer, ack, info_reply, nak
from rigcore.errors import LinkError, RigRefused
from rigcore.events import SeqJump
from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    ErrorCode,
    Fault,
    Hello,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
    encode,
)

RIG = RigInfo(serial_number="T-1", firmware_version="9.9", radius_m=(0.01, 0.02, 0.03), accel_lsb_m_s2=2**-20,
              accel_full_scale_m_s2=80.0, encoder_cpr=4096, odr_hz=4000.0, max_rate_rad_s=150.0)
CLOSE = [(SetSpeed((0.0, 0.0, 0.0)), [ack()]), (StopStream(), [ack()])]
"""What close() must send, in this order."""
DT_US = 250


def rows(first_seq, n, t0_us, accel_m_s2=(0.5, -9.75, 3.0), angle_rad=(0.0, math.pi / 2, math.pi)):
    """n rows whose true values are exactly representable: accel in whole LSBs, angles in whole counts."""
    counts = np.round(np.array(accel_m_s2) / RIG.accel_lsb_m_s2)
    enc = np.round(np.array(angle_rad) * RIG.encoder_cpr / (2 * math.pi))
    t = (t0_us + DT_US * np.arange(n)) % 2**32
    return Samples.build(first_seq, t, np.tile(counts, (n, 1)), np.tile(enc, (n, 1)),
                         np.tile([100.0, -50.0, 25.0], (n, 1)))


def serial_rig(peer, **kw):
    kw.setdefault("heartbeat_period_s", None)
    kw.setdefault("reply_timeout_s", 2.0)
    return SerialRig(peer.path, **kw)


def collect(rig, n_rows):
    got = []
    for b in rig.batches(idle_timeout_s=5.0):
        got.append(b)
        if sum(len(x) for x in got) >= n_rows:
            break
    return got


def test_session_identify_spin_stream_stop_close():
    t0 = 2**32 - 3 * DT_US  # the device clock wraps inside the first batch
    script = [
        (Hello(), [info_reply(RIG)]),
        (SetSpeed((100.0, -50.0, 25.0)), [ack()]),
        (StartStream(), [ack(), rows(7, 10, t0), rows(17, 10, t0 + 10 * DT_US)]),
        (StopStream(), [ack()]),
        *CLOSE,
    ]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            assert rig.identify() == RIG
            rig.set_disc_rates((100.0, -50.0, 25.0))
            rig.start_stream()
            got = collect(rig, 20)
            rig.stop_stream()
            assert list(rig.batches()) == []
        peer.check()
    seq = np.concatenate([b.seq for b in got])
    t_s = np.concatenate([b.t_s for b in got])
    np.testing.assert_array_equal(seq, np.arange(7, 27))
    np.testing.assert_allclose(t_s, (t0 + DT_US * np.arange(20)) * 1e-6, rtol=0, atol=1e-9)
    for b in got:
        np.testing.assert_allclose(b.accel_m_s2, np.tile([0.5, -9.75, 3.0], (len(b), 1)), atol=RIG.accel_lsb_m_s2 / 2)
        np.testing.assert_allclose(b.angle_rad, np.tile([0.0, math.pi / 2, math.pi], (len(b), 1)), atol=1e-12)
        np.testing.assert_array_equal(b.disc_rate_rad_s, np.tile([100.0, -50.0, 25.0], (len(b), 1)))
        assert not math.isnan(b.host_time_s)
    s = rig.stats
    assert (s.rows, s.gaps, s.duplicate_rows, s.reboots, s.link["crc_errors"]) == (20, 0, 0, 0, 0)
    assert [f.seq for f in peer.peer.received] == list(range(6)), "commands carry consecutive seqs"


def test_nak_raises_rig_refused_with_the_meaning():
    script = [(Hello(), [info_reply(RIG)]),
              (SetSpeed((10.0, 0.0, 0.0)), [nak(ErrorCode.WRONG_STATE, "fault latched")]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.identify()
            with pytest.raises(RigRefused, match="not allowed in the rig's current state: fault latched"):
                rig.set_disc_rates((10.0, 0.0, 0.0))
        peer.check()


def test_speed_beyond_limit_refused_before_anything_is_sent():
    script = [(Hello(), [info_reply(RIG)]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.identify()
            for bad in ((150.01, 0.0, 0.0), (0.0, -151.0, 0.0), (0.0, 0.0, math.nan)):
                with pytest.raises(RigRefused, match="limit of 150.0 rad/s"):
                    rig.set_disc_rates(bad)
            with pytest.raises(RigRefused, match="3 rates"):
                rig.set_disc_rates((1.0, 2.0))
        peer.check()  # nothing but HELLO and close's commands reached the rig


def test_no_reply_retries_with_the_same_seq_then_link_error():
    script = [(Hello(), []), (Hello(), []), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer, reply_timeout_s=0.2, retries=1) as rig:
            with pytest.raises(LinkError, match="no reply to HELLO within 0.2 s"):
                rig.identify()
            assert rig.stats.retries == 1 and [e.kind for e in rig.events] == ["retry"]
        peer.check()
    hello_seqs = [f.seq for f in peer.peer.received[:2]]
    assert hello_seqs[0] == hello_seqs[1]


def test_by_default_three_lost_replies_are_retried():
    """A noisy link can lose the long INFO reply several times in a row (docs/protocol.md)."""
    script = [(Hello(), []), (Hello(), []), (Hello(), []), (Hello(), [info_reply(RIG)]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer, reply_timeout_s=0.2) as rig:
            assert rig.identify() == RIG
            assert rig.stats.retries == 3
        peer.check()


def test_a_reply_to_another_seq_is_ignored():
    stray = lambda f: Ack((f.seq + 7) & 0xFFFF, 0x01)  # noqa: E731
    script = [(Hello(), [stray, info_reply(RIG)]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            assert rig.identify() == RIG
            assert rig.stats.stray_replies == 1
        peer.check()


def test_heartbeat_thread_keeps_the_watchdog_fed_and_status_is_kept():
    status = Status(State.AT_SPEED, 0, (1.0, 2.0, 3.0), "")
    script = [(Hello(), [info_reply(RIG)]), *CLOSE]
    with PtyPeer(script, answer_heartbeats=lambda f: status) as peer:
        with serial_rig(peer, heartbeat_period_s=0.02) as rig:
            rig.identify()
            assert peer.peer.wait_for(lambda p: p.heartbeats >= 3)
        peer.check()
    assert rig.last_status == status and rig.stats.heartbeats_sent >= 3
    assert rig.stats.status_received >= 1


def test_fault_status_while_streaming_ends_the_stream_and_is_an_event():
    fault = Status(State.FAULT, Fault.WATCHDOG, (0.0, 0.0, 0.0), "watchdog: no host frame for 500 ms")
    script = [(Hello(), [info_reply(RIG)]), (StartStream(), [ack(), rows(0, 5, 0), fault]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.start_stream()  # identifies first
            got = list(rig.batches(idle_timeout_s=5.0))
            assert sum(len(b) for b in got) == 5
        peer.check()
    assert [(e.kind, e.detail, e.faults) for e in rig.events] == [
        ("watchdog", "WATCHDOG: watchdog: no host frame for 500 ms", {"WATCHDOG"})]


def test_a_fault_reported_before_the_first_info_is_latched_not_new():
    """A rig that tripped its watchdog under the previous link says so before HELLO clears it
    (a fast reconnection); the same flag raised after the INFO is a fault of this link."""
    latched = Status(State.FAULT, Fault.WATCHDOG, (0.0, 0.0, 0.0), "host link closed")
    fault = Status(State.FAULT, Fault.WATCHDOG, (0.0, 0.0, 0.0), "watchdog: no host frame for 500 ms")
    script = [(Hello(), [latched, info_reply(RIG)]), (StartStream(), [ack(), rows(0, 5, 0), fault]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.start_stream()
            assert sum(len(b) for b in rig.batches(idle_timeout_s=5.0)) == 5
        peer.check()
    assert [(e.kind, e.detail) for e in rig.events] == [("latched_fault", "WATCHDOG: host link closed"),
                                                         ("watchdog", "WATCHDOG: watchdog: no host frame for 500 ms")]


def test_gap_duplicate_and_reboot_are_counted():
    script = [
        (Hello(), [info_reply(RIG)]),
        (StartStream(), [ack(),
                         rows(0, 10, 0),
                         rows(20, 10, 20 * DT_US),   # rows 10..19 lost
                         rows(20, 10, 20 * DT_US),   # the same rows again
                         rows(25, 10, 25 * DT_US),   # half repeated
                         rows(0, 5, 40)]),           # counters restarted: a reboot
        *CLOSE,
    ]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.start_stream()
            got = collect(rig, 10 + 10 + 5 + 5)
        peer.check()
    seq = np.concatenate([b.seq for b in got])
    np.testing.assert_array_equal(seq, [*range(10), *range(20, 35), *range(5)])
    t_s = np.concatenate([b.t_s for b in got])
    np.testing.assert_allclose(t_s[-5:], (40 + DT_US * np.arange(5)) * 1e-6)
    s = rig.stats
    assert (s.gaps, s.lost_rows, s.duplicate_rows, s.reboots) == (1, 10, 15, 1)
    kinds = [e.kind for e in rig.events]
    assert kinds.count("gap") == 1 and kinds.count("duplicate") == 2 and kinds.count("reboot") == 1
    jumps = {e.kind: e.jump for e in rig.events if e.jump is not None}
    assert jumps == {"gap": SeqJump(9, 9 * DT_US / 1e6, 20, 20 * DT_US / 1e6),
                     "reboot": SeqJump(34, 34 * DT_US / 1e6, 0, 40 / 1e6)}


def test_damaged_frames_while_streaming_are_dropped_and_reported():
    good = rows(10, 10, 10 * DT_US)
    damaged = bytearray(encode(rows(500, 10, 0), 3))
    damaged[-10] ^= 0x10 if damaged[-10] not in (0x00, 0x10) else 0x20
    script = [(Hello(), [info_reply(RIG)]), (StartStream(), [ack(), rows(0, 10, 0)]), *CLOSE]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.start_stream()
            first = next(rig.batches(idle_timeout_s=5.0))
            peer.write_raw(bytes(damaged))
            peer.send(good)
            second = next(rig.batches(idle_timeout_s=5.0))
        peer.check()
    np.testing.assert_array_equal(np.concatenate([first.seq, second.seq]), np.arange(20))
    assert rig.stats.link["crc_errors"] == 1 and rig.stats.gaps == 0
    assert any(e.kind == "decoder_error" and "crc_errors +1" in e.detail for e in rig.events)


def test_link_lost_while_streaming_raises_link_error_and_close_returns():
    script = [(Hello(), [info_reply(RIG)]), (StartStream(), [ack(), rows(0, 5, 0)])]
    with PtyPeer(script) as peer:
        rig = serial_rig(peer)
        rig.start_stream()
        it = rig.batches(idle_timeout_s=5.0)
        assert len(next(it)) == 5
        peer.hang_up()
        with pytest.raises(LinkError, match="link lost"):
            next(it)
        rig.close()
        rig.close()  # idempotent
        peer.check()
    assert rig.events == [], "the lost link is reported once: as the LinkError"


def test_nonexistent_port_is_a_one_line_link_error(tmp_path):
    with pytest.raises(LinkError) as err:
        open_rig(str(tmp_path / "no-such-tty"))
    assert "\n" not in str(err.value) and "no-such-tty" in str(err.value)


def test_busy_port_is_a_link_error():
    with PtyPeer([(Hello(), [info_reply(RIG)]), *CLOSE]) as peer:
        with serial_rig(peer) as rig:
            with pytest.raises(LinkError, match="cannot open"):
                open_rig(peer.path)
            rig.identify()
        peer.check()


def test_refused_socket_is_a_link_error():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: connections are refused
        with pytest.raises(LinkError, match="cannot open"):
            open_rig(f"socket://127.0.0.1:{port}")


def test_close_still_stops_the_stream_when_the_rig_refuses_the_stop_speeds():
    script = [(Hello(), [info_reply(RIG)]),
              (SetSpeed((0.0, 0.0, 0.0)), [nak(ErrorCode.WRONG_STATE, "in FAULT")]),
              (StopStream(), [ack()])]
    with PtyPeer(script) as peer:
        with serial_rig(peer) as rig:
            rig.identify()
        peer.check()
    assert [e.kind for e in rig.events] == ["close_failed"] and "in FAULT" in rig.events[0].detail


def test_a_rig_speaking_another_protocol_version_is_refused():
    import dataclasses

    other = dataclasses.replace(RIG, protocol_version=2)
    with PtyPeer([(Hello(), [info_reply(other)]), *CLOSE]) as peer:
        with serial_rig(peer) as rig:
            with pytest.raises(RigRefused, match="protocol version 2, this host 1"):
                rig.identify()
        peer.check()
