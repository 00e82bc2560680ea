"""Message types of the rig protocol (docs/protocol.md): dataclasses and their payload layouts.

One module knows the byte layout of every payload; framing (COBS, CRC) lives in `framing`,
the CAN mapping in `can_map`. All integers and floats are little-endian.
"""
from __future__ import annotations

import enum
import json
import struct
from dataclasses import dataclass
from typing import ClassVar, Union

import numpy as np

from rigcore.errors import ProtocolError
from rigcore.riginfo import RigInfo

PROTOCOL_VERSION = 1
"""The protocol version this codec speaks (HELLO and INFO carry it)."""

N_DISCS = 3
"""Protocol version 1 carries exactly three discs (about body X, Y, Z) in every row."""


class MsgType(enum.IntEnum):
    """The `type` byte of a frame. Host-to-rig types are < 0x80, rig-to-host >= 0x80."""

    HELLO = 0x01
    SET_SPEED = 0x02
    START_STREAM = 0x03
    STOP_STREAM = 0x04
    HEARTBEAT = 0x05
    INFO = 0x81
    STATUS = 0x82
    SAMPLES = 0x83
    ACK = 0x84
    NAK = 0x85


class ErrorCode(enum.IntEnum):
    """Why the rig refused a command (the `code` of a NAK)."""

    UNKNOWN_TYPE = 1
    BAD_PAYLOAD = 2
    SPEED_OUT_OF_RANGE = 3
    WRONG_STATE = 4
    UNSUPPORTED_VERSION = 5
    INTERNAL = 6


ERROR_MEANING = {
    ErrorCode.UNKNOWN_TYPE: "unknown message type",
    ErrorCode.BAD_PAYLOAD: "bad payload (wrong length or malformed field)",
    ErrorCode.SPEED_OUT_OF_RANGE: "speed out of range",
    ErrorCode.WRONG_STATE: "command not allowed in the rig's current state",
    ErrorCode.UNSUPPORTED_VERSION: "protocol version not supported",
    ErrorCode.INTERNAL: "internal rig error",
}


def error_meaning(code: int) -> str:
    """Human-readable meaning of a NAK code (also for codes this host does not know)."""
    try:
        return ERROR_MEANING[ErrorCode(code)]
    except ValueError:
        return f"error code {code}"


class State(enum.IntEnum):
    """Rig state reported in STATUS (precedence: FAULT > STREAMING > SPINNING_UP > AT_SPEED > IDLE)."""

    IDLE = 0
    SPINNING_UP = 1
    """Some disc is still changing speed towards its target (up or down)."""
    AT_SPEED = 2
    STREAMING = 3
    FAULT = 4


class Fault(enum.IntFlag):
    """Fault flags of STATUS (u16 on the serial link, the low 12 bits on CAN)."""

    WATCHDOG = 1 << 0
    """Stopped by the watchdog: no valid host frame for 500 ms while armed."""
    OVERSPEED = 1 << 1
    STALL = 1 << 2
    ACCEL_SATURATED = 1 << 3
    ENCODER = 1 << 4
    TX_OVERRUN = 1 << 5
    """Sample rows were dropped because the link could not carry them."""
    INTERNAL = 1 << 6


def fault_names(flags: int) -> str:
    """`'WATCHDOG|STALL'` style text for a fault bit set; `''` for none."""
    names = [f.name for f in Fault if flags & f]
    unknown = flags & ~sum(Fault)
    if unknown:
        names.append(f"0x{unknown:x}")
    return "|".join(n for n in names if n)


ROW_DTYPE = np.dtype(
    [
        ("t_us", "<u4"),
        ("accel_counts", "<i4", (N_DISCS,)),
        ("encoder_counts", "<u4", (N_DISCS,)),
        ("disc_rate_rad_s", "<f4", (N_DISCS,)),
    ]
)
"""One SAMPLES row on the wire: 40 bytes, packed, little-endian."""

_SAMPLES_HEAD = struct.Struct("<IH")
_SET_SPEED = struct.Struct("<3f")
_HELLO = struct.Struct("<H")
_ACK = struct.Struct("<HB")
_NAK = struct.Struct("<HBB")
_STATUS_HEAD = struct.Struct("<BH3f")
_INFO_FIXED = struct.Struct("<HHBI4d3d9d")


def _pack_str(text: str, len_fmt: str = "<B") -> bytes:
    raw = text.encode("utf-8")
    limit = (1 << (8 * struct.calcsize(len_fmt))) - 1
    if len(raw) > limit:
        raise ValueError(f"string of {len(raw)} bytes does not fit a {len_fmt} length")
    return struct.pack(len_fmt, len(raw)) + raw


def _unpack_str(buf: bytes, pos: int, len_fmt: str = "<B") -> tuple[str, int]:
    size = struct.calcsize(len_fmt)
    if pos + size > len(buf):
        raise ProtocolError("string length beyond payload")
    (n,) = struct.unpack_from(len_fmt, buf, pos)
    pos += size
    if pos + n > len(buf):
        raise ProtocolError("string beyond payload")
    try:
        return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"bad UTF-8 in string: {exc}") from None


def _expect_len(payload: bytes, n: int, name: str) -> None:
    if len(payload) != n:
        raise ProtocolError(f"{name} payload is {len(payload)} bytes, expected {n}")


@dataclass(frozen=True)
class Hello:
    """Host -> rig: start of a session; the rig replies INFO (or NAK UNSUPPORTED_VERSION).

    Clears latched faults (e.g. a watchdog stop)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    protocol_version: int = PROTOCOL_VERSION

    def pack(self) -> bytes:
        return _HELLO.pack(self.protocol_version)

    @classmethod
    def unpack(cls, p: bytes) -> "Hello":
        _expect_len(p, _HELLO.size, "HELLO")
        return cls(*_HELLO.unpack(p))


@dataclass(frozen=True)
class SetSpeed:
    """Host -> rig: target spin rate of each disc (X, Y, Z), signed rad/s; reply ACK or NAK."""

    TYPE: ClassVar[MsgType] = MsgType.SET_SPEED
    disc_rates_rad_s: tuple[float, float, float]

    def pack(self) -> bytes:
        return _SET_SPEED.pack(*self.disc_rates_rad_s)

    @classmethod
    def unpack(cls, p: bytes) -> "SetSpeed":
        _expect_len(p, _SET_SPEED.size, "SET_SPEED")
        return cls(tuple(_SET_SPEED.unpack(p)))


@dataclass(frozen=True)
class _Empty:
    """A message without payload."""

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, p: bytes):
        _expect_len(p, 0, cls.TYPE.name)
        return cls()


@dataclass(frozen=True)
class StartStream(_Empty):
    """Host -> rig: start sending SAMPLES; reply ACK (also when already streaming) or NAK WRONG_STATE."""

    TYPE: ClassVar[MsgType] = MsgType.START_STREAM


@dataclass(frozen=True)
class StopStream(_Empty):
    """Host -> rig: stop sending SAMPLES; reply ACK (also when not streaming)."""

    TYPE: ClassVar[MsgType] = MsgType.STOP_STREAM


@dataclass(frozen=True)
class Heartbeat(_Empty):
    """Host -> rig: keep the watchdog fed; the rig replies STATUS."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT


@dataclass(frozen=True)
class Info:
    """Rig -> host: reply to HELLO with everything in `RigInfo`; `ack_seq` echoes the HELLO's seq."""

    TYPE: ClassVar[MsgType] = MsgType.INFO
    ack_seq: int
    rig: RigInfo

    def pack(self) -> bytes:
        r = self.rig
        centre = [v for c in r.centre_m for v in c]
        fixed = _INFO_FIXED.pack(
            self.ack_seq,
            r.protocol_version,
            r.disc_count,
            r.encoder_cpr,
            r.odr_hz,
            r.accel_lsb_m_s2,
            r.accel_full_scale_m_s2,
            r.max_rate_rad_s,
            *r.radius_m,
            *centre,
        )
        extra = json.dumps(r.extra, separators=(",", ":"), sort_keys=True)
        return (
            fixed
            + _pack_str(r.serial_number)
            + _pack_str(r.firmware_version)
            + _pack_str(extra, "<H")
        )

    @classmethod
    def unpack(cls, p: bytes) -> "Info":
        if len(p) < _INFO_FIXED.size:
            raise ProtocolError(f"INFO payload is {len(p)} bytes, shorter than {_INFO_FIXED.size}")
        v = _INFO_FIXED.unpack_from(p)
        pos = _INFO_FIXED.size
        serial, pos = _unpack_str(p, pos)
        firmware, pos = _unpack_str(p, pos)
        extra_text, pos = _unpack_str(p, pos, "<H")
        if pos != len(p):
            raise ProtocolError(f"INFO payload has {len(p) - pos} trailing bytes")
        try:
            extra = json.loads(extra_text) if extra_text else {}
        except json.JSONDecodeError as exc:
            raise ProtocolError(f"INFO extra is not JSON: {exc}") from None
        if not isinstance(extra, dict):
            raise ProtocolError("INFO extra is not a JSON object")
        rig = RigInfo(
            serial_number=serial,
            firmware_version=firmware,
            protocol_version=v[1],
            disc_count=v[2],
            encoder_cpr=v[3],
            odr_hz=v[4],
            accel_lsb_m_s2=v[5],
            accel_full_scale_m_s2=v[6],
            max_rate_rad_s=v[7],
            radius_m=tuple(v[8:11]),
            centre_m=(tuple(v[11:14]), tuple(v[14:17]), tuple(v[17:20])),
            extra=extra,
        )
        return cls(v[0], rig)


@dataclass(frozen=True)
class Status:
    """Rig -> host: reply to HEARTBEAT, and sent unprompted on every state change or new fault."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    state: State
    fault_flags: int
    """`Fault` bits; latched until the next HELLO."""
    disc_rate_rad_s: tuple[float, float, float]
    """Measured signed spin rate of each disc."""
    reason: str = ""
    """Why the rig is in this state or fault (free text, e.g. 'watchdog: no host frame for 500 ms')."""

    def pack(self) -> bytes:
        return _STATUS_HEAD.pack(int(self.state), self.fault_flags, *self.disc_rate_rad_s) + _pack_str(
            self.reason
        )

    @classmethod
    def unpack(cls, p: bytes) -> "Status":
        if len(p) < _STATUS_HEAD.size:
            raise ProtocolError(f"STATUS payload is {len(p)} bytes, shorter than {_STATUS_HEAD.size}")
        state, flags, *rates = _STATUS_HEAD.unpack_from(p)
        reason, pos = _unpack_str(p, _STATUS_HEAD.size)
        if pos != len(p):
            raise ProtocolError(f"STATUS payload has {len(p) - pos} trailing bytes")
        try:
            st = State(state)
        except ValueError:
            raise ProtocolError(f"STATUS state {state} unknown") from None
        return cls(st, flags, tuple(rates), reason)


@dataclass(frozen=True, eq=False)
class Samples:
    """Rig -> host: consecutive rows; row i has sample sequence number `first_seq + i` (mod 2**32).

    `rows` is a structured array of `ROW_DTYPE` (decoded frames give a read-only view of the
    received bytes: no copy, no per-row work)."""

    TYPE: ClassVar[MsgType] = MsgType.SAMPLES
    MAX_ROWS: ClassVar[int] = 1024
    first_seq: int
    rows: np.ndarray

    @classmethod
    def build(
        cls,
        first_seq: int,
        t_us: np.ndarray,
        accel_counts: np.ndarray,
        encoder_counts: np.ndarray,
        disc_rate_rad_s: np.ndarray,
    ) -> "Samples":
        """Rows from per-field arrays (t_us (N,), the others (N, 3)); values are cast to the wire types."""
        rows = np.empty(len(t_us), dtype=ROW_DTYPE)
        rows["t_us"] = t_us
        rows["accel_counts"] = accel_counts
        rows["encoder_counts"] = encoder_counts
        rows["disc_rate_rad_s"] = disc_rate_rad_s
        return cls(int(first_seq) & 0xFFFFFFFF, rows)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def t_us(self) -> np.ndarray:
        return self.rows["t_us"]

    @property
    def accel_counts(self) -> np.ndarray:
        return self.rows["accel_counts"]

    @property
    def encoder_counts(self) -> np.ndarray:
        return self.rows["encoder_counts"]

    @property
    def disc_rate_rad_s(self) -> np.ndarray:
        return self.rows["disc_rate_rad_s"]

    def pack(self) -> bytes:
        if len(self.rows) > self.MAX_ROWS:
            raise ValueError(f"SAMPLES holds at most {self.MAX_ROWS} rows, got {len(self.rows)}")
        rows = np.ascontiguousarray(self.rows, dtype=ROW_DTYPE)
        return _SAMPLES_HEAD.pack(self.first_seq, len(rows)) + rows.tobytes()

    @classmethod
    def unpack(cls, p: bytes) -> "Samples":
        if len(p) < _SAMPLES_HEAD.size:
            raise ProtocolError(f"SAMPLES payload is {len(p)} bytes, shorter than its header")
        first_seq, n = _SAMPLES_HEAD.unpack_from(p)
        _expect_len(p, _SAMPLES_HEAD.size + n * ROW_DTYPE.itemsize, "SAMPLES")
        rows = np.frombuffer(p, dtype=ROW_DTYPE, count=n, offset=_SAMPLES_HEAD.size)
        return cls(first_seq, rows)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Samples):
            return NotImplemented
        return self.first_seq == other.first_seq and self.rows.tobytes() == other.rows.tobytes()


@dataclass(frozen=True)
class Ack:
    """Rig -> host: the command with seq `ack_seq` and type `ack_type` was accepted."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    ack_seq: int
    ack_type: int

    def pack(self) -> bytes:
        return _ACK.pack(self.ack_seq, self.ack_type)

    @classmethod
    def unpack(cls, p: bytes) -> "Ack":
        _expect_len(p, _ACK.size, "ACK")
        return cls(*_ACK.unpack(p))


@dataclass(frozen=True)
class Nak:
    """Rig -> host: the command with seq `ack_seq` and type `ack_type` was refused with `code`."""

    TYPE: ClassVar[MsgType] = MsgType.NAK
    ack_seq: int
    ack_type: int
    code: int
    detail: str = ""

    def pack(self) -> bytes:
        return _NAK.pack(self.ack_seq, self.ack_type, self.code) + _pack_str(self.detail)

    @classmethod
    def unpack(cls, p: bytes) -> "Nak":
        if len(p) < _NAK.size:
            raise ProtocolError(f"NAK payload is {len(p)} bytes, shorter than {_NAK.size}")
        seq, typ, code = _NAK.unpack_from(p)
        detail, pos = _unpack_str(p, _NAK.size)
        if pos != len(p):
            raise ProtocolError(f"NAK payload has {len(p) - pos} trailing bytes")
        return cls(seq, typ, code, detail)

    def meaning(self) -> str:
        text = error_meaning(self.code)
        return f"{text}: {self.detail}" if self.detail else text


Message = Union[Hello, SetSpeed, StartStream, StopStream, Heartbeat, Info, Status, Samples, Ack, Nak]

MESSAGE_CLASSES: dict[int, type] = {
    cls.TYPE: cls
    for cls in (Hello, SetSpeed, StartStream, StopStream, Heartbeat, Info, Status, Samples, Ack, Nak)
}
"""Type byte -> message class."""

COMMANDS = frozenset({MsgType.HELLO, MsgType.SET_SPEED, MsgType.START_STREAM, MsgType.STOP_STREAM, MsgType.HEARTBEAT})
"""Host-to-rig types: each is answered by exactly one reply (INFO, STATUS, ACK or NAK)."""


def unpack_payload(msg_type: int, payload: bytes) -> Message:
    """Decode a payload of a known type; raises ProtocolError if it is malformed."""
    return MESSAGE_CLASSES[msg_type].unpack(payload)
