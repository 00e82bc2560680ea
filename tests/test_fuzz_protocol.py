"""Fuzzing the wire decoders with well-formed envelopes around bad contents, where random bytes
never reach (test_protocol_codec.py feeds random and damaged byte streams; random bytes almost
never pass the CRC, so the payload parsers behind it are fuzzed here):

- serial: frames with a correct CRC around any type byte and any payload, and valid payloads
  mutated then re-framed: counted as ok / unknown type / bad payload, never an exception;
- CAN: any id and data (0..8 bytes), and valid row streams with frames corrupted, repeated,
  reordered and foreign frames mixed in: never an exception, every frame counted once, and every
  row the decoder emits carries values that were sent for that row's sequence number."""
from __future__ import annotations

import random
import struct
import zlib

import numpy as np
import pytest
from cobs import cobs
from hypothesis import given, strategies as st

from fuzz_support import fuzz_settings
from rigcore.errors import ProtocolError
from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    CanDecoder,
    CanId,
    FrameDecoder,
    Hello,
    Info,
    MsgType,
    Nak,
    Samples,
    SetSpeed,
    State,
    Status,
    decode_frame,
    encode,
    encode_can,
)
from wire.messages import MESSAGE_CLASSES, unpack_payload

pytestmark = pytest.mark.timeout(60)
FUZZ = fuzz_settings(150)

DROP_COUNTERS = ("cobs_errors", "crc_errors", "short_frames", "unknown_types", "bad_payloads", "oversize_frames")


def framed(type_byte: int, seq: int, payload: bytes) -> bytes:
    """A frame built by hand from docs/protocol.md: COBS(type | seq | payload | CRC-32) 0x00."""
    body = struct.pack("<BH", type_byte, seq) + payload
    return cobs.encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00"


def valid_payloads() -> list[tuple[int, bytes]]:
    """One valid payload of every message type (the seeds that mutations start from)."""
    rows = Samples.build(7, np.arange(5) * 250, np.arange(15).reshape(5, 3) - 7,
                         np.arange(15).reshape(5, 3) * 1000, np.full((5, 3), 100.0))
    msgs = [Hello(1), SetSpeed((1.0, -2.0, 3.0)), Status(State.STREAMING, 0x21, (1.0, 2.0, 3.0), "watchdog"),
            Ack(3, 2), Nak(3, 2, 4, "in FAULT"), rows, Info(9, RigInfo(extra={"k": [1, 2]}))]
    return [(int(m.TYPE), m.pack()) for m in msgs] + [(int(t), b"") for t in
                                                        (MsgType.START_STREAM, MsgType.STOP_STREAM, MsgType.HEARTBEAT)]


SEEDS = valid_payloads()


def mutate(payload: bytes, ops: list[tuple[str, int, int]]) -> bytes:
    out = bytearray(payload)
    for kind, pos, value in ops:
        pos = pos % (len(out) + 1)
        if kind == "flip" and out:
            out[pos % len(out)] ^= value or 1
        elif kind == "insert":
            out[pos:pos] = bytes([value])
        elif kind == "delete" and out:
            del out[pos % len(out)]
        elif kind == "truncate":
            del out[pos:]
        elif kind == "extend":
            out += bytes([value]) * (pos % 9)
    return bytes(out)


mutations = st.lists(st.tuples(st.sampled_from(["flip", "insert", "delete", "truncate", "extend"]),
                               st.integers(0, 10_000), st.integers(0, 255)), min_size=1, max_size=5)


def check_frames(frames: list[bytes], chunk: int) -> FrameDecoder:
    """Feed the frames in chunks; every frame is counted exactly once and nothing escapes."""
    stream = b"".join(frames)
    dec = FrameDecoder()
    out = []
    for i in range(0, len(stream), chunk):
        out += dec.feed(stream[i:i + chunk])
    assert dec.frames_ok == len(out)
    assert dec.frames_ok + dec.errors == len(frames)
    assert dec.crc_errors == dec.cobs_errors == dec.short_frames == dec.oversize_frames == 0
    return dec


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=300)),
                min_size=1, max_size=10), st.integers(1, 400))
def test_any_type_and_payload_behind_a_good_crc_is_decoded_or_counted(parts, chunk):
    dec = check_frames([framed(*p) for p in parts], chunk)
    unknown = sum(1 for t, _, _ in parts if t not in MESSAGE_CLASSES)
    assert dec.unknown_types == unknown
    assert len(dec.rejected) == min(16, dec.unknown_types + dec.bad_payloads)


@FUZZ
@given(st.integers(0, len(SEEDS) - 1), mutations, st.integers(0, 0xFFFF), st.integers(1, 400))
def test_mutated_payloads_are_decoded_or_counted(which, ops, seq, chunk):
    msg_type, payload = SEEDS[which]
    bad = mutate(payload, ops)
    check_frames([framed(msg_type, seq, bad), framed(msg_type, seq, payload)], chunk)
    try:
        msg = unpack_payload(msg_type, bad)
    except ProtocolError:
        return
    # what decodes re-encodes to a frame that decodes to the same message
    again = decode_frame(encode(msg, seq)[:-1])
    assert again.seq == seq and encode(again.msg, seq) == encode(msg, seq)


@FUZZ
@given(st.binary(max_size=600))
def test_decode_frame_raises_only_protocol_error_naming_a_counter(data):
    try:
        decode_frame(data)
    except ProtocolError as exc:
        assert exc.args[1] in DROP_COUNTERS


# --- CAN -------------------------------------------------------------------------------------

KNOWN_IDS = [int(c) for c in CanId]
can_frames = st.lists(st.tuples(st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x7FF)), st.binary(max_size=8)),
                      max_size=120)


@FUZZ
@given(can_frames, st.integers(1, 40), st.booleans())
def test_can_decoder_counts_every_frame_and_never_raises(frames, batch_rows, flush_often):
    dec = CanDecoder(batch_rows=batch_rows)
    for i, (cid, data) in enumerate(frames):
        dec.feed(cid, data)
        if flush_often and i % 7 == 0:
            dec.flush()
    dec.flush()
    assert dec.frames_ok + dec.unknown_types + dec.bad_payloads == len(frames)
    assert dec.unknown_types == sum(1 for cid, _ in frames if cid not in KNOWN_IDS)


def sent_rows(first_seq: int, n: int, seed: int) -> Samples:
    rng = np.random.default_rng(seed)
    return Samples.build(first_seq, rng.integers(0, 2**32, n), rng.integers(-2**31, 2**31, (n, 3)),
                         rng.integers(0, 2**16, (n, 3)), rng.normal(0, 50, (n, 3)))


@FUZZ
@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.integers(0, 2**31),
       st.lists(st.tuples(st.sampled_from(["flip", "repeat", "swap", "drop", "foreign", "resize"]),
                          st.integers(0, 10**6), st.integers(0, 255)), max_size=12))
def test_damaged_can_row_streams_only_yield_rows_that_were_sent(first_seq, n, seed, damage):
    sent = sent_rows(first_seq, n, seed)
    frames = [(cid, bytearray(d)) for cid, d in encode_can(sent, 0)]
    for kind, pos, value in damage:
        i = pos % len(frames)
        if kind == "flip" and frames[i][1]:
            frames[i][1][pos % len(frames[i][1])] ^= value or 1
        elif kind == "repeat":
            frames.insert(i, (frames[i][0], bytearray(frames[i][1])))
        elif kind == "swap" and len(frames) > 1:
            j = (i + 1 + value % 3) % len(frames)
            frames[i], frames[j] = frames[j], frames[i]
        elif kind == "drop" and len(frames) > 1:
            del frames[i]
        elif kind == "foreign":
            frames.insert(i, (random.Random(value).choice(KNOWN_IDS),
                              bytearray(random.Random(pos).randbytes(value % 9))))
        elif kind == "resize":
            frames[i] = (frames[i][0], frames[i][1][: value % 8])
    dec = CanDecoder(batch_rows=8)
    out = []
    for cid, data in frames:
        out += dec.feed(cid, bytes(data))
    out += dec.flush()
    assert dec.frames_ok + dec.unknown_types + dec.bad_payloads == len(frames)
    # what was sent for each 16-bit sequence number, per field (a flipped frame adds its own values)
    fed: dict[tuple[int, int], set] = {}
    for cid, data in frames:
        if cid in (CanId.ROW_TIME, CanId.DISC_X, CanId.DISC_Y, CanId.DISC_Z) and len(data) == 8:
            seq16 = int.from_bytes(data[:2], "little")
            value = struct.unpack("<I", data[2:6])[0] if cid == CanId.ROW_TIME else struct.unpack("<iH", data[2:8])
            fed.setdefault((cid, seq16), set()).add(value)
    for f in out:
        if not isinstance(f.msg, Samples):
            continue
        m = f.msg
        for i in range(len(m)):
            seq16 = (m.first_seq + i) & 0xFFFF
            assert int(m.t_us[i]) in fed[(CanId.ROW_TIME, seq16)]
            for k, cid in enumerate((CanId.DISC_X, CanId.DISC_Y, CanId.DISC_Z)):
                assert (int(m.accel_counts[i, k]), int(m.encoder_counts[i, k])) in fed[(cid, seq16)]
