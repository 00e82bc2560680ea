"""The rs-fec byte framing (`wire.fec`): its check bytes are the Reed-Solomon code `reedsolo`
computes, one damaged byte per block is mended, more are detected and the frame dropped (never
decoded wrong), random bit errors at 1e-3 per byte leave nearly every frame intact, and the
decoder finds frames again after junk and after a damaged header."""
from __future__ import annotations

import numpy as np
import pytest
import reedsolo

from rigcore.riginfo import RigInfo
from wire import Ack, Heartbeat, Hello, Info, Nak, Samples, SetSpeed, State, Status
from wire.fec import BLOCK, BLOCK_DATA, HEAD, RS_FEC, FecDecoder, encode, encoded_size


def samples(first: int, n: int = 20, seed: int = 0) -> Samples:
    rng = np.random.default_rng(seed)
    return Samples.build(first, rng.integers(0, 2**32, n), rng.integers(-(2**31), 2**31, (n, 3)),
                         rng.integers(0, 2**16, (n, 3)), rng.normal(0, 100, (n, 3)))


def same(a, b) -> bool:
    if isinstance(a, Samples):
        return isinstance(b, Samples) and a.first_seq == b.first_seq and a.rows.tobytes() == b.rows.tobytes()
    return a == b


MESSAGES = [Hello(1), SetSpeed((1.5, -2.0, 3.25)), Heartbeat(), Ack(3, 2), Nak(3, 2, 4, "not now"),
            Status(State.STREAMING, 5, (1.0, 2.0, 3.0), "x"), Info(9, RigInfo()), samples(7), samples(0, 1)]


def test_every_message_round_trips_and_the_sizes_are_as_documented():
    blob = b"".join(encode(m, i) for i, m in enumerate(MESSAGES))
    dec = FecDecoder()
    got = []
    for i in range(0, len(blob), 97):  # fed in pieces that cut frames anywhere
        got += dec.feed(blob[i:i + 97])
    assert [f.seq for f in got] == list(range(len(MESSAGES)))
    assert all(same(m, f.msg) for m, f in zip(MESSAGES, got))
    body = 3 + len(samples(7).pack()) + 4
    assert len(encode(samples(7), 0)) == encoded_size(body) == HEAD + body + 2 * -(-body // BLOCK_DATA)
    assert dec.errors == 0 and dec.frames_ok == len(MESSAGES)


def test_check_bytes_are_reedsolos_code():
    """Each 64-byte block is a Reed-Solomon codeword of GF(2^8)/0x11D with roots 1 and alpha
    (reedsolo: nsym 2, fcr 0, generator 2): the first block, shortened, with its zero padding."""
    rs = reedsolo.RSCodec(2, fcr=0, prim=0x11D, generator=2, c_exp=8)
    frame = encode(samples(3, 40), 1)
    body_len = len(frame) - HEAD - 2 * -(-(len(frame) - HEAD) // BLOCK)
    pad = -body_len % BLOCK_DATA
    blocks = np.frombuffer(bytes(pad) + frame[HEAD:], dtype=np.uint8).reshape(-1, BLOCK)
    assert len(blocks) > 5
    for block in blocks:
        assert bytes(rs.encode(bytearray(block[:BLOCK_DATA].tobytes()))) == block.tobytes()
    head = frame[:HEAD]
    assert bytes(rs.encode(bytearray(head[:4]))) == head


def test_one_damaged_byte_per_block_is_mended_two_are_detected():
    msg = samples(11, 40, 2)
    frame = bytearray(encode(msg, 5))
    once = frame.copy()
    for i in range(HEAD + 3, len(once), BLOCK):
        once[i] ^= 0x41  # one byte in every block (and none in the header)
    once[0] ^= 0x80  # the mark too: the frame after a good one is read where it must start
    twice = frame.copy()
    twice[HEAD + 70] ^= 1
    twice[HEAD + 71] ^= 2  # two in one block
    dec = FecDecoder()
    got = dec.feed(encode(Heartbeat(), 4) + bytes(once) + bytes(twice) + encode(Heartbeat(), 6))
    assert [f.seq for f in got] == [4, 5, 6]  # the twice-damaged frame is dropped, not decoded wrong
    assert same(got[1].msg, msg)
    assert dec.corrected_bytes == 1 + len(range(HEAD + 3, len(once), BLOCK)) and dec.crc_errors == 1


def test_random_bit_errors_leave_nearly_every_frame_intact_and_none_wrong():
    """1e-3 bit errors per byte (one bit of a byte flipped): 20-row frames of 847 bytes."""
    rng = np.random.default_rng(7)
    sent = [samples(20 * i, 20, i) for i in range(600)]
    blob = np.frombuffer(b"".join(encode(m, i) for i, m in enumerate(sent)), dtype=np.uint8).copy()
    hits = np.flatnonzero(rng.random(len(blob)) < 1e-3)
    blob[hits] ^= (1 << rng.integers(0, 8, len(hits))).astype(np.uint8)
    assert len(hits) > 400  # about half of the frames are hit
    dec = FecDecoder()
    got = dec.feed(blob.tobytes())
    assert all(same(sent[f.seq], f.msg) for f in got)
    assert len(got) >= 0.95 * len(sent)
    assert dec.corrected_bytes > 300


@pytest.mark.parametrize("junk", [b"\x00" * 5, b"\xa5\xc3\xff\xff\x00\x00 junk", bytes(range(256)) * 3])
def test_frames_are_found_again_after_junk(junk):
    dec = FecDecoder()
    got = dec.feed(junk + encode(Hello(1), 1) + junk[: len(junk) // 2] + encode(Heartbeat(), 2))
    assert [f.seq for f in got] == [1, 2]
    assert dec.skipped_bytes > 0


def test_the_framing_object():
    assert RS_FEC.name == "rs-fec" and RS_FEC.resync == b""
    assert isinstance(RS_FEC.decoder(), FecDecoder) and RS_FEC.encode is encode
