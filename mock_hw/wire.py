"""Between the firmware's messages and a link's units, through the one codec (`wire/`):
frames of the link's framing (COBS/CRC) on byte links, the CAN mapping on CAN links. Outgoing frames pass the fault
injector here, after framing, so faults hit what really travels."""
from __future__ import annotations

from abc import ABC, abstractmethod

import can

from wire import COBS_CRC, ByteFraming, CanDecoder, Frame, Message, Samples, encode_can

from .faults import FaultInjector


class Wire(ABC):
    """Encodes outgoing messages (numbering them) and decodes incoming units."""

    def __init__(self) -> None:
        self._tx_seq = 0

    @abstractmethod
    def decode(self, unit) -> list[Frame]:
        """Host frames completed by one received unit (bytes or a CAN frame)."""

    def rejected(self) -> list[tuple[int, int, str]]:
        """(type, seq, counter) of well-framed host frames refused since the last call."""
        return []

    @abstractmethod
    def encode(self, msg: Message, faults: FaultInjector) -> list:
        """The units that carry `msg`, after fault injection."""

    def _next_seq(self) -> int:
        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFFFF
        return seq


class SerialWire(Wire):
    """Byte links: one frame of `framing` (by default COBS/CRC) per message."""

    def __init__(self, framing: ByteFraming = COBS_CRC) -> None:
        super().__init__()
        self.framing = framing
        self.decoder = framing.decoder()

    def decode(self, unit: bytes) -> list[Frame]:
        return self.decoder.feed(unit)

    def rejected(self) -> list[tuple[int, int, str]]:
        out, self.decoder.rejected = self.decoder.rejected, []
        return out

    def encode(self, msg: Message, faults: FaultInjector) -> list[bytes]:
        frame = self.framing.encode(msg, self._next_seq())
        if isinstance(msg, Samples):
            return faults.apply(frame, stream=True, rows=len(msg))
        return faults.apply(frame, stream=False)


class CanWire(Wire):
    """CAN links: the CAN mapping's frames. A frame with a flipped bit fails the bus CRC at every
    receiver; the rig transmits single-shot, so it is lost (counted as corrupted, not dropped)."""

    def __init__(self) -> None:
        super().__init__()
        self.decoder = CanDecoder()

    def decode(self, unit: can.Message) -> list[Frame]:
        if unit.is_remote_frame or unit.is_extended_id:
            self.decoder.unknown_types += 1
            return []
        return self.decoder.feed(unit.arbitration_id, bytes(unit.data))

    def encode(self, msg: Message, faults: FaultInjector) -> list[can.Message]:
        stream = isinstance(msg, Samples)
        out = []
        for can_id, data in encode_can(msg, self._next_seq()):
            for copy in faults.apply(data, stream=stream, rows=1 if stream else 0):
                if copy is data:  # apply returns a new object only when it flipped bits
                    out.append(can.Message(arbitration_id=can_id, is_extended_id=False, data=data))
        return out
