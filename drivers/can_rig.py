"""`Rig` over any python-can interface (`virtual`, `slcan`, `socketcan`, ...), classic CAN or
CAN FD: the rig's INFO says how it sends rows, the bus must be opened to match (`fd=True`, or a
data bit rate: docs/protocol.md, "CAN FD")."""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

import can

from drivers.base import RETRIES, Rig
from drivers.serial_rig import one_line
from drivers.slcan import SlcanBus
from rigcore.errors import LinkError, RigRefused
from rigcore.riginfo import RigInfo
from wire import CAN_BITRATE, CanDecoder, Frame, Message, encode_can
from wire.can_map import RATE_MAX_RAD_S, rows_are_fd

RECV_TIMEOUT_S = 0.02
"""A bus quiet for this long hands over the complete rows held for reassembly."""
STALE_ROW_S = 0.5
"""A bus quiet for this long also drops rows still missing a frame (a loaded host may pause
between a row's frames for longer than RECV_TIMEOUT_S: those rows must survive)."""
MAX_DRAIN = 4096
RIG_TO_HOST_FILTERS = [
    {"can_id": 0x020, "can_mask": 0x7FC, "extended": False},  # ACK, NAK, STATUS, INFO_SEG
    {"can_id": 0x100, "can_mask": 0x7F8, "extended": False},  # ROW_TIME, DISC_X/Y/Z, ROWS_FD
]
FD_PROTOCOLS = (can.CanProtocol.CAN_FD, can.CanProtocol.CAN_FD_NON_ISO)


class CanRig(Rig):
    """The protocol's CAN mapping over `can.Bus(interface=..., channel=..., bitrate=...)`.

    Extra keyword arguments go to `can.Bus` (e.g. `sleep_after_open=0` for slcan, whose default
    waits 2 s after opening; `fd=True` and the interface's data-phase settings for a rig that
    sends CAN FD rows). Only the rig-to-host ids are received (bus filters).
    `frame_listener` (e.g. a python-can writer's `on_message_received`) is called with every
    frame sent (`is_rx=False`) and received, from the threads that move them, one at a time."""

    def __init__(
        self,
        interface: str,
        channel: str,
        *,
        bitrate: int = CAN_BITRATE,
        reply_timeout_s: float = 1.0,
        retries: int = RETRIES,
        heartbeat_period_s: float | None = 0.1,
        frame_listener: Callable[[can.Message], None] | None = None,
        **bus_kwargs,
    ) -> None:
        super().__init__(
            f"can:{interface}:{channel}",
            reply_timeout_s=reply_timeout_s,
            retries=retries,
            heartbeat_period_s=heartbeat_period_s,
        )
        self._decoder = CanDecoder()
        self._quiet_s = 0.0
        self._frame_listener = frame_listener
        self._listener_lock = threading.Lock()
        try:
            if interface == "slcan":  # python-can's, reading all that waits (drivers/slcan.py)
                self._bus = SlcanBus(channel, bitrate=bitrate, can_filters=RIG_TO_HOST_FILTERS, **bus_kwargs)
            else:
                self._bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate,
                                    can_filters=RIG_TO_HOST_FILTERS, **bus_kwargs)
        except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
            raise LinkError(f"{self.name}: cannot open: {one_line(exc)}") from None
        self.fd = bus_kwargs.get("fd") is True or self._bus.protocol in FD_PROTOCOLS
        """The bus takes CAN FD frames (opened with fd=True, or its interface says so)."""
        self._start()

    def _configure(self, info: RigInfo) -> None:
        """About 10 ms of rows per batch, as on the serial link; a rig that sends CAN FD rows
        needs a bus opened for CAN FD (LinkError saying how, not a silent stream)."""
        if rows_are_fd(info.extra) and not self.fd:
            rate = info.extra.get("can_data_bitrate")
            phase = f" (data phase {rate / 1e6:g} Mbit/s)" if isinstance(rate, (int, float)) else ""
            raise LinkError(
                f"{self.name}: the rig sends its rows as CAN FD frames{phase} but the bus is open for classic "
                f"CAN: open it for CAN FD (fd=true in the link's query, e.g. can:socketcan:can0?fd=true; slcan: "
                f"data_bitrate=5000000; docs/protocol.md, \"CAN FD on real adapters\")")
        self._decoder.batch_rows = max(1, min(1024, math.ceil(info.odr_hz / 100)))

    def set_disc_rates(self, disc_rates_rad_s) -> None:
        """As `Rig.set_disc_rates`, also refusing rates the CAN mapping cannot carry (+-327.67 rad/s)."""
        rates = tuple(float(r) for r in disc_rates_rad_s)
        if any(abs(r) > RATE_MAX_RAD_S for r in rates if math.isfinite(r)):
            raise RigRefused(f"{self.name}: CAN carries at most +-{RATE_MAX_RAD_S} rad/s per disc")
        super().set_disc_rates(rates)

    def _send(self, msg: Message, seq: int) -> None:
        try:
            for cid, data in encode_can(msg, seq):
                frame = can.Message(arbitration_id=cid, data=data, is_extended_id=False, is_rx=False)
                self._bus.send(frame, timeout=0.2)
                if self._frame_listener is not None:
                    frame.timestamp = time.time()
                    self._listen(frame)
        except (can.CanError, OSError) as exc:
            raise LinkError(f"{self.name}: send failed: {one_line(exc)}") from None

    def _receive(self) -> list[Frame]:
        try:
            msg = self._bus.recv(timeout=RECV_TIMEOUT_S)
            if msg is None:
                self._quiet_s += RECV_TIMEOUT_S
                return self._decoder.flush(drop_incomplete=self._quiet_s >= STALE_ROW_S)
            self._quiet_s = 0.0
            out: list[Frame] = []
            drained = 0
            while msg is not None:  # every frame received is fed, then at most MAX_DRAIN per call
                if self._frame_listener is not None:
                    self._listen(msg)
                if not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id):
                    out += self._decoder.feed(msg.arbitration_id, msg.data)
                drained += 1
                msg = self._bus.recv(timeout=0) if drained < MAX_DRAIN else None
            return out
        except (can.CanError, OSError, ValueError, AttributeError) as exc:
            raise LinkError(f"{self.name}: link lost: {one_line(exc)}") from None

    def _listen(self, frame: can.Message) -> None:
        with self._listener_lock:
            self._frame_listener(frame)

    def _close_transport(self) -> None:
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        self._bus.shutdown()

    def _link_counters(self) -> dict[str, int]:
        d = self._decoder
        return {
            "frames_ok": d.frames_ok,
            "unknown_types": d.unknown_types,
            "bad_payloads": d.bad_payloads,
            "incomplete_rows": d.incomplete_rows,
            "duplicate_frames": d.duplicate_frames,
        }
