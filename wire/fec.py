"""A byte framing that survives a noisy line: every frame in Reed-Solomon codewords that each
correct one damaged byte, found again by a mark and a protected length instead of a delimiter
(docs/protocol.md, "Framing for a noisy line: rs-fec").

COBS_CRC drops a frame for any flipped bit, and COBS turns one flipped bit into a garbled rest
of frame, so no code inside it can help. Here positions never move: a frame is
`MARK | length | 2 check bytes` (one 6-byte codeword) then the body (type, seq, payload,
CRC-32, as in COBS_CRC) in blocks of 62 bytes (the first one shorter), each followed by its 2
check bytes (shortened RS(64, 62) over GF(2^8), polynomial 0x11D, roots 1 and alpha: one byte
error per block corrected, two or more detected). The CRC-32 still checks every frame after correction, so a
frame the code cannot mend is dropped, never stored wrong.

Hand-written (vectorised with numpy) because the kept pure-Python codec, `reedsolo`, takes
6.5 ms to encode and 4.7 ms to check one 20-row SAMPLES frame here, more than a core at 4000
rows/s; the test suite checks the check bytes against it.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

from rigcore.errors import ProtocolError

from .framing import MIN_FRAME, ByteFraming, Frame
from .messages import MESSAGE_CLASSES, Message, unpack_payload

MARK = b"\xa5\xc3"
BLOCK_DATA = 62
CHECK = 2
BLOCK = BLOCK_DATA + CHECK
HEAD = 2 + 2 + CHECK
"""MARK, body length (u16), check bytes: one codeword."""
_LEN = struct.Struct("<H")
_TYPE_SEQ = struct.Struct("<BH")
_CRC = struct.Struct("<I")

# GF(2^8) with x^8 + x^4 + x^3 + x^2 + 1, alpha = 2
_EXP = np.zeros(512, dtype=np.uint8)
_LOG = np.zeros(256, dtype=np.int64)
_x = 1
for _i in range(255):
    _EXP[_i], _LOG[_x] = _x, _i
    _x <<= 1
    if _x & 0x100:
        _x ^= 0x11D
_EXP[255:510] = _EXP[:255]
_TIMES_INV_1_PLUS_ALPHA = np.array([0] + [_EXP[(_LOG[v] + 255 - _LOG[3]) % 255] for v in range(1, 256)],
                                   dtype=np.uint8)
"""v / (1 + alpha): solves the two check equations for the first check byte."""


def _power_table(width: int) -> np.ndarray:
    """[i, v] = v * alpha^(width-1-i): column i's weight in the second syndrome, for every byte."""
    v = np.arange(256)
    table = _EXP[_LOG[v][None, :] + np.arange(width - 1, -1, -1)[:, None]]
    table[:, 0] = 0
    return table


_WEIGHTS = {HEAD: _power_table(HEAD), BLOCK: _power_table(BLOCK)}
_COLUMNS = {w: np.arange(w) for w in _WEIGHTS}


def _syndrome_1(words: np.ndarray) -> np.ndarray:
    """sum_i c_i alpha^(n-1-i) over each row (XOR of the products): the code's second syndrome."""
    width = words.shape[1]
    return np.bitwise_xor.reduce(_WEIGHTS[width][_COLUMNS[width], words], axis=1)


def _encode_words(words: np.ndarray) -> None:
    """Fill the last two columns of each row (data before them, zero check bytes) with the check
    bytes that make both syndromes zero."""
    d0 = np.bitwise_xor.reduce(words, axis=1)
    p0 = _TIMES_INV_1_PLUS_ALPHA[d0 ^ _syndrome_1(words)]
    words[:, -2] = p0
    words[:, -1] = d0 ^ p0


def _correct_words(words: np.ndarray, first_real: np.ndarray) -> tuple[bool, int]:
    """Correct one byte error per row in place (rows are codewords right-aligned after zero
    padding, real bytes from column `first_real`); (every row good, bytes corrected)."""
    s0 = np.bitwise_xor.reduce(words, axis=1)
    s1 = _syndrome_1(words)
    bad = (s0 != 0) | (s1 != 0)
    if not bad.any():
        return True, 0
    rows = np.flatnonzero(bad)
    if np.any((s0[rows] == 0) | (s1[rows] == 0)):
        return False, 0
    power = (_LOG[s1[rows]] - _LOG[s0[rows]]) % 255
    col = words.shape[1] - 1 - power
    if np.any(col < first_real[rows]):
        return False, 0
    words[rows, col] ^= s0[rows]
    return True, len(rows)


def _crc_ok(body: bytes) -> bool:
    return zlib.crc32(memoryview(body)[:-4]) == _CRC.unpack_from(body, len(body) - 4)[0]


_HEAD_WEIGHTS = _WEIGHTS[HEAD].tolist()
_HEAD_P0 = _TIMES_INV_1_PLUS_ALPHA.tolist()
_LOG_LIST = _LOG.tolist()


def _head(length: int) -> bytes:
    """The header codeword (plain Python: six bytes are cheaper without numpy)."""
    word = MARK + _LEN.pack(length)
    d0 = word[0] ^ word[1] ^ word[2] ^ word[3]
    d1 = 0
    for i, v in enumerate(word):
        d1 ^= _HEAD_WEIGHTS[i][v]
    p0 = _HEAD_P0[d0 ^ d1]
    return word + bytes((p0, d0 ^ p0))


def _read_head(word: bytes) -> tuple[bytes, int] | None:
    """(the header corrected, bytes corrected), or None if it has two or more errors."""
    s0 = s1 = 0
    for i, v in enumerate(word):
        s0 ^= v
        s1 ^= _HEAD_WEIGHTS[i][v]
    if not s0 and not s1:
        return word, 0
    if not s0 or not s1:
        return None
    col = HEAD - 1 - (_LOG_LIST[s1] - _LOG_LIST[s0]) % 255
    if col < 0:
        return None
    fixed = bytearray(word)
    fixed[col] ^= s0
    return bytes(fixed), 1


def _blocks(n_bytes: int) -> int:
    return -(-n_bytes // BLOCK_DATA)


def encoded_size(body_bytes: int) -> int:
    """Bytes on the wire of a frame whose body (type, seq, payload, CRC-32) has this length."""
    return HEAD + body_bytes + CHECK * _blocks(body_bytes)


def encode(msg: Message, seq: int) -> bytes:
    """One frame: header codeword, then the body in 62-byte blocks each with its check bytes
    (the first block short when the body is not a multiple of 62: a shortened codeword)."""
    body = _TYPE_SEQ.pack(int(msg.TYPE), seq & 0xFFFF) + msg.pack()
    body += _CRC.pack(zlib.crc32(body))
    n = len(body)
    k = _blocks(n)
    pad = k * BLOCK_DATA - n
    data = np.zeros(k * BLOCK_DATA, dtype=np.uint8)
    data[pad:] = np.frombuffer(body, dtype=np.uint8)
    words = np.zeros((k, BLOCK), dtype=np.uint8)
    words[:, :BLOCK_DATA] = data.reshape(k, BLOCK_DATA)
    _encode_words(words)
    return _head(n) + words.tobytes()[pad:]


class FecDecoder:
    """Streaming decoder of `rs-fec` frames, with FrameDecoder's interface: `feed(bytes)` returns
    the frames completed; damaged frames are counted and dropped, never raised.

    Counters: `frames_ok`, `bytes_in`, `corrected_bytes` (mended, not errors), `crc_errors`
    (a block with two or more byte errors, or a CRC-32 mismatch after correction),
    `bad_headers` (a mark whose length word could not be read), `short_frames`,
    `unknown_types`, `bad_payloads`, `skipped_bytes` (between frames while finding the next mark)."""

    NOT_ERRORS = ("frames_ok", "bytes_in", "corrected_bytes")

    def __init__(self) -> None:
        self.frames_ok = self.bytes_in = self.corrected_bytes = 0
        self.crc_errors = self.bad_headers = self.short_frames = 0
        self.unknown_types = self.bad_payloads = self.skipped_bytes = 0
        self.rejected: list[tuple[int, int, str]] = []
        self._buf = bytearray()
        self._synced = False
        """The next frame starts where the last good one ended: its header is read there even
        with a damaged mark."""

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in (
            "frames_ok", "bytes_in", "corrected_bytes", "crc_errors", "bad_headers", "short_frames",
            "unknown_types", "bad_payloads", "skipped_bytes")}

    @property
    def errors(self) -> int:
        return sum(v for k, v in self.counters().items() if k not in self.NOT_ERRORS)

    def feed(self, data: bytes) -> list[Frame]:
        self.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        while True:
            if not self._synced:
                i = buf.find(MARK, pos)
                if i < 0:
                    keep = max(pos, len(buf) - 1)  # the last byte may begin a mark
                    self.skipped_bytes += keep - pos
                    pos = keep
                    break
                self.skipped_bytes += i - pos
                pos = i
            if len(buf) - pos < HEAD:
                break
            length = self._length(buf, pos)
            if length is None:
                pos += 1
                continue
            total = encoded_size(length)
            if len(buf) - pos < total:
                break
            body = self._body(buf, pos + HEAD, length)
            if body is None:
                self.crc_errors += 1
                self._synced = False
                pos += 1
                continue
            self._frame(body, out)
            pos += total
            self._synced = True
        del buf[:pos]
        return out

    def _length(self, buf: bytearray, pos: int) -> int | None:
        """The body length in the header at `pos`, corrected; None if it is no header."""
        head = _read_head(bytes(buf[pos:pos + HEAD]))
        if head is None or head[0][:2] != MARK:
            if self._synced:
                self.bad_headers += 1
            self._synced = False
            return None
        word, fixed = head
        (length,) = _LEN.unpack_from(word, 2)
        if length < MIN_FRAME:
            self.short_frames += 1
            self._synced = False
            return None
        self.corrected_bytes += fixed
        return length

    def _body(self, buf: bytearray, start: int, length: int) -> bytes | None:
        """The body, corrected and its CRC-32 checked; None if it cannot be mended."""
        k = _blocks(length)
        pad = k * BLOCK_DATA - length
        flat = np.zeros(k * BLOCK, dtype=np.uint8)
        flat[pad:] = np.frombuffer(buf, dtype=np.uint8, count=encoded_size(length) - HEAD, offset=start)
        words = flat.reshape(k, BLOCK)
        body = words[:, :BLOCK_DATA].tobytes()[pad:]
        if _crc_ok(body):  # an intact frame (most of them) needs no syndromes
            return body
        first_real = np.zeros(k, dtype=np.int64)
        first_real[0] = pad
        ok, fixed = _correct_words(words, first_real)
        if not ok:
            return None
        body = words[:, :BLOCK_DATA].tobytes()[pad:]
        if not _crc_ok(body):
            return None
        self.corrected_bytes += fixed
        return body

    def _frame(self, body: bytes, out: list[Frame]) -> None:
        msg_type, seq = _TYPE_SEQ.unpack_from(body)
        if msg_type not in MESSAGE_CLASSES:
            self.unknown_types += 1
            self._reject(msg_type, seq, "unknown_types")
            return
        try:
            out.append(Frame(seq, unpack_payload(msg_type, body[_TYPE_SEQ.size:-4])))
        except ProtocolError:
            self.bad_payloads += 1
            self._reject(msg_type, seq, "bad_payloads")
            return
        self.frames_ok += 1

    def _reject(self, msg_type: int, seq: int, counter: str) -> None:
        self.rejected.append((msg_type, seq, counter))
        del self.rejected[:-16]


RS_FEC = ByteFraming("rs-fec", encode, FecDecoder, b"")
"""The protocol's messages in Reed-Solomon protected frames, for a line with bit errors."""
