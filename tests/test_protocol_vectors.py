"""The codec against the hand-built vectors of tests/vectors/frames.json (docs/protocol.md)."""
import json
from pathlib import Path

import numpy as np
import pytest

from rigcore.riginfo import RigInfo
from wire import CanDecoder, FrameDecoder, MsgType, Samples, encode, encode_can
from wire.messages import MESSAGE_CLASSES

VECTORS = json.loads((Path(__file__).parent / "vectors" / "frames.json").read_text())
SERIAL_OK = [v for v in VECTORS["serial"] if v["kind"] == "ok"]
SERIAL_BAD = [v for v in VECTORS["serial"] if v["kind"] != "ok"]
COUNTERS = ("cobs_errors", "crc_errors", "short_frames", "unknown_types", "bad_payloads", "oversize_frames")


def message_from_fields(msg_type: int, fields: dict):
    """The message a vector describes, built from its documented fields."""
    cls = MESSAGE_CLASSES[msg_type]
    if cls is Samples:
        return Samples.build(
            fields["first_seq"],
            np.array(fields["t_us"], dtype=np.uint32),
            np.array(fields["accel_counts"]).reshape(-1, 3),
            np.array(fields["encoder_counts"]).reshape(-1, 3),
            np.array(fields["disc_rate_rad_s"]).reshape(-1, 3),
        )
    if msg_type == MsgType.INFO:
        f = dict(fields)
        ack = f.pop("ack_seq")
        return cls(ack, RigInfo.from_dict(f))
    if msg_type in (MsgType.SET_SPEED,):
        return cls(tuple(fields["disc_rates_rad_s"]))
    if msg_type == MsgType.STATUS:
        return cls(fields["state"], fields["fault_flags"], tuple(fields["disc_rate_rad_s"]), fields.get("reason", ""))
    return cls(**fields)


@pytest.mark.parametrize("vec", SERIAL_OK, ids=lambda v: v["name"])
def test_decode_vector(vec):
    dec = FrameDecoder()
    frames = dec.feed(bytes.fromhex(vec["hex"]))
    assert len(frames) == 1 and dec.frames_ok == 1 and dec.errors == 0
    assert frames[0].seq == vec["seq"]
    assert int(frames[0].msg.TYPE) == vec["type"]
    assert frames[0].msg == message_from_fields(vec["type"], vec["fields"])


@pytest.mark.parametrize("vec", SERIAL_OK, ids=lambda v: v["name"])
def test_encode_vector(vec):
    assert encode(message_from_fields(vec["type"], vec["fields"]), vec["seq"]).hex() == vec["hex"]


@pytest.mark.parametrize("vec", SERIAL_BAD, ids=lambda v: v["name"])
def test_bad_vector_counted_and_dropped(vec):
    dec = FrameDecoder()
    assert dec.feed(bytes.fromhex(vec["hex"])) == []
    assert getattr(dec, vec["kind"]) == 1
    assert sum(getattr(dec, c) for c in COUNTERS) == 1 and dec.frames_ok == 0


def test_all_vectors_as_one_stream_split_anywhere():
    """The concatenated vectors, fed in odd-sized chunks, give every good frame and count every bad one."""
    stream = b"".join(bytes.fromhex(v["hex"]) for v in VECTORS["serial"])
    for chunk in (1, 7, 64, len(stream)):
        dec = FrameDecoder()
        frames = [f for i in range(0, len(stream), chunk) for f in dec.feed(stream[i : i + chunk])]
        assert [int(f.msg.TYPE) for f in frames] == [v["type"] for v in SERIAL_OK]
        for kind in COUNTERS:
            assert getattr(dec, kind) == sum(v["kind"] == kind for v in SERIAL_BAD), kind


def test_unknown_type_and_bad_payload_are_reported_for_a_nak():
    by_name = {v["name"]: v for v in SERIAL_BAD}
    dec = FrameDecoder()
    dec.feed(bytes.fromhex(by_name["unknown_type"]["hex"])
             + bytes.fromhex(by_name["bad_payload_set_speed_short"]["hex"]))
    assert dec.rejected == [(0x42, 5, "unknown_types"), (0x02, 6, "bad_payloads")]


@pytest.mark.parametrize("vec", VECTORS["can"], ids=lambda v: v["name"])
def test_can_vector(vec):
    msg = message_from_fields(vec["type"], vec["fields"])
    frames = CanDecoder().feed(vec["id"], bytes.fromhex(vec["data"]))
    assert len(frames) == 1 and frames[0].seq == vec["seq"]
    got = frames[0].msg
    if vec["type"] == MsgType.STATUS:
        assert (got.state, got.fault_flags, got.disc_rate_rad_s) == (msg.state, msg.fault_flags, msg.disc_rate_rad_s)
        assert got.reason == ""  # no reason text on CAN
    else:
        assert got == msg
    assert encode_can(msg, vec["seq"]) == [(vec["id"], bytes.fromhex(vec["data"]))]


def test_can_row_vector_wrapping_seq16():
    v = VECTORS["can_rows"]
    dec = CanDecoder()
    for cid, data in v["frames"]:
        assert dec.feed(cid, bytes.fromhex(data)) == []
    (frame,) = dec.flush()
    s = frame.msg
    assert s.first_seq == v["first_seq"] and len(s) == 2
    np.testing.assert_array_equal(s.t_us, v["t_us"])
    np.testing.assert_array_equal(s.accel_counts, v["accel_counts"])
    np.testing.assert_array_equal(s.encoder_counts, v["encoder_counts"])
    for row, (disc, rate) in enumerate(zip(v["rate_disc"], v["rate_rad_s"])):
        assert s.disc_rate_rad_s[row, disc] == pytest.approx(rate, abs=1e-6)
    assert np.isnan(s.disc_rate_rad_s[0, 1]) and s.disc_rate_rad_s[1, 0] == pytest.approx(-100.25)
    assert dec.incomplete_rows == 0 and dec.errors == 0
