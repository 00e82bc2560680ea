"""The `Rig` interface: the protocol logic every backend shares. A backend only moves frames.

Like python-can's BusABC: the base class does the commands, the reply matching, the heartbeat,
the sample stream and the bookkeeping; `SerialRig` and `CanRig` implement `_send`, `_receive`
and `_close_transport`.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field

from drivers.stream import SampleAssembler, coalesce
from rigcore.batch import SampleBatch
from rigcore.errors import LinkError, RigRefused
from rigcore.events import EventKind, RigEvent
from rigcore.riginfo import RigInfo
from wire import (
    PROTOCOL_VERSION,
    Ack,
    Fault,
    Frame,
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
    fault_names,
)

HEARTBEAT_PERIOD_S = 0.1
"""The rig's watchdog trips after 500 ms without a host frame; the host sends one every 100 ms."""
RETRIES = 3
"""Resends of an unanswered command: on a link losing a fifth of the long INFO replies (1e-3
bit errors per byte) one start in 600 still fails, against one in 25 with a single resend."""


@dataclass
class RigStats:
    """Counters since the rig was opened (a snapshot: `Rig.stats` makes a new one)."""

    rows: int = 0
    """Rows delivered in batches."""
    batches: int = 0
    gaps: int = 0
    lost_rows: int = 0
    duplicate_rows: int = 0
    """Repeated rows dropped."""
    reboots: int = 0
    retries: int = 0
    heartbeats_sent: int = 0
    status_received: int = 0
    stray_replies: int = 0
    """Replies that matched no outstanding command (late ones after a retry)."""
    link: dict[str, int] = field(default_factory=dict)
    """The backend decoder's counters (e.g. frames_ok, crc_errors, cobs_errors, unknown_types)."""


GOOD_COUNTERS = ("frames_ok", "bytes_in", "corrected_bytes")
"""Decoder counters of things that went right (the rest count frames dropped)."""
_END = object()
"""Queued after the last batch of a stream."""
DISPATCH_S = 0.1
"""Rows are handed to `batches()` once this much has gathered (or the link is quiet, or a
reply or a FAULT status follows them): about 10 batches a second, not one per SAMPLES frame,
so that a session spends its time on rows, not on wake-ups (docs/protocol.md, "Backends and
threads")."""
_HURRY = object()
"""Queued to wake a command waiting for its reply once `hurry()` was called."""
HURRY_WAIT_S = 0.2
"""After `hurry()`, the longest wait for any reply (and a command is not sent again)."""
STOP_QUIET_S = 0.25
"""After the rig acknowledges STOP_STREAM, rows still in flight (CAN sends its reply ahead of
queued rows) are taken until none has come for this long."""
STOP_DRAIN_MAX_S = 2.0
"""...but for no longer than this."""


class Rig(ABC):
    """A rig controller behind some link. Thread-safe for one consumer of `batches()`.

    `reply_timeout_s`: how long to wait for each reply; `retries`: how often a command is sent
    again (same seq; every command is idempotent) before LinkError; `heartbeat_period_s`: None
    turns the heartbeat thread off (then the caller must send `heartbeat()` itself)."""

    def __init__(
        self,
        name: str,
        *,
        reply_timeout_s: float = 1.0,
        retries: int = RETRIES,
        heartbeat_period_s: float | None = HEARTBEAT_PERIOD_S,
    ) -> None:
        self.name = name
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self.heartbeat_period_s = heartbeat_period_s
        self.info: RigInfo | None = None
        self.last_status: Status | None = None
        self._fault_flags_seen = 0
        """Fault flags already reported as events since the last INFO (HELLO clears the rig's)."""
        self._hello_answered = False
        self._heard = False
        """Any frame came from the rig on this link."""
        self.events: list[RigEvent] = []
        """Every event so far, in order. Those of the stream (gap, duplicate, reboot) join it when
        `batches()` reaches them: just before the batch that follows them."""
        self._events_taken = 0
        self._stats = RigStats()
        self._seq = 0
        self._send_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._events_lock = threading.Lock()
        self._replies: queue.Queue = queue.Queue()
        self._batches: queue.Queue = queue.Queue()
        self._rows_arrived = threading.Event()
        self._assembler: SampleAssembler | None = None
        self._streaming = False
        self._closing = threading.Event()
        self._hurry = threading.Event()
        self._closed = False
        self._link_error: LinkError | None = None
        self._last_link_counters: dict[str, int] = {}
        self._reader: threading.Thread | None = None
        self._heartbeat: threading.Thread | None = None

    # --- what a backend implements ------------------------------------------------------------

    @abstractmethod
    def _send(self, msg: Message, seq: int) -> None:
        """Put one message on the link; raise LinkError if the link is gone."""

    @abstractmethod
    def _receive(self) -> list[Frame]:
        """Frames received since the last call, waiting at most a few tens of ms for some.

        Raise LinkError when the link is lost (the reader thread then ends)."""

    @abstractmethod
    def _close_transport(self) -> None:
        """Release the port or bus; make a blocked `_receive` return or raise soon."""

    def _link_counters(self) -> dict[str, int]:
        """The decoder's counters (frames_ok and error counts)."""
        return {}

    def _configure(self, info: RigInfo) -> None:
        """Hook: adapt the backend to the rig's properties after identify()."""

    # --- lifecycle ----------------------------------------------------------------------------

    def _start(self) -> None:
        """Backends call this once the link is open: starts the reader thread."""
        self._reader = threading.Thread(target=self._read_loop, name=f"rig-reader {self.name}", daemon=True)
        self._reader.start()

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Command every disc to 0 rad/s, stop the stream, release the link. Idempotent; never raises
        for a link that is already gone (recorded as a close_failed event)."""
        if self._closed:
            return
        self._closed = True
        if not self._heard:  # a rig that never answered is told once, and not waited for long
            self.hurry()
        try:
            for msg in (SetSpeed((0.0, 0.0, 0.0)), StopStream()):
                if self._link_error is not None:
                    break
                try:
                    self._command(msg, Ack)
                except (LinkError, RigRefused) as exc:
                    self._event(EventKind.CLOSE_FAILED, f"{type(msg).__name__}: {exc}")
        finally:
            self._streaming = False
            self._batches.put(_END)
            self._closing.set()
            if self._heartbeat is not None:
                self._heartbeat.join()
            self._close_transport()
            if self._reader is not None:
                self._reader.join()

    # --- commands -----------------------------------------------------------------------------

    def identify(self) -> RigInfo:
        """HELLO -> INFO: what the rig says about itself. Clears the rig's latched faults and
        starts the heartbeat."""
        reply = self._command(Hello(PROTOCOL_VERSION), Info)
        info = reply.rig
        if info.protocol_version != PROTOCOL_VERSION:
            raise RigRefused(
                f"{self.name}: rig speaks protocol version {info.protocol_version}, this host {PROTOCOL_VERSION}"
            )
        self.info = info
        self._assembler = SampleAssembler(info)
        self._configure(info)
        self._start_heartbeat()
        return info

    def set_disc_rates(self, disc_rates_rad_s) -> None:
        """Target signed spin rate of each disc (X, Y, Z), rad/s. A rate beyond the rig's
        `max_rate_rad_s` raises RigRefused before anything is sent."""
        rates = tuple(float(r) for r in disc_rates_rad_s)
        if len(rates) != 3:
            raise RigRefused(f"set_disc_rates needs 3 rates (discs X, Y, Z), got {len(rates)}")
        info = self.info or self.identify()
        for axis, r in zip("XYZ", rates):
            if not math.isfinite(r) or abs(r) > info.max_rate_rad_s:
                raise RigRefused(
                    f"speed {r} rad/s for disc {axis} is beyond the rig's limit of {info.max_rate_rad_s} rad/s"
                )
        self._command(SetSpeed(rates), Ack)

    def start_stream(self) -> None:
        """START_STREAM; `batches()` then yields the rows."""
        if self.info is None:
            self.identify()
        while True:  # what an earlier stream left unread belongs to that stream
            try:
                item = self._batches.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, RigEvent):
                self._log(item)
        self._assembler.new_segment()
        self._streaming = True
        try:
            self._command(StartStream(), Ack)
        except BaseException:
            self._streaming = False
            raise

    def stop_stream(self) -> None:
        """STOP_STREAM; `batches()` ends after the last row the rig sent (the rows that arrive
        until the link has been quiet for STOP_QUIET_S after the rig's ACK)."""
        self._command(StopStream(), Ack)
        deadline = time.monotonic() + STOP_DRAIN_MAX_S
        while self._streaming and not self._hurry.is_set() and time.monotonic() < deadline:
            self._rows_arrived.clear()
            if not self._rows_arrived.wait(STOP_QUIET_S):
                break
        self._end_stream()

    def hurry(self) -> None:
        """Cut short what the caller waits for (a second Ctrl-C): from now on every command is
        sent once and its reply awaited for at most HURRY_WAIT_S, and `stop_stream` does not wait
        for rows still in flight. Safe from any thread."""
        self._hurry.set()
        self._replies.put(_HURRY)
        self._rows_arrived.set()

    def heartbeat(self) -> None:
        """Send one HEARTBEAT (the rig replies STATUS, kept in `last_status`)."""
        self._transmit(Heartbeat())
        self._stats.heartbeats_sent += 1

    # --- the stream ---------------------------------------------------------------------------

    def batches(self, idle_timeout_s: float = 2.0) -> Iterator[SampleBatch]:
        """Sample batches as they arrive, device time unwrapped, repeated rows dropped. Ends when
        the stream stops (stop_stream, close, or a rig fault: see `events`); LinkError when the
        link is lost or no rows come for `idle_timeout_s` while streaming. A gap or reboot is in
        `events` (and `take_events()`) by the time the batch after it is yielded."""
        while True:
            try:
                item = self._batches.get(timeout=idle_timeout_s)
            except queue.Empty:
                if not self._streaming:
                    return
                raise LinkError(f"{self.name}: no samples for {idle_timeout_s} s while streaming") from None
            if item is _END:
                if self._link_error is not None:
                    raise self._link_error
                return
            if isinstance(item, RigEvent):
                self._log(item)
                continue
            yield item

    @property
    def stats(self) -> RigStats:
        """A snapshot of the counters."""
        s = RigStats(**{k: v for k, v in vars(self._stats).items() if k != "link"})
        s.link = self._link_counters()
        return s

    def take_events(self) -> list[RigEvent]:
        """The events recorded since the last call (they stay in `events` too)."""
        with self._events_lock:
            new = self.events[self._events_taken :]
            self._events_taken = len(self.events)
        return new

    # --- internals ----------------------------------------------------------------------------

    def _event(self, kind: EventKind, detail: str, faults: frozenset[str] = frozenset()) -> None:
        self._log(RigEvent(time.time(), kind, detail, faults=faults))

    def _log(self, event: RigEvent) -> None:
        with self._events_lock:
            self.events.append(event)

    def _transmit(self, msg: Message) -> int:
        """Send with the next sequence number; returns it."""
        if self._link_error is not None:
            raise self._link_error
        with self._send_lock:
            seq = self._next_seq()
            self._send(msg, seq)
        return seq

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (seq + 1) & 0xFFFF
        return seq

    def _command(self, msg: Message, reply_type: type):
        """Send a command and wait for its reply (matched by ack_seq); NAK -> RigRefused."""
        with self._command_lock:
            while True:  # replies to earlier commands that timed out are stale now
                try:
                    if self._replies.get_nowait() is not _HURRY:
                        self._stats.stray_replies += 1
                except queue.Empty:
                    break
            with self._send_lock:
                seq = self._next_seq()
            started = time.monotonic()
            for attempt in range(self.retries + 1):
                if self._link_error is not None:
                    raise self._link_error
                if attempt and self._hurry.is_set():
                    raise LinkError(f"{self.name}: no reply to {msg.TYPE.name} within {HURRY_WAIT_S} s "
                                    "(not sent again: the stop is urgent)")
                if attempt:
                    self._stats.retries += 1
                    self._event(EventKind.RETRY, f"{msg.TYPE.name} seq {seq}: no reply within {self.reply_timeout_s} s")
                with self._send_lock:
                    self._send(msg, seq)
                reply = self._await_reply(seq)
                if reply is None:
                    continue
                if isinstance(reply, Nak):
                    raise RigRefused(f"{self.name}: rig refused {msg.TYPE.name}: {reply.meaning()}")
                if not isinstance(reply, reply_type):
                    raise LinkError(f"{self.name}: {msg.TYPE.name} answered with {reply.TYPE.name}")
                return reply
            raise LinkError(f"{self.name}: no reply to {msg.TYPE.name} within {self.reply_timeout_s} s, sent "
                            f"{self.retries + 1} time{'s' if self.retries else ''} ({time.monotonic() - started:.1f} s "
                            "in all): is the rig connected, powered and on this port?")

    def _await_reply(self, seq: int):
        deadline = time.monotonic() + (HURRY_WAIT_S if self._hurry.is_set() else self.reply_timeout_s)
        while (left := deadline - time.monotonic()) > 0:
            try:
                reply = self._replies.get(timeout=left)
            except queue.Empty:
                return None
            if reply is _HURRY:
                deadline = min(deadline, time.monotonic() + HURRY_WAIT_S)
                continue
            if reply is _END:
                raise self._link_error
            if reply.ack_seq == seq:
                return reply
            self._stats.stray_replies += 1
        return None

    def _end_stream(self) -> None:
        if self._streaming:
            self._streaming = False
            self._batches.put(_END)

    def _start_heartbeat(self) -> None:
        if self.heartbeat_period_s is None or self._heartbeat is not None:
            return
        self._heartbeat = threading.Thread(target=self._heartbeat_loop, name=f"rig-heartbeat {self.name}", daemon=True)
        self._heartbeat.start()

    def _heartbeat_loop(self) -> None:
        while not self._closing.wait(self.heartbeat_period_s):
            try:
                self.heartbeat()
            except LinkError:
                return

    def _read_loop(self) -> None:
        held: list[Message] = []
        """SAMPLES received but not handed on yet (at most DISPATCH_S old, see below)."""
        held_since = 0.0
        while not self._closing.is_set():
            started = time.monotonic()
            try:
                frames = self._receive()
            except LinkError as exc:
                if not self._closing.is_set():
                    self._dispatch_all(held)
                    self._link_error = exc  # reported once: the LinkError every caller gets from now on
                    self._replies.put(_END)
                    self._batches.put(_END)
                return
            self._check_link_counters()
            if frames:
                self._heard = True
            for f in frames:
                if isinstance(f.msg, Samples):
                    if not held:
                        held_since = started
                    held.append(f.msg)
                else:
                    if not self._passes_rows(f.msg):  # it keeps its place after the rows before it
                        self._dispatch_all(held)
                    self._dispatch(f.msg)
            if held and (not frames or time.monotonic() - held_since >= DISPATCH_S):
                self._dispatch_all(held)

    @staticmethod
    def _passes_rows(msg: Message) -> bool:
        """A STATUS that does not end the stream (the reply to each heartbeat) may overtake the
        rows held back: it changes nothing they depend on."""
        return isinstance(msg, Status) and msg.state != State.FAULT

    def _dispatch_all(self, msgs: list[Message]) -> None:
        """Dispatch `msgs` (consecutive SAMPLES joined into one) and empty the list."""
        for msg in coalesce(msgs):
            self._dispatch(msg)
        msgs.clear()

    def _dispatch(self, msg: Message) -> None:
        if isinstance(msg, Samples):
            self._on_samples(msg)
        elif isinstance(msg, (Ack, Nak, Info)):
            if isinstance(msg, Info):  # the rig cleared its latched faults before answering
                self._hello_answered, self._fault_flags_seen = True, 0
            self._replies.put(msg)
        elif isinstance(msg, Status):
            self._on_status(msg)
        # host-to-rig messages echoed back by a link are ignored

    def _on_samples(self, msg: Samples) -> None:
        if self._assembler is None or not self._streaming:
            return
        host_time_s = time.time()
        batch, anomalies = self._assembler.push(msg, host_time_s)
        s = self._stats
        for a in anomalies:
            if a.kind == EventKind.GAP:
                s.gaps += 1
                s.lost_rows += a.rows
            elif a.kind == EventKind.DUPLICATE:
                s.duplicate_rows += a.rows
            elif a.kind == EventKind.REBOOT:
                s.reboots += 1
            self._batches.put(RigEvent(host_time_s, a.kind, a.detail, jump=a.jump))  # in its place in the stream
        if batch is not None:
            s.rows += len(batch)
            s.batches += 1
            self._batches.put(batch)
        self._rows_arrived.set()

    def _on_status(self, msg: Status) -> None:
        """Faults new since the last STATUS are events: `watchdog` when the WATCHDOG flag is among
        them, else `fault`; `latched_fault` when the rig reports them before answering this host's
        first HELLO (left from before this link)."""
        self.last_status = msg
        self._stats.status_received += 1
        new_faults = msg.fault_flags & ~self._fault_flags_seen
        self._fault_flags_seen = msg.fault_flags
        if new_faults:
            names = fault_names(new_faults)
            kind = (EventKind.LATCHED_FAULT if not self._hello_answered
                    else EventKind.WATCHDOG if new_faults & Fault.WATCHDOG else EventKind.FAULT)
            self._event(kind, f"{names}: {msg.reason}" if msg.reason else names,
                        frozenset(f.name for f in Fault if new_faults & f))
        if msg.state == State.FAULT and self._streaming:
            self._end_stream()

    def _check_link_counters(self) -> None:
        counters = self._link_counters()
        grown = {k: v - self._last_link_counters.get(k, 0) for k, v in counters.items()
                 if k not in GOOD_COUNTERS and v > self._last_link_counters.get(k, 0)}
        self._last_link_counters = counters
        if grown:
            self._event(EventKind.DECODER_ERROR, ", ".join(f"{k} +{v}" for k, v in sorted(grown.items())))
