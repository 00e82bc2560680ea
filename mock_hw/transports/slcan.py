"""An slcan (LAWICEL ASCII) CAN adapter on a pseudo-terminal, so that python-can's own `slcan`
interface is the client. The adapter answers its ASCII commands itself; CAN frames pass between
the host and the rig's CAN controller while the channel is open. CAN FD frames (the CANable 2.0
firmware's dialect: `Y2`/`Y5` data bit rate, `b`/`d` frame lines) pass only once a data bit
rate is set: without one the adapter is a classic node, deaf to FD frames."""
from __future__ import annotations

import time
from typing import Callable

import can

from wire.bus_load import frame_time_s
from wire.can_map import CAN_BITRATE

from .base import FdByteLink, Link, Transport
from .can_outbox import CanOutbox
from .pty import PtyTransport

BUS_SLACK_S = 0.02
"""Bus time that may go unused and still be made up (a late wake-up sends what the bus would
have carried meanwhile): about what a CAN controller's transmit queue holds."""
RAW_QUEUE_BYTES = 2048
"""Frames move from the CAN outbox to the serial side only while less than this is queued
there, so that the outbox's priority order still matters."""

BITRATE_CODES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
                 "5": 250_000, "6": 500_000, "7": 750_000, "8": 1_000_000, "9": 83_300}
"""`S<n>` bitrate commands (python-can's table)."""

DATA_BITRATE_CODES = {"2": 2_000_000, "5": 5_000_000}
"""`Y<n>` data bit rate commands of the CANable 2.0 slcan firmware (python-can's table)."""
FD_DLC = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 7: 7, 8: 8, 12: 9, 16: 10, 20: 11, 24: 12, 32: 13, 48: 14, 64: 15}
"""CAN FD data length -> DLC code."""

OK = b"\r"
ERROR = b"\a"
VERSION_REPLY = b"V1013\r"
SERIAL_REPLY = b"NRIG1\r"


def frame_to_ascii(msg: can.Message) -> bytes:
    """One CAN frame as the adapter reports it to the host (t/T/r/R lines; b/B, or d/D without
    bit-rate switching, for CAN FD)."""
    if msg.is_fd:
        kind = ("B" if msg.bitrate_switch else "D") if msg.is_extended_id else ("b" if msg.bitrate_switch else "d")
        head = f"{kind}{msg.arbitration_id:08X}" if msg.is_extended_id else f"{kind}{msg.arbitration_id:03X}"
        return f"{head}{FD_DLC[len(msg.data)]:X}{bytes(msg.data).hex().upper()}\r".encode()
    if msg.is_remote_frame:
        head = f"R{msg.arbitration_id:08X}" if msg.is_extended_id else f"r{msg.arbitration_id:03X}"
        return f"{head}{msg.dlc:d}\r".encode()
    head = f"T{msg.arbitration_id:08X}" if msg.is_extended_id else f"t{msg.arbitration_id:03X}"
    return f"{head}{msg.dlc:d}{bytes(msg.data).hex().upper()}\r".encode()


def ascii_to_frame(line: str) -> can.Message | None:
    """A t/T/r/R command from the host as a frame, or None if malformed."""
    kind = line[:1]
    id_len = 8 if kind in "TR" else 3
    try:
        can_id = int(line[1:1 + id_len], 16)
        dlc = int(line[1 + id_len])
        if not 0 <= dlc <= 8 or len(line[1 + id_len:1 + id_len + 1]) != 1:
            return None
        remote = kind in "rR"
        data_hex = line[2 + id_len:]
        if remote:
            if data_hex:
                return None
            data = b""
        else:
            data = bytes.fromhex(data_hex)
            if len(data) != dlc:
                return None
    except (ValueError, IndexError):
        return None
    if can_id >= (1 << 29 if id_len == 8 else 1 << 11):
        return None
    return can.Message(arbitration_id=can_id, is_extended_id=id_len == 8, is_remote_frame=remote,
                       dlc=dlc, data=data)


class SlcanLink(Link):
    """One host on the adapter: parses its command lines, answers them, and carries CAN frames."""

    def __init__(self, raw: FdByteLink) -> None:
        self._raw = raw
        self._line = bytearray()
        self.channel_open = False
        self.listen_only = False
        self.bitrate: int | None = None
        self.data_bitrate: int | None = None
        """Set by `Y<n>`: the adapter then takes part in CAN FD traffic."""
        self._frames = CanOutbox()
        self._bus_free_s = 0.0
        """When the bus is free for the next frame (monotonic): frames leave no faster than the
        bit rate carries them, so a rig that offers more than its bus carries overruns."""

    def wait(self, timeout_s: float) -> None:
        self._pump()  # so the serial side watches for room while frames wait
        self._raw.wait(timeout_s)
        self._pump()

    def _pump(self) -> None:
        """Move frames to the serial side, as ASCII lines, as the bus carries them (each holds it
        for its bit time), until the pty has some queued that it does not take now (then the link
        waits for room), the bus is busy, or no frames are left."""
        now = time.monotonic()
        while self._frames and self._raw.queued_bytes() < RAW_QUEUE_BYTES and self._bus_free_s <= now:
            lines, size = [], self._raw.queued_bytes()
            while self._frames and size < RAW_QUEUE_BYTES and self._bus_free_s <= now:
                msg = self._frames.popleft()
                frame_s = frame_time_s(bytes(msg.data), msg.is_fd, self.data_bitrate, stuffed=False,
                                      nominal_bitrate=self.bitrate or CAN_BITRATE)
                self._bus_free_s = max(self._bus_free_s, now - BUS_SLACK_S) + frame_s
                line = frame_to_ascii(msg)
                lines.append(line)
                size += len(line)
            self._raw.send(lines)

    def receive(self) -> list:
        frames: list[can.Message] = []
        replies: list[bytes] = []
        for chunk in self._raw.receive():
            for b in chunk:
                if b == 0x0D:
                    self._command(self._line.decode("ascii", "replace"), frames, replies)
                    self._line.clear()
                elif b != 0x0A:
                    self._line.append(b)
        if replies:
            self._raw.send(replies)
        return frames

    def _command(self, line: str, frames: list, replies: list) -> None:
        """Answer one command line; frames the host transmits go to `frames`."""
        cmd = line[:1]
        if cmd == "":
            replies.append(OK)
        elif cmd in "tTrR":
            msg = ascii_to_frame(line)
            if msg is None or not self.channel_open or self.listen_only:
                replies.append(ERROR)
            else:
                frames.append(msg)
                replies.append(b"Z\r" if msg.is_extended_id else b"z\r")
        elif cmd in "SY":  # bit rate, data bit rate (CAN FD): only while closed
            rate = (BITRATE_CODES if cmd == "S" else DATA_BITRATE_CODES).get(line[1:])
            if rate is None or self.channel_open:
                replies.append(ERROR)
            else:
                setattr(self, "bitrate" if cmd == "S" else "data_bitrate", rate)
                replies.append(OK)
        elif cmd in "OL":
            if self.channel_open:
                replies.append(ERROR)
            else:
                self.channel_open, self.listen_only = True, cmd == "L"
                replies.append(OK)
        elif cmd == "C":
            self.channel_open = False
            self._frames.clear()
            replies.append(OK)
        elif cmd == "V":
            replies.append(VERSION_REPLY)
        elif cmd == "N":
            replies.append(SERIAL_REPLY)
        elif cmd == "F":
            replies.append(b"F00\r")
        elif cmd in "sZMmXW":  # bit timing registers, timestamps, acceptance filters: accepted
            replies.append(OK)
        else:
            replies.append(ERROR)

    def send(self, units: list) -> None:
        if self.channel_open:  # a closed adapter is off the bus: the rig's frames go nowhere
            self._frames.extend(units if self.data_bitrate else [u for u in units if not u.is_fd])
            self._pump()

    def has_room(self) -> bool:
        return self._frames.has_room()

    def discard_output(self) -> None:
        self._frames.clear()
        self._raw.discard_output()

    def close(self) -> None:
        self._raw.close()


class SlcanPtyTransport(Transport):
    """`--slcan-pty`: the adapter on a pty; `url` is the pty path for `can.Bus(interface="slcan",
    channel=url, sleep_after_open=0)`."""

    def __init__(self) -> None:
        self._pty = PtyTransport()
        self.url = self._pty.url

    def accept(self, timeout_s: float) -> Link | None:
        raw = self._pty.accept(timeout_s)
        return None if raw is None else SlcanLink(raw)

    def reopen(self, on_new_url: Callable[[str], None]) -> None:
        self._pty.reopen(on_new_url)
        self.url = self._pty.url

    def close(self) -> None:
        self._pty.close()
