"""`Rig` over any pyserial URL: a device or pty path, `socket://host:port`, `rfc2217://...`."""
from __future__ import annotations

import serial

from drivers.base import DISPATCH_S, Rig
from rigcore.errors import LinkError
from wire import COBS_CRC, ByteFraming, Frame, Message

READ_TIMEOUT_S = 0.05
"""Longest a read blocks (bounds the reader thread's shutdown where cancel_read is missing)."""
GATHER_S = DISPATCH_S
"""While streaming, the reader waits this long before each read that follows one that took
less than PTY_READ_BYTES: the rows of GATHER_S in a wake-up or two instead of one per SAMPLES
frame; a faster link is read without pauses."""
READ_CHUNK = 1 << 16
PTY_READ_BYTES = 4095
"""What a pty hands out per read at most (its line discipline's buffer; the rest waits in the
kernel, about 16 KiB more): a read that took this much may have left more behind."""


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class SerialRig(Rig):
    """The protocol's frames (`framing`, by default COBS_CRC) over a pyserial port
    (`serial.serial_for_url`).

    Ports are opened exclusively; the baud rate matters only for real UARTs. The reader thread
    reads whatever is waiting (`read(in_waiting or 1)`, gathering up to 64 KiB while more is
    waiting); for URL ports (sockets), whose `in_waiting` only says whether anything is there,
    it waits for one byte and then takes what has arrived, up to 64 KiB. While streaming it
    waits GATHER_S (100 ms) before a read unless the last one took PTY_READ_BYTES or more."""

    def __init__(self, url: str, *, baudrate: int = 2_000_000, framing: ByteFraming = COBS_CRC, **rig_kwargs) -> None:
        super().__init__(url, **rig_kwargs)
        self._framing = framing
        self._decoder = framing.decoder()
        self._chunked = "://" in url
        self._last_read_full = False
        try:
            self._port = serial.serial_for_url(
                url, baudrate=baudrate, timeout=READ_TIMEOUT_S, write_timeout=1.0, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"{url}: cannot open: {one_line(exc)}") from None
        try:
            self._port.reset_input_buffer()
            self._port.write(framing.resync)  # ends any partial frame in the rig's decoder
        except (serial.SerialException, OSError) as exc:
            self._port.close()
            raise LinkError(f"{url}: cannot use the port: {one_line(exc)}") from None
        self._start()

    def _send(self, msg: Message, seq: int) -> None:
        try:
            self._port.write(self._framing.encode(msg, seq))
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            raise LinkError(f"{self.name}: write failed: {one_line(exc)}") from None

    def _receive(self) -> list[Frame]:
        try:
            if self._streaming and not self._last_read_full:
                # rows come steadily: one wake-up per GATHER_S takes them all, instead of one
                # per SAMPLES frame (a reply waits at most that long)
                self._closing.wait(GATHER_S)
            if self._chunked:
                # a URL port's read(n) waits for all n bytes: wait for one, then take what is there
                data = self._port.read(1)
                if data:
                    self._port.timeout = 0
                    try:
                        data += self._port.read(READ_CHUNK)
                    finally:
                        self._port.timeout = READ_TIMEOUT_S
            else:
                data = self._port.read(self._port.in_waiting or 1)
                while len(data) < READ_CHUNK and (waiting := self._port.in_waiting):
                    data += self._port.read(waiting)  # a pty hands out ~4 KiB a read: gather
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # pyserial raises TypeError/AttributeError when the port is closed under a read
            raise LinkError(f"{self.name}: link lost: {one_line(exc)}") from None
        self._last_read_full = len(data) >= PTY_READ_BYTES  # more may be waiting: read on at once
        return self._decoder.feed(data) if data else []

    def _close_transport(self) -> None:
        try:
            if hasattr(self._port, "cancel_read"):
                self._port.cancel_read()
        except (serial.SerialException, OSError):
            pass
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        self._port.close()

    def _link_counters(self) -> dict[str, int]:
        return self._decoder.counters()
