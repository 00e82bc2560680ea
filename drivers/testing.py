"""Scripted rig peers for protocol conformance tests, in the spirit of pymeasure's
`expected_protocol`: the driver talks to a peer that expects an exact sequence of commands and
answers each with scripted replies. `check()` fails if anything unexpected was sent or any
exchange is left unconsumed.

    script = [(Hello(), [info_reply(rig)]), (SetSpeed((1.0, 0.0, 0.0)), [ack()])]
    with PtyPeer(script) as peer, SerialRig(peer.path, heartbeat_period_s=None) as rig:
        ...
    peer.check()
"""
from __future__ import annotations

import os
import select
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from rigcore.riginfo import RigInfo
from wire import (
    Ack,
    CanDecoder,
    Frame,
    FrameDecoder,
    Heartbeat,
    Info,
    Message,
    Nak,
    encode,
    encode_can,
)

Reply = Message | Callable[[Frame], Message]
"""A reply, or a function of the received frame making one (to echo its seq and type)."""


def ack() -> Callable[[Frame], Message]:
    return lambda f: Ack(f.seq, int(f.msg.TYPE))


def nak(code: int, detail: str = "") -> Callable[[Frame], Message]:
    return lambda f: Nak(f.seq, int(f.msg.TYPE), int(code), detail)


def info_reply(rig: RigInfo) -> Callable[[Frame], Message]:
    return lambda f: Info(f.seq, rig)


@dataclass
class ScriptedPeer:
    """Transport-neutral script checker: `handle(frame)` returns the replies to send."""

    script: list[tuple[Message, list[Reply]]]
    answer_heartbeats: Callable[[Frame], Message] | None = None
    """None: heartbeats are counted and not answered; else the reply (e.g. a STATUS)."""
    received: list[Frame] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    heartbeats: int = 0
    _done: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _changed: threading.Condition = field(init=False)

    def __post_init__(self) -> None:
        self._changed = threading.Condition(self._lock)

    def handle(self, frame: Frame) -> list[Message]:
        with self._changed:
            self.received.append(frame)
            try:
                if isinstance(frame.msg, Heartbeat):
                    self.heartbeats += 1
                    return [self.answer_heartbeats(frame)] if self.answer_heartbeats else []
                if self._done >= len(self.script):
                    self.unexpected.append(f"after the script: {frame.msg!r}")
                    return []
                expected, replies = self.script[self._done]
                if frame.msg != expected:
                    self.unexpected.append(f"exchange {self._done}: expected {expected!r}, got {frame.msg!r}")
                    return []
                self._done += 1
                return [r(frame) if callable(r) else r for r in replies]
            finally:
                self._changed.notify_all()

    def wait_for(self, predicate: Callable[["ScriptedPeer"], bool], timeout_s: float = 5.0) -> bool:
        """Block until `predicate(self)` holds (checked whenever a frame arrives)."""
        with self._changed:
            return self._changed.wait_for(lambda: predicate(self), timeout_s)

    @property
    def remaining(self) -> list[Message]:
        return [sent for sent, _ in self.script[self._done :]]

    def check(self) -> None:
        problems = list(self.unexpected)
        if self.remaining:
            problems.append(f"unconsumed: {self.remaining!r}")
        if problems:
            raise AssertionError("protocol script failed: " + "; ".join(problems))


class _PeerThread:
    """Runs a ScriptedPeer on some link in a thread; `send(msg)` pushes unprompted messages."""

    def __init__(self, script, answer_heartbeats=None) -> None:
        self.peer = ScriptedPeer(list(script), answer_heartbeats)
        self._seq = 0
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def check(self) -> None:
        self.peer.check()

    def send(self, msg: Message) -> None:
        with self._send_lock:
            self._write(msg, self._seq)
            self._seq = (self._seq + 1) & 0xFFFF

    def _reply(self, frames: list[Frame]) -> None:
        for f in frames:
            for r in self.peer.handle(f):
                self.send(r)


class PtyPeer(_PeerThread):
    """A scripted rig behind a pseudo-terminal: open `path` with pyserial."""

    def __init__(self, script, answer_heartbeats=None) -> None:
        super().__init__(script, answer_heartbeats)
        self._master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)
        self.decoder = FrameDecoder()
        self._wake_r, self._wake_w = os.pipe()
        self._thread.start()

    def _write(self, msg: Message, seq: int) -> None:
        os.write(self._master, encode(msg, seq))

    def write_raw(self, data: bytes) -> None:
        with self._send_lock:
            os.write(self._master, data)

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master, self._wake_r], [], [])
            if self._master not in ready:
                continue
            try:
                data = os.read(self._master, 65536)
            except OSError:
                return
            self._reply(self.decoder.feed(data))

    def hang_up(self) -> None:
        """Close the master side: the host's reader sees the link go at once."""
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join()
        os.close(self._master)
        self._master = -1

    def close(self) -> None:
        if self._master >= 0:
            self.hang_up()
        os.close(self._slave)
        os.close(self._wake_r)
        os.close(self._wake_w)


class CanPeer(_PeerThread):
    """A scripted rig on a python-can `virtual` channel (same process only)."""

    def __init__(self, script, channel: str, answer_heartbeats=None) -> None:
        super().__init__(script, answer_heartbeats)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.decoder = CanDecoder()
        self._thread.start()

    def _write(self, msg: Message, seq: int) -> None:
        for cid, data in encode_can(msg, seq):
            self.bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))

    def write_frame(self, cid: int, data: bytes) -> None:
        """One raw frame (CAN FD with bit-rate switching when longer than 8 bytes)."""
        fd = len(data) > 8
        with self._send_lock:
            self.bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd))

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.02)
            if msg is not None:
                self._reply(self.decoder.feed(msg.arbitration_id, msg.data))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()
