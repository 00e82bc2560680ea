"""The emulated rig: firmware + Simulator + pacing + faults on one transport, in one loop.

Real-time mode: the model clock follows the wall clock from start-up; every few ms the rows
that have become due are produced (and sent if streaming). As-fast-as-possible mode: the model
clock stands still unless streaming, and then advances only as fast as the link takes the
rows, so the stream is row for row what `rig sim` writes for the same scene and seed."""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from wire import Heartbeat, Message, Nak, Samples

from .faults import FaultConfig, FaultInjector
from .firmware import WATCHDOG_S, Firmware
from .transports.base import Link, LinkClosed, Transport
from .wire import Wire

STATUS_PERIOD_S = 0.5
"""A STATUS is also sent at this interval while a host that has spoken is connected."""
MAX_WAIT_S = 0.05
"""Longest the loop sleeps, so a stop request is seen promptly."""
FAST_STEP_MESSAGES = 8
"""In as-fast-as-possible mode each step asks the Simulator for this many messages' rows."""


@dataclass(frozen=True)
class EmulatorConfig:
    """How the emulator runs (the scene says what it simulates)."""

    realtime: bool = False
    batch_s: float = 0.005
    """Span of one SAMPLES message; in real time also the pacing period."""
    faults: FaultConfig = field(default_factory=FaultConfig)
    watchdog_s: float = WATCHDOG_S
    """The firmware's watchdog (the rig's 0.5 s unless a test that is not about it wants room)."""


@dataclass
class Event:
    """One thing that happened, for the summary: model and wall time, what, details."""

    t_model_s: float
    t_wall_s: float
    what: str
    detail: dict = field(default_factory=dict)


class Emulator:
    """Serves one host at a time on `transport` until `stop` is set (see `serve`)."""

    def __init__(self, sim, scene, transport: Transport, make_wire: Callable[[], Wire],
                 config: EmulatorConfig = EmulatorConfig(), clock: Callable[[], float] = time.monotonic,
                 on_new_url: Callable[[str], None] = lambda url: None) -> None:
        self.sim = sim
        self.transport = transport
        self.config = config
        self._make_wire = make_wire
        self._clock = clock
        self._on_new_url = on_new_url
        info = sim.rig_info()
        wire_extra = make_wire().info_extra()  # e.g. a CAN FD link's row frames
        if wire_extra:
            info = replace(info, extra={**info.extra, **wire_extra})
        rig = scene.rig
        initial = tuple(float(r) for r in rig.disc_rates_rad_s)
        self.firmware = Firmware(info, sim.set_target_rates, initial,
                                 (0.0, 0.0, 0.0) if rig.start_from_rest else initial, config.watchdog_s)
        seed = config.faults.seed if config.faults.seed is not None else scene.seed
        self.faults = FaultInjector(config.faults, seed)
        odr = info.odr_hz
        self.rows_per_message = max(1, min(Samples.MAX_ROWS, math.ceil(odr * config.batch_s))) if odr > 0 else 1
        self._fast_rows = FAST_STEP_MESSAGES * self.rows_per_message
        self._pending_events = sorted(
            (t, what) for t, what in ((config.faults.stall_at_s, "stall"), (config.faults.reboot_at_s, "reboot"),
                                      (config.faults.disconnect_at_s, "disconnect")) if t is not None)
        self.events: list[Event] = []
        self.rows_sent = 0
        self.rows_overrun = 0
        self.heartbeats = 0
        self.clients = 0
        self.scene_ended = False
        self._t0 = clock()
        self._model_t_s = 0.0
        self._next_tick = self._t0
        self._stall_until: float | None = None
        self._disconnect_due = False
        """The injected disconnect's model time has come: the link ends after this step."""
        self._held: list[Message] = []
        self.link_ended = threading.Event()
        """Set each time a host's link ends (for in-process users that must know; never cleared here)."""
        # the boot event's wall time is the model clock's zero, read next to it (a log line written
        # later, on a busy machine, would make rows look sent before their time)
        self.events.append(Event(0.0, time.time() - (clock() - self._t0), "boot", {"realtime": config.realtime}))

    # --- the loop ------------------------------------------------------------------------------
    def serve(self, stop: threading.Event) -> None:
        """Accept hosts one after another until `stop` is set; then stop the discs."""
        try:
            while not stop.is_set():
                if self.config.realtime:
                    self._advance_realtime(self._clock(), link=None)
                    self._disconnect_due = False  # nobody connected to disconnect
                link = self.transport.accept(MAX_WAIT_S)
                if link is not None:
                    self._session(link, stop)
        finally:
            self.firmware.host_lost()
            self._log("shutdown")

    def _session(self, link: Link, stop: threading.Event) -> None:
        self.clients += 1
        self._log("link up", client=self.clients)
        wire = self._make_wire()
        host_spoke = False
        next_status = math.inf
        reopen = False
        try:
            while not stop.is_set():
                now = self._clock()
                link.wait(self._timeout(now, link, next_status))
                now = self._clock()
                out: list[Message] = []
                for unit in link.receive():
                    for frame in wire.decode(unit):
                        if not host_spoke:
                            host_spoke, next_status = True, now + STATUS_PERIOD_S
                        out += self._handle(frame, now)
                for msg_type, seq, counter in wire.rejected():
                    out.append(self.firmware.rejected(msg_type, seq, counter))
                if self.firmware.check_watchdog(now):
                    self._log("watchdog", reason=self.firmware.reason)
                if now >= next_status:
                    out.append(self.firmware.sent(self.firmware.status()))
                    next_status = now + STATUS_PERIOD_S
                out += self._produce(now, link)
                out += self.firmware.status_if_changed()
                self._transmit(out, link, wire, now)
                if self._disconnect_due:  # what the link has not written by now is lost
                    self._disconnect_due, reopen = False, True
                    break
            if not reopen:
                self._log("stop requested", **self._motion_state())
        except LinkClosed as exc:
            self._log("link closed", cause=str(exc), **self._motion_state())
        finally:
            self.firmware.host_lost()
            self._held.clear()
            self._stall_until = None
            link.discard_output()
            link.close()
            self.link_ended.set()
        if reopen:
            self.transport.reopen(self._on_new_url)

    def _motion_state(self) -> dict:
        """What the host left running, before the emulator's own safe stop."""
        fw = self.firmware
        return {"target_rates_rad_s": [float(r) for r in fw.target_rates_rad_s], "streaming": fw.streaming}

    def _timeout(self, now: float, link: Link, next_status: float) -> float:
        fw = self.firmware
        if self._stall_until is not None:
            return max(0.0, min(self._stall_until - now, MAX_WAIT_S))
        if not self.config.realtime and fw.streaming and link.has_room() and not self.scene_ended:
            return 0.0
        deadlines = [now + MAX_WAIT_S, next_status]
        if self.config.realtime:
            deadlines.append(self._next_tick)
        wd = fw.watchdog_deadline()
        if wd is not None:
            deadlines.append(wd)
        return max(0.0, min(deadlines) - now)

    def _handle(self, frame, now: float) -> list[Message]:
        fw = self.firmware
        if isinstance(frame.msg, Heartbeat):
            self.heartbeats += 1
        else:
            self._log("command", type=type(frame.msg).__name__, seq=frame.seq, **_fields(frame.msg))
        replies = fw.handle(frame, now)
        for r in replies:
            if isinstance(r, Nak):
                self._log("nak", code=int(r.code), detail=r.detail)
        return replies

    # --- producing rows ------------------------------------------------------------------------
    def _produce(self, now: float, link: Link) -> list[Message]:
        if self.config.realtime:
            return self._advance_realtime(now, link)
        fw = self.firmware
        if not fw.streaming or self.scene_ended or self._stall_until is not None or not link.has_room():
            return []
        odr = self.firmware.info.odr_hz
        if self._pending_events and odr > 0 and self._pending_events[0][0] < self.sim.t_s + self._fast_rows / odr:
            t_end = self._pending_events[0][0]  # stop at the event, so what it commands acts from its time
            out = self._rows(self.sim.next_until(t_end).samples, t_end)
        else:
            batch = self.sim.next_block(self._fast_rows).samples
            out = self._rows(batch, float(batch.t_s[-1]) if len(batch) else self.sim.now_s)
        if self.sim.done:
            out += self._scene_end()
        return out

    def _advance_realtime(self, now: float, link: Link | None) -> list[Message]:
        if now < self._next_tick or self.scene_ended:
            return []
        period = self.config.batch_s
        self._next_tick += period * max(1, math.floor((now - self._next_tick) / period) + 1)
        t_model = now - self._t0
        out = self._rows(self.sim.next_until(t_model).samples, t_model)
        if self.sim.done:
            out += self._scene_end()
        if link is not None and out:
            out = self._drop_overrun(out, link)
        return out

    def _rows(self, batch, t_reached_s: float) -> list[Message]:
        """SAMPLES for the rows of `batch`, which takes the model up to t_reached_s, firing the
        injected events due by then between the rows before and after their model times."""
        out: list[Message] = []
        start = 0
        t = batch.t_s
        while self._pending_events and self._pending_events[0][0] <= t_reached_s:
            t_ev, what = self._pending_events[0]
            k = int(np.searchsorted(t, t_ev, side="left"))
            out += self.firmware.samples_for(batch.slice(start, k), self.rows_per_message)
            start = k
            self._pending_events.pop(0)
            self._model_t_s = t_ev
            out += self._fire(what, t_ev)
        out += self.firmware.samples_for(batch.slice(start, len(t)), self.rows_per_message)
        self._model_t_s = max(self._model_t_s, t_reached_s)
        return out

    def _fire(self, what: str, t_s: float) -> list[Message]:
        cfg = self.config.faults
        if what == "stall":
            self._log("stall injected", stall_ms=cfg.stall_ms)
            self.faults.counters.stalls += 1
            self._stall_until = self._clock() + cfg.stall_ms / 1000.0
            return []
        if what == "reboot":
            self._log("reboot injected", reboot_to=cfg.reboot_to)
            self.faults.counters.reboots += 1
            self.firmware.reboot(t_s, resume_stream=cfg.reboot_to == "streaming" and self.firmware.streaming)
            return []
        self._log("disconnect injected", **self._motion_state())
        self.faults.counters.disconnects += 1
        self._disconnect_due = True
        self.firmware.host_lost()  # the rows after this instant are not sent
        return []

    def _scene_end(self) -> list[Message]:
        self.scene_ended = True
        self.firmware.end_of_scene()
        self._log("end of scene")
        return []

    def _drop_overrun(self, out: list[Message], link: Link) -> list[Message]:
        """Real time behind a link that cannot keep up (its queue is full): drop these rows and
        flag TX_OVERRUN, as a rig's transmit buffer overflows."""
        if link.has_room() or self._stall_until is not None:
            return out
        kept = []
        for m in out:
            if isinstance(m, Samples):
                self.rows_overrun += len(m)
                self.firmware.overrun()
            else:
                kept.append(m)
        return kept

    # --- sending -------------------------------------------------------------------------------
    def _transmit(self, out: list[Message], link: Link, wire: Wire, now: float) -> None:
        if self._stall_until is not None:
            if now < self._stall_until:
                self._held += out
                return
            self._stall_until = None
            self._log("stall over")
            out, self._held = self._held + out, []
        units = []
        for msg in out:
            if isinstance(msg, Samples):
                self.rows_sent += len(msg)
            units += wire.encode(msg, self.faults)
        if units:
            link.send(units)

    # --- reporting -----------------------------------------------------------------------------
    def _log(self, what: str, **detail) -> None:
        self.events.append(Event(self._model_t_s, time.time(), what, detail))

    def summary(self) -> dict:
        """What happened: final firmware state, rows, injected faults and the event log."""
        fw = self.firmware
        return {
            "state": fw.state.name,
            "fault_flags": int(fw.fault_flags),
            "reason": fw.reason,
            "target_rates_rad_s": [float(r) for r in fw.target_rates_rad_s],
            "measured_rad_s": [float(r) for r in fw.measured_rad_s],
            "discs_stopped": fw.discs_stopped,
            "model_t_s": self._model_t_s,
            "sample_index": fw.sample_index,
            "rows_sent": self.rows_sent,
            "rows_overrun": self.rows_overrun,
            "heartbeats": self.heartbeats,
            "clients": self.clients,
            "injected": self.faults.counters.to_dict(),
            "events": [e.__dict__ for e in self.events],
        }


def _fields(msg) -> dict:
    if hasattr(msg, "disc_rates_rad_s"):
        return {"disc_rates_rad_s": [float(r) for r in msg.disc_rates_rad_s]}
    if hasattr(msg, "protocol_version"):
        return {"protocol_version": msg.protocol_version}
    return {}
