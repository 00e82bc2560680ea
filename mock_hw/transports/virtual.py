"""python-can's in-process `virtual` bus: the emulator is one bus on the channel, the host another
(same process, another thread). A host is connected while another bus exists on the channel."""
from __future__ import annotations

import time

import can

from .base import Link, LinkClosed, Transport
from .can_outbox import CanOutbox

HOST_BACKLOG_FRAMES = 256
"""The virtual bus queues without limit; frames are handed over only while the host has fewer
than this unread, so the model clock runs no faster than the host takes the frames."""

DRAIN_POLL_S = 0.001
"""While output waits for the host to read, the bus is polled at this interval (it has no fd)."""

PEER_POLL_S = 0.005


class VirtualLink(Link):
    """The emulator's bus on the channel, connected while some other bus is on it."""

    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus
        self._rx: list[can.Message] = []
        self._out = CanOutbox()
        self._hosts = self._all_peers()
        """The buses on the channel when this host connected: the link ends when all have left
        (a bus opened later is the next host, not this one)."""

    def _all_peers(self) -> list:
        return [q for q in self._bus.channel if q is not self._bus.queue]

    def _peers(self) -> list:
        return [q for q in self._all_peers() if any(q is h for h in self._hosts)]

    def wait(self, timeout_s: float) -> None:
        if self._out:
            timeout_s = min(timeout_s, DRAIN_POLL_S)
        msg = self._bus.recv(max(timeout_s, 0.0))
        if msg is not None:
            self._rx.append(msg)
        self._flush()

    def receive(self) -> list:
        if not self._peers():
            raise LinkClosed("no host bus on the channel")
        while (msg := self._bus.recv(0)) is not None:
            self._rx.append(msg)
        out, self._rx = self._rx, []
        return out

    def send(self, units: list) -> None:
        self._out.extend(units)
        self._flush()

    def _flush(self) -> None:
        while self._out:
            peers = self._peers()
            if not peers:
                raise LinkClosed("no host bus on the channel")
            if max(q.qsize() for q in peers) >= HOST_BACKLOG_FRAMES:
                return
            self._bus.send(self._out.popleft())

    def has_room(self) -> bool:
        return self._out.has_room()

    def discard_output(self) -> None:
        self._out.clear()

    def close(self) -> None:
        """Forget queued output and anything the departed host sent (it is not the next host's)."""
        self._out.clear()
        self._rx.clear()
        while self._bus.recv(0) is not None:
            pass


class VirtualTransport(Transport):
    """`virtual` (in-process only): `url` is the channel name."""

    def __init__(self, channel: str) -> None:
        self.url = channel
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self._link: VirtualLink | None = None

    def accept(self, timeout_s: float) -> Link | None:
        deadline = time.monotonic() + timeout_s
        while not [q for q in self._bus.channel if q is not self._bus.queue]:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            time.sleep(min(left, PEER_POLL_S))
        self._link = VirtualLink(self._bus)
        return self._link

    def reopen(self, on_new_url) -> None:
        """A virtual bus cannot close the host's end: the emulator leaves the channel and joins it
        again, so the host sees silence, not an error."""
        self._bus.shutdown()
        self._bus = can.Bus(interface="virtual", channel=self.url, receive_own_messages=False)

    def close(self) -> None:
        self._bus.shutdown()
