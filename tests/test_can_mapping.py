"""The CAN mapping: DBC messages through cantools, row packing and reassembly, loss detection,
for classic frames and CAN FD row frames; the bus-load arithmetic behind docs/protocol.md."""
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    CanDecoder,
    CanId,
    Heartbeat,
    Hello,
    Info,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
    encode_can,
    load_dbc,
)


def make_rows(first_seq, n, seed=0):
    rng = np.random.default_rng(seed)
    return Samples.build(
        first_seq,
        rng.integers(0, 2**32, n),
        rng.integers(-(2**31), 2**31, (n, 3)),
        rng.integers(0, 2**16, (n, 3)),
        rng.integers(-32768, 32768, (n, 3)) * 0.01,
    )


def decode_all(frames, **kw):
    dec = CanDecoder(**kw)
    out = [f for cid, data in frames for f in dec.feed(cid, data)] + dec.flush()
    return dec, [f.msg for f in out]


def held_rates(sent: Samples, complete: np.ndarray) -> np.ndarray:
    """Truth for disc_rate_rad_s: per disc, the rate sent with the latest complete row whose
    16-bit seq mod 3 names that disc (ROW_TIME carries one disc's rate per row)."""
    n = len(sent)
    seq16 = (sent.first_seq + np.arange(n)) & 0xFFFF
    held = np.full(3, np.nan)
    out = np.full((n, 3), np.nan)
    for i in range(n):
        if complete[i]:
            k = seq16[i] % 3
            held[k] = round(float(sent.disc_rate_rad_s[i, k]) / 0.01) * 0.01
            out[i] = held
    return out


def rows_of(msgs):
    samples = [m for m in msgs if isinstance(m, Samples)]
    seq = np.concatenate([m.first_seq + np.arange(len(m)) for m in samples]) if samples else np.empty(0, int)
    return samples, seq


def test_a_row_is_four_full_frames_in_the_documented_order():
    frames = encode_can(make_rows(5, 1), 0)
    assert [cid for cid, _ in frames] == [CanId.ROW_TIME, CanId.DISC_X, CanId.DISC_Y, CanId.DISC_Z]
    assert all(len(d) == 8 for _, d in frames)


@settings(max_examples=60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 80), st.integers(1, 40), st.integers(0, 2**31))
def test_rows_round_trip(first_seq, n, batch_rows, seed):
    sent = make_rows(first_seq, n, seed)
    dec, msgs = decode_all(encode_can(sent, 0), batch_rows=batch_rows)
    samples, seq = rows_of(msgs)
    assert all(len(m) <= batch_rows for m in samples)
    # CAN carries 16 bits of the sequence: the host numbers rows from the first one it sees
    assert seq[0] % 2**16 == first_seq % 2**16
    np.testing.assert_array_equal(seq - seq[0], np.arange(n))
    got = Samples.build(first_seq, *(np.concatenate([getattr(m, f) for m in samples]) for f in
                                     ("t_us", "accel_counts", "encoder_counts", "disc_rate_rad_s")))
    np.testing.assert_array_equal(got.t_us, sent.t_us)
    np.testing.assert_array_equal(got.accel_counts, sent.accel_counts)
    np.testing.assert_array_equal(got.encoder_counts, sent.encoder_counts)
    np.testing.assert_allclose(got.disc_rate_rad_s, held_rates(sent, np.ones(n, bool)), atol=1e-5)
    assert dec.incomplete_rows == 0 and dec.errors == 0


@settings(max_examples=60)
@given(st.integers(0, 2**16 - 1), st.integers(1, 60), st.floats(0.0, 0.5), st.integers(0, 2**31))
def test_lost_frames_lose_exactly_their_rows(first_seq, n, p_loss, seed):
    sent = make_rows(first_seq, n, seed)
    frames = encode_can(sent, 0)
    rnd = random.Random(seed)
    keep = [rnd.random() >= p_loss for _ in frames]
    complete = np.array(keep).reshape(n, 4).all(axis=1)
    dec, msgs = decode_all([f for f, k in zip(frames, keep) if k])
    samples, seq = rows_of(msgs)
    expected = first_seq + np.flatnonzero(complete)
    # the decoder knows the 32-bit numbering from the first 16-bit sequence it sees: where every
    # frame before the 16-bit wrap was lost, its numbering starts an epoch (65536) lower
    shift = int(expected[0] - seq[0]) if len(seq) else 0
    assert shift in (0, 1 << 16)
    np.testing.assert_array_equal(seq + shift, expected)
    for m in samples:  # every message is a run of consecutive complete rows
        idx = m.first_seq + shift - first_seq + np.arange(len(m))
        np.testing.assert_array_equal(m.accel_counts, sent.accel_counts[idx])
        np.testing.assert_allclose(m.disc_rate_rad_s, held_rates(sent, complete)[idx], atol=1e-5)
    lost_rows_with_some_frame = sum(1 for i in range(n) if not complete[i] and any(keep[4 * i : 4 * i + 4]))
    assert dec.incomplete_rows == lost_rows_with_some_frame


def test_frames_interleaved_across_neighbouring_rows_are_reassembled_in_order():
    sent = make_rows(100, 12)
    frames = encode_can(sent, 0)
    # the rig's transmit mailboxes send lower ids first: DISC frames of row i+1 overtake row i's DISC_Z
    swapped = list(frames)
    for i in range(0, 11, 2):
        a, b = 4 * i + 3, 4 * (i + 1) + 1
        swapped[a], swapped[b] = swapped[b], swapped[a]
    _, msgs = decode_all(swapped)
    samples, seq = rows_of(msgs)
    np.testing.assert_array_equal(seq, 100 + np.arange(12))
    np.testing.assert_array_equal(np.concatenate([m.accel_counts for m in samples]), sent.accel_counts)


def test_duplicate_frame_is_dropped():
    frames = encode_can(make_rows(0, 3), 0)
    dec, msgs = decode_all(frames[:6] + [frames[5]] + frames[6:] + [frames[0]])
    _, seq = rows_of(msgs)
    assert list(seq) == [0, 1, 2] and dec.duplicate_frames == 2


def test_sequence_far_behind_restarts_the_count():
    before, after = make_rows(10_000, 3, 1), make_rows(2, 3, 2)
    _, msgs = decode_all(encode_can(before, 0) + encode_can(after, 0))
    assert [(m.first_seq, len(m)) for m in msgs] == [(10_000, 3), (2, 3)]


def test_unknown_ids_and_bad_lengths_are_counted():
    dec = CanDecoder()
    assert dec.feed(0x7FF, b"\x00" * 8) == []
    assert dec.feed(CanId.ACK, b"\x01") == []
    assert dec.feed(CanId.DISC_X, b"\x00" * 7) == []
    assert dec.feed(CanId.STATUS, bytes([0x0F, 0, 0, 0, 0, 0, 0, 0])) == []  # state 15 is not a state
    assert (dec.unknown_types, dec.bad_payloads, dec.frames_ok) == (1, 3, 0)


def test_info_travels_in_segments_and_a_lost_segment_loses_it():
    info = Info(3, RigInfo(serial_number="CAN-7", extra={"bus": "can0"}, encoder_cpr=4096))
    frames = encode_can(info, 0)
    assert len(frames) > 20 and all(cid == CanId.INFO_SEG and len(d) == 8 for cid, d in frames)
    _, msgs = decode_all(frames)
    assert msgs == [info]
    dec, msgs = decode_all(frames[:5] + frames[6:])
    assert msgs == [] and dec.bad_payloads == 1


# --- the DBC ----------------------------------------------------------------------------------


def test_dbc_ids_and_lengths_match_the_mapping():
    db = load_dbc()
    assert {m.frame_id: m.name for m in db.messages} == {int(c): c.name for c in CanId}
    assert not any(m.is_extended_frame for m in db.messages)
    assert {m.name: m.length for m in db.messages if m.is_fd} == {"ROWS_FD": 64}  # the only CAN FD frame
    assert all(m.length <= 8 for m in db.messages if not m.is_fd)


@pytest.mark.parametrize(
    "msg, expected",
    [
        (Hello(1), {"seq": 77, "protocol_version": 1}),
        (SetSpeed((100.0, -50.5, 0.25)),
         {"seq": 77, "rate_x_rad_s": 100.0, "rate_y_rad_s": -50.5, "rate_z_rad_s": 0.25}),
        (StartStream(), {"seq": 77}),
        (StopStream(), {"seq": 77}),
        (Heartbeat(), {"seq": 77}),
        (Ack(12, 2), {"ack_seq": 12, "ack_type": 2}),
        (Nak(12, 2, 3, "ignored on CAN"), {"ack_seq": 12, "ack_type": 2, "code": 3}),
        (Status(State.FAULT, 0x21, (1.5, -2.0, 0.0), ""),
         {"state": 4, "fault_flags": 0x21, "rate_x_rad_s": 1.5, "rate_y_rad_s": -2.0, "rate_z_rad_s": 0.0}),
    ],
)
def test_commands_and_status_decode_with_cantools(msg, expected):
    ((cid, data),) = encode_can(msg, 77)
    got = load_dbc().decode_message(cid, data, decode_choices=False)
    assert got == pytest.approx(expected)


def test_sample_frames_decode_with_cantools():
    sent = make_rows(65534, 2, 3)
    db = load_dbc()
    frames = encode_can(sent, 0)
    for i in range(2):
        t = db.decode_message(frames[4 * i][0], frames[4 * i][1])
        seq16 = (65534 + i) & 0xFFFF
        assert (t["seq"], t["t_us"]) == (seq16, sent.t_us[i])
        assert t["rate_rad_s"] == pytest.approx(float(sent.disc_rate_rad_s[i, seq16 % 3]), abs=0.005)
        for k in range(3):
            d = db.decode_message(*frames[4 * i + 1 + k])
            assert (d["seq"], d["accel_counts"], d["encoder_counts"]) == (
                seq16, sent.accel_counts[i, k], sent.encoder_counts[i, k])


def test_rates_beyond_the_can_range_are_not_encodable():
    with pytest.raises(ValueError):
        encode_can(SetSpeed((400.0, 0.0, 0.0)), 0)
    with pytest.raises(ValueError):
        encode_can(Samples.build(0, [0], [[0, 0, 0]], [[70000, 0, 0]], [[0, 0, 0]]), 0)


def test_bus_load_table_in_the_docs():
    """docs/protocol.md's worst-case figures, recomputed from the frame layout."""
    def bits(n_bytes):
        return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4

    row_bits = sum(bits(len(d)) for _, d in encode_can(make_rows(0, 1), 0))
    control = 10 * (bits(len(encode_can(Heartbeat(), 0)[0][1]))
                    + bits(len(encode_can(Status(State.IDLE, 0, (0, 0, 0)), 0)[0][1])))
    assert (row_bits, control) == (540, 2100)
    load = {odr: (odr * row_bits + control) / 1e6 for odr in (500, 1000, 2000, 4000)}
    assert [round(100 * v, 1) for v in load.values()] == [27.2, 54.2, 108.2, 216.2]
    assert math.floor((0.7e6 - control) / row_bits) == 1292


def test_a_pause_inside_a_row_loses_nothing_until_the_row_is_stale():
    """A quiet bus hands over complete rows but keeps a row whose frames are still coming."""
    from wire import CanDecoder, Samples, encode_can

    msg = Samples.build(0, np.array([10, 20], dtype=np.uint32), np.ones((2, 3), dtype=np.int32),
                        np.zeros((2, 3), dtype=np.uint32), np.zeros((2, 3)))
    frames = encode_can(msg, 0)
    dec = CanDecoder()
    got = []
    for i, (cid, data) in enumerate(frames):
        got += dec.feed(cid, data)
        got += dec.flush(drop_incomplete=False)  # a pause after every frame
    got += dec.flush()
    rows = sum(len(f.msg.rows) for f in got if isinstance(f.msg, Samples))
    assert rows == 2 and dec.duplicate_frames == 0


# --- CAN FD row frames -----------------------------------------------------------------------
FD_ROW = struct.Struct("<I3i3H3h")
"""One row of a ROWS_FD frame, as docs/protocol.md lays it out (28 bytes from offset 2 + 28 k)."""


def fd_frames(sent: Samples) -> list[tuple[int, bytes]]:
    return encode_can(sent, 0, fd=True)


@settings(max_examples=40, deadline=None)
@given(first_seq=st.integers(0, 2**32 - 1), n=st.integers(1, 300), seed=st.integers(0, 2**16))
def test_fd_rows_round_trip(first_seq, n, seed):
    sent = make_rows(first_seq, n, seed)
    dec, msgs = decode_all(fd_frames(sent))
    rows = [m for m in msgs if isinstance(m, Samples)]
    got = np.concatenate([m.rows for m in rows])
    assert len(got) == n and dec.incomplete_rows == 0 and dec.duplicate_frames == 0
    assert all(b.first_seq == a.first_seq + len(a) for a, b in zip(rows, rows[1:]))  # consecutive
    assert rows[0].first_seq == first_seq & 0xFFFF  # the host numbers rows from the 16-bit seq
    for field in ("t_us", "accel_counts", "encoder_counts"):
        np.testing.assert_array_equal(got[field], sent.rows[field])
    np.testing.assert_allclose(got["disc_rate_rad_s"], np.round(sent.disc_rate_rad_s / 0.01) * 0.01, atol=1e-5)


def test_fd_frames_hold_two_rows_as_documented():
    sent = make_rows(65535, 5, 7)
    frames = fd_frames(sent)
    assert [(cid, len(d)) for cid, d in frames] == [(CanId.ROWS_FD, 64)] * 2 + [(CanId.ROWS_FD, 32)]
    for f, (_, data) in enumerate(frames):
        assert struct.unpack_from("<H", data)[0] == (65535 + 2 * f) & 0xFFFF
        for k in range(len(data) // 32):
            i = 2 * f + k
            t, ax, ay, az, ex, ey, ez, rx, ry, rz = FD_ROW.unpack_from(data, 2 + 28 * k)
            assert (t, ax, ay, az, ex, ey, ez) == (sent.t_us[i], *sent.accel_counts[i], *sent.encoder_counts[i])
            assert np.allclose(np.array([rx, ry, rz]) * 0.01, sent.disc_rate_rad_s[i], atol=0.005 + 1e-6)
        assert data[2 + 28 * (len(data) // 32):] == bytes(len(data) - 2 - 28 * (len(data) // 32))  # zero padding


def test_fd_frames_decode_with_cantools():
    sent = make_rows(100, 3, 5)
    db = load_dbc()
    for f, (cid, data) in enumerate(fd_frames(sent)):
        d = db.decode_message(cid, data, allow_truncated=True)
        assert d["seq"] == 100 + 2 * f
        for k in range(len(data) // 32):
            i = 2 * f + k
            assert d[f"row{k}_t_us"] == sent.t_us[i]
            assert [d[f"row{k}_accel_{a}_counts"] for a in "xyz"] == list(sent.accel_counts[i])
            assert [d[f"row{k}_encoder_{a}_counts"] for a in "xyz"] == list(sent.encoder_counts[i])
            assert [d[f"row{k}_rate_{a}_rad_s"] for a in "xyz"] == pytest.approx(list(sent.disc_rate_rad_s[i]),
                                                                                 abs=0.005 + 1e-6)


def test_fd_lost_and_repeated_frames_are_gaps_and_duplicates():
    sent = make_rows(0, 20, 2)
    frames = fd_frames(sent)
    dec, msgs = decode_all(frames[:3] + frames[4:6] + [frames[5]] + frames[6:])  # frame 3 lost, frame 5 twice
    seq = np.concatenate([m.first_seq + np.arange(len(m)) for m in msgs if isinstance(m, Samples)])
    np.testing.assert_array_equal(seq, [s for s in range(20) if s not in (6, 7)])
    assert dec.duplicate_frames == 1


def test_fd_sequence_far_behind_restarts_the_count_and_bad_lengths_are_counted():
    first, second = fd_frames(make_rows(5000, 4, 1)), fd_frames(make_rows(0, 4, 2))
    dec, msgs = decode_all(first + second + [(CanId.ROWS_FD, bytes(48)), (CanId.ROWS_FD, bytes(8))])
    starts = [m.first_seq for m in msgs if isinstance(m, Samples)]
    assert starts[0] == 5000 and starts[-2:] == [0, 2]  # the rig rebooted: numbering restarts
    assert dec.bad_payloads == 2


def test_fd_bus_load_fits_4000_rows_and_the_docs_show_the_tables():
    from wire import CAN_FD
    from wire.bus_load import FD_TABLES, LOAD_LIMIT, load, max_rows_s, table

    assert CAN_FD.data_bitrate == 5_000_000
    worst = load(4000, CAN_FD)
    assert worst.frames_s == 2000 and worst.busy_s_per_s <= LOAD_LIMIT
    assert round(100 * worst.busy_s_per_s, 1) == 34.2  # 2000 x (34 / 1e6 + 679 / 5e6) s + control
    assert not load(4000, CAN_FD, data_bitrate=2_000_000).fits and max_rows_s(CAN_FD, 2_000_000) == 3737
    doc = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()
    for rate, rows in FD_TABLES:
        for line in table(CAN_FD, rows, rate):
            assert line in doc
