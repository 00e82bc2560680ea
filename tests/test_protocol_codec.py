"""Codec round trips, robustness of the streaming decoder, and the quantisation rules."""
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    Fault,
    FrameDecoder,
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
    accel_to_counts,
    angle_to_counts,
    counts_to_accel,
    counts_to_angle,
    encode,
    time_to_us,
)
from wire.framing import MAX_FRAME

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
u16 = st.integers(0, 0xFFFF)
text = st.text(max_size=40)


def rows_strategy(max_rows=40):
    return st.integers(0, max_rows).flatmap(
        lambda n: st.tuples(
            st.integers(0, 2**32 - 1),
            st.lists(st.integers(0, 2**32 - 1), min_size=n, max_size=n),
            st.lists(st.integers(-(2**31), 2**31 - 1), min_size=3 * n, max_size=3 * n),
            st.lists(st.integers(0, 2**32 - 1), min_size=3 * n, max_size=3 * n),
            st.lists(f32, min_size=3 * n, max_size=3 * n),
        )
    )


def samples_from(t):
    first, t_us, acc, enc, rate = t
    n = len(t_us)
    return Samples.build(first, np.array(t_us, np.uint32), np.array(acc).reshape(n, 3), np.array(enc).reshape(n, 3),
                         np.array(rate, np.float32).reshape(n, 3))


messages = st.one_of(
    st.builds(Hello, u16),
    st.builds(lambda r: SetSpeed(tuple(r)), st.lists(f32, min_size=3, max_size=3)),
    st.just(StartStream()),
    st.just(StopStream()),
    st.just(Heartbeat()),
    st.builds(lambda s, f, r, why: Status(s, f, tuple(r), why), st.sampled_from(State), u16,
              st.lists(f32, min_size=3, max_size=3), text),
    st.builds(Ack, u16, st.integers(0, 255)),
    st.builds(Nak, u16, st.integers(0, 255), st.integers(0, 255), text),
    rows_strategy().map(samples_from),
)


@given(st.lists(st.tuples(messages, u16), max_size=8), st.integers(1, 300))
def test_round_trip_any_chunking(pairs, chunk):
    stream = b"".join(encode(m, s) for m, s in pairs)
    dec = FrameDecoder()
    out = [f for i in range(0, len(stream), chunk) for f in dec.feed(stream[i : i + chunk])]
    assert [(f.msg, f.seq) for f in out] == pairs
    assert dec.frames_ok == len(pairs) and dec.errors == 0


def test_info_round_trip_keeps_every_riginfo_field():
    rig = RigInfo(
        serial_number="Ünï-7", firmware_version="1.2.3-rc1", protocol_version=1, disc_count=3,
        radius_m=(0.011, 0.012, 0.013), centre_m=((0.1, -0.2, 0.3), (0.0, 0.5, 0.0), (1e-3, 2e-3, 3e-3)),
        accel_lsb_m_s2=1.234e-6, accel_full_scale_m_s2=156.9, encoder_cpr=1 << 20, odr_hz=3999.5,
        max_rate_rad_s=321.0, extra={"b": [1, 2], "a": "x"},
    )
    (frame,) = FrameDecoder().feed(encode(Info(42, rig), 3))
    assert frame.msg == Info(42, rig)


@settings(max_examples=300)
@given(st.binary(max_size=2000), st.integers(1, 500))
def test_decoder_never_raises_on_arbitrary_bytes(data, chunk):
    dec = FrameDecoder()
    for i in range(0, len(data), chunk):
        dec.feed(data[i : i + chunk])
    assert dec.frames_ok + dec.errors <= data.count(0) + 1


@settings(max_examples=200)
@given(
    st.lists(rows_strategy(12).map(samples_from), min_size=1, max_size=6),
    st.lists(st.tuples(st.sampled_from(["flip", "insert", "delete", "zero"]), st.integers(0, 10**6),
                       st.integers(1, 255)),
             min_size=1, max_size=6),
)
def test_corruption_never_yields_a_sample_that_was_not_sent(sent, damage):
    stream = bytearray(b"".join(encode(s, i) for i, s in enumerate(sent)))
    for kind, pos, value in damage:
        pos %= len(stream)
        if kind == "flip":
            stream[pos] ^= value
        elif kind == "insert":
            stream.insert(pos, value)
        elif kind == "delete":
            del stream[pos]
        else:
            stream[pos] = 0
    dec = FrameDecoder()
    frames = dec.feed(bytes(stream))
    for f in frames:
        assert f.msg == sent[f.seq]


def test_oversize_run_without_delimiter_is_dropped_and_decoding_resumes():
    dec = FrameDecoder()
    good = encode(Heartbeat(), 1)
    junk = b"\x01" * (MAX_FRAME + 10)
    out = dec.feed(junk[:5000]) + dec.feed(junk[5000:]) + dec.feed(b"\x00" + good)
    assert [f.msg for f in out] == [Heartbeat()]
    assert dec.oversize_frames == 1 and dec.errors == 1


def test_samples_decode_is_a_view_of_the_received_bytes():
    s = Samples.build(5, np.arange(100), np.ones((100, 3)), np.ones((100, 3)), np.ones((100, 3)))
    (frame,) = FrameDecoder().feed(encode(s, 0))
    assert frame.msg.rows.base is not None and not frame.msg.rows.flags.writeable


def test_status_flags_and_short_payload():
    st_msg = Status(State.FAULT, Fault.WATCHDOG | Fault.STALL, (0.0, 1.0, -1.0), "watchdog: no host frame")
    (frame,) = FrameDecoder().feed(encode(st_msg, 1))
    assert frame.msg == st_msg and frame.msg.fault_flags & Fault.WATCHDOG


def test_samples_rejects_too_many_rows():
    n = Samples.MAX_ROWS + 1
    with pytest.raises(ValueError):
        Samples.build(0, np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))).pack()


# --- scaling -----------------------------------------------------------------------------------


@given(st.floats(-70.0, 70.0), st.sampled_from([1e-6, 1.25e-4, 3.9e-5]))
def test_accel_quantisation_within_half_an_lsb(a, lsb):
    counts = accel_to_counts(np.array([a]), lsb, 78.0)
    assert abs(counts_to_accel(counts, lsb)[0] - a) <= lsb / 2 * (1 + 1e-9)


def test_accel_saturates_at_full_scale():
    counts = accel_to_counts(np.array([1e9, -1e9, 0.0]), 1e-3, 20.0)
    np.testing.assert_array_equal(counts, [20000, -20000, 0])


@given(st.floats(-100.0, 100.0), st.sampled_from([4096, 65536, 1 << 20]))
def test_angle_quantisation(angle, cpr):
    counts = angle_to_counts(np.array([angle]), cpr)
    back = counts_to_angle(counts, cpr)[0]
    assert 0 <= counts[0] < cpr and 0.0 <= back < 2 * math.pi
    err = (back - angle + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) <= math.pi / cpr * (1 + 1e-6)


def test_time_wraps_at_2_pow_32_us():
    t = np.array([0.0, 1e-6, 4294.967295, 4294.967296, 4294.967297])
    np.testing.assert_array_equal(time_to_us(t), [0, 1, 2**32 - 1, 0, 1])


def test_set_speed_payload_layout():
    payload = SetSpeed((1.0, -2.0, 3.5)).pack()
    assert struct.unpack("<3f", payload) == (1.0, -2.0, 3.5)
