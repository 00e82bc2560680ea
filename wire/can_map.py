"""The protocol on CAN (1 Mbit/s arbitration, 11-bit ids): commands and status through the DBC
(`rig.dbc`, via cantools); sample rows as four classic 8-byte frames each, or on CAN FD two rows
per 64-byte frame at a 5 Mbit/s data phase (docs/protocol.md, "CAN" and "CAN FD").

Transport-neutral: frames are `(arbitration_id, data)` pairs; both ends use `encode_can` (or a
`CanMapping`, the link's choice of row frames) and `CanDecoder`, which speak the same message
dataclasses as the serial codec and take both kinds of row frames.
"""
from __future__ import annotations

import enum
import functools
import math
import struct
from dataclasses import dataclass
from importlib import resources

import cantools
import numpy as np

from rigcore.errors import ProtocolError

from .framing import Frame
from .messages import (
    N_DISCS,
    ROW_DTYPE,
    Ack,
    Heartbeat,
    Hello,
    Info,
    Message,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
)

CAN_BITRATE = 1_000_000
RATE_LSB_RAD_S = 0.01
"""Rates on CAN (SET_SPEED, STATUS, ROW_TIME) are int16 in units of 0.01 rad/s (+-327.67 rad/s)."""
RATE_MAX_RAD_S = 32767 * RATE_LSB_RAD_S
ENCODER_MAX_CPR = 1 << 16
"""Encoder counts travel as u16 on CAN: a rig on CAN has at most 65536 counts per revolution."""
FAULT_MASK_CAN = 0xFFF
INFO_SEG_DATA = 7
FD_DATA_BITRATE = 5_000_000
"""The data phase of the CAN FD row frames (bit-rate switching; arbitration stays at 1 Mbit/s)."""
FD_FRAME_BYTES = 64
FD_ROWS_PER_FRAME = 2
FD_ROW_BYTES = {1: 32, 2: 64}
"""Data length of a ROWS_FD frame by the rows it carries (CAN FD lengths: 32 holds one row)."""
FD_ROWS_IN = {size: n for n, size in FD_ROW_BYTES.items()}
"""Rows in a ROWS_FD frame by its data length."""


class CanId(enum.IntEnum):
    """Arbitration ids (lower wins arbitration: commands, then replies, then samples)."""

    HELLO = 0x010
    SET_SPEED = 0x011
    START_STREAM = 0x012
    STOP_STREAM = 0x013
    HEARTBEAT = 0x014
    ACK = 0x020
    NAK = 0x021
    STATUS = 0x022
    INFO_SEG = 0x023
    ROW_TIME = 0x100
    DISC_X = 0x101
    DISC_Y = 0x102
    DISC_Z = 0x103
    ROWS_FD = 0x104


ROW_FRAMES = (CanId.ROW_TIME, CanId.DISC_X, CanId.DISC_Y, CanId.DISC_Z)
"""The frames of one sample row, in the order the rig sends them."""
_ID_OF = {int(c): c for c in CanId}
_ROW_BIT = {cid: 1 << i for i, cid in enumerate(ROW_FRAMES)}
"""Each row frame's bit in a pending row's mask (lookups: the decoder sees thousands a second)."""

ROW_TIME_DTYPE = np.dtype([("seq", "<u2"), ("t_us", "<u4"), ("rate", "<i2")])
DISC_DTYPE = np.dtype([("seq", "<u2"), ("accel_counts", "<i4"), ("encoder_counts", "<u2")])
FD_ROW_DTYPE = np.dtype([("t_us", "<u4"), ("accel_counts", "<i4", (3,)), ("encoder_counts", "<u2", (3,)),
                         ("rate", "<i2", (3,))])
"""One row in a ROWS_FD frame (28 bytes): time, readings, encoders and all three disc rates."""
FD_FRAME_DTYPE = np.dtype([("seq", "<u2"), ("rows", FD_ROW_DTYPE, (FD_ROWS_PER_FRAME,)),
                           ("reserved", "V6")])
"""A ROWS_FD frame: the first row's sequence (low 16 bits), two rows, six reserved zero bytes."""
_ROW_TIME = struct.Struct("<HIh")
_DISC = struct.Struct("<HiH")
_INFO_LEN = struct.Struct("<H")

_SIMPLE = {Hello: CanId.HELLO, StartStream: CanId.START_STREAM, StopStream: CanId.STOP_STREAM,
           Heartbeat: CanId.HEARTBEAT}


@functools.lru_cache(maxsize=1)
def load_dbc() -> cantools.database.can.Database:
    """The packaged `rig.dbc`."""
    text = resources.files("wire").joinpath("rig.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc")


def _rate_raw(rates: np.ndarray) -> np.ndarray:
    r = np.nan_to_num(np.asarray(rates, dtype=np.float64), nan=0.0)
    return np.clip(np.rint(r / RATE_LSB_RAD_S), -32768, 32767).astype(np.int16)


def encode_can(msg: Message, seq: int, fd: bool = False) -> list[tuple[int, bytes]]:
    """CAN frames `(arbitration_id, data)` carrying `msg`; commands carry `seq` (mod 2**16).
    Sample rows go as ROWS_FD frames with `fd`, else as four classic frames per row."""
    db = load_dbc()
    seq &= 0xFFFF
    if isinstance(msg, Samples):
        return _encode_rows_fd(msg) if fd else _encode_rows(msg)
    if isinstance(msg, Info):
        payload = msg.pack()
        blob = _INFO_LEN.pack(len(payload)) + payload
        n = -(-len(blob) // INFO_SEG_DATA)
        if n > 256:
            raise ValueError(f"INFO of {len(payload)} bytes needs {n} segments, more than 256")
        blob = blob.ljust(n * INFO_SEG_DATA, b"\x00")
        return [
            (CanId.INFO_SEG, bytes([i]) + blob[i * INFO_SEG_DATA : (i + 1) * INFO_SEG_DATA])
            for i in range(n)
        ]
    if isinstance(msg, SetSpeed):
        if max(abs(r) for r in msg.disc_rates_rad_s) > RATE_MAX_RAD_S:
            raise ValueError(f"SET_SPEED on CAN carries at most +-{RATE_MAX_RAD_S} rad/s")
        sig = {"seq": seq, **{f"rate_{a}_rad_s": float(r) for a, r in zip("xyz", msg.disc_rates_rad_s)}}
        return [(CanId.SET_SPEED, db.encode_message(CanId.SET_SPEED, sig))]
    if type(msg) in _SIMPLE:
        cid = _SIMPLE[type(msg)]
        sig = {"seq": seq} | ({"protocol_version": msg.protocol_version} if isinstance(msg, Hello) else {})
        return [(cid, db.encode_message(cid, sig))]
    if isinstance(msg, Ack):
        return [(CanId.ACK, db.encode_message(CanId.ACK, {"ack_seq": msg.ack_seq, "ack_type": msg.ack_type}))]
    if isinstance(msg, Nak):
        sig = {"ack_seq": msg.ack_seq, "ack_type": msg.ack_type, "code": msg.code}
        return [(CanId.NAK, db.encode_message(CanId.NAK, sig))]
    if isinstance(msg, Status):
        raw = _rate_raw(msg.disc_rate_rad_s) * RATE_LSB_RAD_S
        sig = {"state": int(msg.state), "fault_flags": msg.fault_flags & FAULT_MASK_CAN}
        sig |= {f"rate_{a}_rad_s": float(r) for a, r in zip("xyz", raw)}
        return [(CanId.STATUS, db.encode_message(CanId.STATUS, sig))]
    raise TypeError(f"no CAN mapping for {type(msg).__name__}")


def _encode_rows(msg: Samples) -> list[tuple[int, bytes]]:
    """Four frames per row (ROW_TIME, DISC_X, DISC_Y, DISC_Z), rows in order; vectorised packing."""
    n = len(msg)
    if n == 0:
        return []
    enc = msg.encoder_counts
    if enc.max() >= ENCODER_MAX_CPR:
        raise ValueError(f"encoder counts >= {ENCODER_MAX_CPR} do not fit the CAN mapping")
    seq16 = ((msg.first_seq + np.arange(n, dtype=np.int64)) & 0xFFFF).astype(np.uint16)
    time_rows = np.empty(n, ROW_TIME_DTYPE)
    time_rows["seq"] = seq16
    time_rows["t_us"] = msg.t_us
    time_rows["rate"] = _rate_raw(msg.disc_rate_rad_s[np.arange(n), seq16 % N_DISCS])
    disc_rows = np.empty((n, N_DISCS), DISC_DTYPE)
    disc_rows["seq"] = seq16[:, None]
    disc_rows["accel_counts"] = msg.accel_counts
    disc_rows["encoder_counts"] = enc
    packed = np.concatenate([time_rows.view(np.uint8).reshape(n, 1, 8), disc_rows.view(np.uint8).reshape(n, 3, 8)],
                            axis=1)
    blob = packed.tobytes()
    ids = ROW_FRAMES * n
    return [(ids[i], blob[8 * i : 8 * i + 8]) for i in range(4 * n)]


def _encode_rows_fd(msg: Samples) -> list[tuple[int, bytes]]:
    """Two rows per 64-byte ROWS_FD frame, an odd last row alone in a 32-byte one; vectorised."""
    n = len(msg)
    if n == 0:
        return []
    if msg.encoder_counts.max() >= ENCODER_MAX_CPR:
        raise ValueError(f"encoder counts >= {ENCODER_MAX_CPR} do not fit the CAN mapping")
    n_frames = -(-n // FD_ROWS_PER_FRAME)
    rows = np.zeros(n_frames * FD_ROWS_PER_FRAME, FD_ROW_DTYPE)
    rows["t_us"][:n] = msg.t_us
    rows["accel_counts"][:n] = msg.accel_counts
    rows["encoder_counts"][:n] = msg.encoder_counts
    rows["rate"][:n] = _rate_raw(msg.disc_rate_rad_s)
    frames = np.zeros(n_frames, FD_FRAME_DTYPE)
    frames["seq"] = (msg.first_seq + FD_ROWS_PER_FRAME * np.arange(n_frames, dtype=np.int64)) & 0xFFFF
    frames["rows"] = rows.reshape(n_frames, FD_ROWS_PER_FRAME)
    blob = frames.tobytes()
    out = [(CanId.ROWS_FD, blob[FD_FRAME_BYTES * i : FD_FRAME_BYTES * (i + 1)]) for i in range(n_frames)]
    if n % FD_ROWS_PER_FRAME:
        out[-1] = (CanId.ROWS_FD, out[-1][1][: FD_ROW_BYTES[1]])
    return out


@dataclass(frozen=True)
class CanMapping:
    """How a CAN link carries sample rows (the rest is the same classic frames on both): a
    rig's choice, which it states in its INFO (`extra`: `can_rows`, `can_data_bitrate`) and the
    host checks against its bus."""

    name: str
    fd: bool
    data_bitrate: int | None = None
    """The data phase of the row frames (CAN FD with bit-rate switching); None on classic CAN."""

    def encode(self, msg: Message, seq: int) -> list[tuple[int, bytes]]:
        return encode_can(msg, seq, fd=self.fd)

    def info_extra(self) -> dict:
        """What a rig of this mapping adds to its INFO's `extra` (nothing on classic CAN: a rig
        that says nothing sends classic row frames)."""
        return {"can_rows": "fd", "can_data_bitrate": self.data_bitrate} if self.fd else {}


CAN_CLASSIC = CanMapping("classic", fd=False)
"""Four classic 8-byte frames per row: at most 1000 rows/s at 1 Mbit/s (docs/protocol.md, "Bus load")."""
CAN_FD = CanMapping("fd", fd=True, data_bitrate=FD_DATA_BITRATE)
"""Two rows per 64-byte CAN FD frame, data phase 5 Mbit/s: 4000 rows/s at 34 % bus load."""


def rows_are_fd(info_extra: dict) -> bool:
    """Does a rig whose INFO has this `extra` send its rows as CAN FD frames?"""
    return info_extra.get("can_rows") == "fd"


class CanDecoder:
    """Turns received CAN frames back into messages (`Frame(seq, msg)`); never raises on bad input.

    Commands get `seq` from their payload; rig-to-host messages have no sender sequence on CAN
    (`seq` 0). Sample rows are reassembled by their 16-bit sequence, extended to 32 bits, and
    returned as `Samples` of consecutive complete rows (at most `batch_rows`, or fewer on `flush`).
    A row missing a frame is dropped (`incomplete_rows`): the receiver sees a gap in the sample
    sequence. Rows may arrive interleaved within `window` rows of the newest one."""

    def __init__(self, batch_rows: int = 32, window: int = 4) -> None:
        self.batch_rows = batch_rows
        self.window = window
        self.frames_ok = 0
        self.unknown_types = 0
        self.bad_payloads = 0
        self.incomplete_rows = 0
        self.duplicate_frames = 0
        self._db = load_dbc()
        self._info_segments: list[bytes] | None = None
        """Segments of the INFO being received; None while discarding the rest of a broken one."""
        self._pending: dict[int, list] = {}
        """extended seq -> [t_us, rate_raw, accel (3), encoder (3), parts bit mask]"""
        self._last16: int | None = None
        self._last_ext = 0
        self._next_emit: int | None = None
        self._held_rate = np.full(N_DISCS, math.nan)
        self._ready: list[tuple] = []
        self._ready_first = 0
        self._done: list[Frame] = []

    @property
    def errors(self) -> int:
        return self.unknown_types + self.bad_payloads

    def feed(self, arbitration_id: int, data: bytes | bytearray) -> list[Frame]:
        """Messages completed by this frame (Samples come in batches of `batch_rows`)."""
        cid = _ID_OF.get(arbitration_id)
        if cid is None:
            self.unknown_types += 1
            return []
        try:
            if cid in _ROW_BIT:
                out = self._row_part(cid, bytes(data))
            elif cid == CanId.ROWS_FD:
                out = self._rows_fd(bytes(data))
            else:
                out = self._message(cid, bytes(data))
        except (ProtocolError, ValueError, KeyError, struct.error, cantools.database.DecodeError):
            self.bad_payloads += 1
            return []
        self.frames_ok += 1
        return out

    def flush(self, drop_incomplete: bool = True) -> list[Frame]:
        """The complete rows held back so far, in order; with `drop_incomplete`, rows still missing
        a frame are dropped too (call when the bus has been quiet for longer than a row takes)."""
        self._emit_ready(drop_incomplete=drop_incomplete)
        return self._take_ready()

    def _message(self, cid: CanId, data: bytes) -> list[Frame]:
        if cid == CanId.INFO_SEG:
            return self._info_segment(data)
        msg_def = self._db.get_message_by_frame_id(cid)
        if len(data) != msg_def.length:
            raise ProtocolError(f"{msg_def.name} has {len(data)} bytes, expected {msg_def.length}")
        sig = msg_def.decode(data, decode_choices=False, scaling=True)
        if cid == CanId.HELLO:
            return [Frame(sig["seq"], Hello(sig["protocol_version"]))]
        if cid == CanId.SET_SPEED:
            rates = tuple(float(sig[f"rate_{a}_rad_s"]) for a in "xyz")
            return [Frame(sig["seq"], SetSpeed(rates))]
        if cid in (CanId.START_STREAM, CanId.STOP_STREAM, CanId.HEARTBEAT):
            cls = {CanId.START_STREAM: StartStream, CanId.STOP_STREAM: StopStream, CanId.HEARTBEAT: Heartbeat}[cid]
            return [Frame(sig["seq"], cls())]
        if cid == CanId.ACK:
            return [Frame(0, Ack(sig["ack_seq"], sig["ack_type"]))]
        if cid == CanId.NAK:
            return [Frame(0, Nak(sig["ack_seq"], sig["ack_type"], sig["code"]))]
        # STATUS
        rates = tuple(float(sig[f"rate_{a}_rad_s"]) for a in "xyz")
        flags = int(sig["fault_flags"])
        status = Status(State(sig["state"]), flags, rates)
        nan = np.isnan(self._held_rate)
        self._held_rate[nan] = np.asarray(rates)[nan]
        return [Frame(0, status)]

    def _info_segment(self, data: bytes) -> list[Frame]:
        if len(data) != 1 + INFO_SEG_DATA:
            raise ProtocolError("INFO_SEG is not 8 bytes")
        index = data[0]
        if index == 0:
            self._info_segments = []
        elif self._info_segments is None:
            return []  # the rest of an INFO already lost
        elif index != len(self._info_segments):
            self._info_segments = None
            raise ProtocolError(f"INFO_SEG {index} out of order")
        self._info_segments.append(data[1:])
        blob = b"".join(self._info_segments)
        (size,) = _INFO_LEN.unpack_from(blob)
        if len(blob) < _INFO_LEN.size + size:
            return []
        self._info_segments = None
        return [Frame(0, Info.unpack(blob[_INFO_LEN.size : _INFO_LEN.size + size]))]

    def _extend(self, seq16: int) -> int:
        """32-bit-and-beyond sequence of a 16-bit one, relative to the newest row seen."""
        if self._last16 is None:
            self._last16, self._last_ext = seq16, seq16
            return seq16
        delta = (seq16 - self._last16 + 0x8000) % 0x10000 - 0x8000
        if delta < -self.window:  # far behind the newest row: the rig restarted its counter
            self._restart(seq16)
            return seq16
        ext = self._last_ext + delta
        if delta > 0:
            self._last16, self._last_ext = seq16, ext
        return ext

    def _restart(self, seq16: int) -> None:
        self._emit_ready(drop_incomplete=True)
        self._last16, self._last_ext, self._next_emit = seq16, seq16, None

    def _row_part(self, cid: CanId, data: bytes) -> list[Frame]:
        if len(data) != 8:
            raise ProtocolError(f"{cid.name} has {len(data)} bytes, expected 8")
        seq16 = int.from_bytes(data[:2], "little")
        ext = self._extend(seq16)
        if self._next_emit is not None and ext < self._next_emit:
            self.duplicate_frames += 1
            return []
        row = self._pending.get(ext)
        if row is None:
            row = self._pending[ext] = [0, 0, [0] * N_DISCS, [0] * N_DISCS, 0]
        bit = _ROW_BIT[cid]
        if row[4] & bit:
            self.duplicate_frames += 1
            return []
        row[4] |= bit
        if cid == CanId.ROW_TIME:
            _, row[0], row[1] = _ROW_TIME.unpack(data)
        else:
            k = cid - CanId.DISC_X
            _, row[2][k], row[3][k] = _DISC.unpack(data)
        self._emit_ready()
        return self._take_ready() if len(self._ready) >= self.batch_rows else []

    def _rows_fd(self, data: bytes) -> list[Frame]:
        """A ROWS_FD frame: its rows are complete, so they go out at once (the driver joins
        consecutive ones); a frame repeating rows already given is a duplicate."""
        n = FD_ROWS_IN.get(len(data))
        if n is None:
            raise ProtocolError(f"ROWS_FD has {len(data)} bytes, "
                                f"expected {' or '.join(map(str, FD_ROW_BYTES.values()))}")
        seq16 = int.from_bytes(data[:2], "little")
        ext = self._extend(seq16)
        if self._next_emit is not None and ext < self._next_emit:
            self.duplicate_frames += 1
            return []
        self._extend((seq16 + n - 1) & 0xFFFF)  # the frame's last row is the newest seen
        fd_rows = np.frombuffer(data, FD_ROW_DTYPE, count=n, offset=2)
        rows = np.empty(n, ROW_DTYPE)
        rows["t_us"] = fd_rows["t_us"]
        rows["accel_counts"] = fd_rows["accel_counts"]
        rows["encoder_counts"] = fd_rows["encoder_counts"]
        rows["disc_rate_rad_s"] = fd_rows["rate"] * RATE_LSB_RAD_S
        self._next_emit = ext + n
        return [Frame(0, Samples(ext & 0xFFFFFFFF, rows))]

    def _emit_ready(self, drop_incomplete: bool = False) -> None:
        """Move rows to the ready list in sequence order, dropping incomplete ones out of the window."""
        while self._pending:
            oldest = min(self._pending)
            row = self._pending[oldest]
            complete = row[4] == 0b1111
            if not complete and not drop_incomplete and oldest >= self._last_ext - self.window:
                return
            del self._pending[oldest]
            self._next_emit = oldest + 1
            if not complete:
                self.incomplete_rows += 1
                continue
            if self._ready and oldest != self._ready_first + len(self._ready):
                self._ready_break()
            if not self._ready:
                self._ready_first = oldest
            self._held_rate[(oldest & 0xFFFF) % N_DISCS] = row[1] * RATE_LSB_RAD_S
            self._ready.append((row[0], *row[2], *row[3], *self._held_rate))
            if len(self._ready) >= Samples.MAX_ROWS:
                self._ready_break()

    def _ready_break(self) -> None:
        """Close the current run of consecutive rows into a Samples message."""
        self._done = self._take_ready()

    def _take_ready(self) -> list[Frame]:
        out, self._done = self._done, []
        if self._ready:
            a = np.array(self._ready, dtype=np.float64)
            out.append(
                Frame(0, Samples.build(self._ready_first, a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10]))
            )
            self._ready = []
        return out
