"""Serial framing: COBS around `type (u8) | seq (u16) | payload | CRC-32 (u32)`, 0x00-delimited.

`encode` makes one complete frame; `FrameDecoder` turns a byte stream back into messages,
counting and dropping anything damaged (docs/protocol.md, "Framing"). `COBS_CRC` is this framing
as the `ByteFraming` both ends of a byte link take as a parameter.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Callable

from cobs import cobs

from rigcore.errors import ProtocolError

from .messages import MESSAGE_CLASSES, Message, unpack_payload

DELIMITER = b"\x00"
_HEAD = struct.Struct("<BH")
_CRC = struct.Struct("<I")
MIN_FRAME = _HEAD.size + _CRC.size
"""Smallest decoded frame: type, seq and CRC with an empty payload (7 bytes)."""
MAX_FRAME = 65536
"""Largest encoded frame (bytes between delimiters) a decoder accepts; longer runs are dropped."""


@dataclass(frozen=True)
class Frame:
    """A decoded frame: the sender's sequence number and the message."""

    seq: int
    msg: Message


def encode(msg: Message, seq: int) -> bytes:
    """One complete frame (COBS-encoded, trailing 0x00 delimiter) carrying `msg` with sequence `seq`."""
    body = _HEAD.pack(int(msg.TYPE), seq & 0xFFFF) + msg.pack()
    return cobs.encode(body + _CRC.pack(zlib.crc32(body))) + DELIMITER


def decode_frame(encoded: bytes) -> Frame:
    """Decode the bytes of one frame (without delimiter); raises ProtocolError saying what is wrong.

    Its `args[1]` names the counter the failure belongs to (see FrameDecoder)."""
    try:
        raw = cobs.decode(encoded)
    except cobs.DecodeError as exc:
        raise ProtocolError(f"bad COBS: {exc}", "cobs_errors") from None
    if len(raw) < MIN_FRAME:
        raise ProtocolError(f"short frame: {len(raw)} bytes", "short_frames")
    body, (crc,) = raw[:-4], _CRC.unpack_from(raw, len(raw) - 4)
    if zlib.crc32(body) != crc:
        raise ProtocolError("bad CRC", "crc_errors")
    msg_type, seq = _HEAD.unpack_from(body)
    if msg_type not in MESSAGE_CLASSES:
        raise ProtocolError(f"unknown type 0x{msg_type:02x}", "unknown_types", msg_type, seq)
    try:
        return Frame(seq, unpack_payload(msg_type, body[_HEAD.size :]))
    except ProtocolError as exc:
        raise ProtocolError(str(exc), "bad_payloads", msg_type, seq) from None


class FrameDecoder:
    """Streaming decoder: `feed(bytes)` returns the frames completed by those bytes.

    Never raises on bad input: damaged frames are counted (attributes below) and dropped.
    `rejected` keeps (type, seq, counter) of the last well-framed frames that were refused for an
    unknown type or a bad payload, so a rig can NAK them; the caller may clear it."""

    def __init__(self, max_frame: int = MAX_FRAME) -> None:
        self.max_frame = max_frame
        self.frames_ok = 0
        self.cobs_errors = 0
        self.crc_errors = 0
        self.short_frames = 0
        self.unknown_types = 0
        self.bad_payloads = 0
        self.oversize_frames = 0
        self.bytes_in = 0
        self.rejected: list[tuple[int, int, str]] = []
        self._buf = bytearray()
        self._skip_to_delimiter = False

    def counters(self) -> dict[str, int]:
        """Frames decoded, bytes fed and every kind of damaged frame dropped."""
        return {name: getattr(self, name) for name in (
            "frames_ok", "bytes_in", "cobs_errors", "crc_errors", "short_frames", "unknown_types", "bad_payloads",
            "oversize_frames")}

    @property
    def errors(self) -> int:
        """All dropped frames."""
        return (
            self.cobs_errors
            + self.crc_errors
            + self.short_frames
            + self.unknown_types
            + self.bad_payloads
            + self.oversize_frames
        )

    def feed(self, data: bytes) -> list[Frame]:
        """Frames completed by `data` (possibly none), in order."""
        self.bytes_in += len(data)
        if DELIMITER not in data:
            self._append_partial(data)
            return []
        parts = data.split(DELIMITER)
        head, tail = parts[0], parts[-1]
        out: list[Frame] = []
        first = bytes(self._buf) + head if self._buf else head
        skip_first = self._skip_to_delimiter
        self._buf.clear()
        self._skip_to_delimiter = False
        if not skip_first:
            self._decode_into(first, out)
        for chunk in parts[1:-1]:
            self._decode_into(chunk, out)
        self._append_partial(tail)
        return out

    def _append_partial(self, data: bytes) -> None:
        if self._skip_to_delimiter:
            return
        self._buf += data
        if len(self._buf) > self.max_frame:
            self.oversize_frames += 1
            self._buf.clear()
            self._skip_to_delimiter = True

    def _decode_into(self, chunk: bytes, out: list[Frame]) -> None:
        if not chunk:
            return  # back-to-back delimiters are idle filler, not a frame
        if len(chunk) > self.max_frame:
            self.oversize_frames += 1
            return
        try:
            out.append(decode_frame(chunk))
        except ProtocolError as exc:
            counter = exc.args[1]
            setattr(self, counter, getattr(self, counter) + 1)
            if counter in ("unknown_types", "bad_payloads"):
                self.rejected.append((exc.args[2], exc.args[3], counter))
                del self.rejected[:-16]
            return
        self.frames_ok += 1


@dataclass(frozen=True)
class ByteFraming:
    """How messages travel on a byte stream: `encode(msg, seq) -> bytes` frames one message;
    `decoder()` makes a streaming decoder (`feed(bytes) -> list[Frame]`, `counters()`, `rejected`,
    as FrameDecoder)."""

    name: str
    encode: Callable[[Message, int], bytes]
    decoder: Callable[[], FrameDecoder]
    resync: bytes
    """Sent by a host when it opens the link: ends any partial frame in the rig's decoder."""


COBS_CRC = ByteFraming("cobs-crc", encode, FrameDecoder, DELIMITER)
"""The protocol's serial framing (docs/protocol.md)."""
