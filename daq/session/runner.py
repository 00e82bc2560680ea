"""One acquisition session: open and identify the rig, command the speeds, record from the
first row on, count the recording from the moment every disc is at speed, reverse the discs
periodically if asked, reconnect after a lost link if allowed, and on every way out stop the
discs and close the file (docs/acquisition.md)."""
from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from daq.logfiles import check_output
from drivers import GOOD_COUNTERS, Rig, open_rig
from rigcore.batch import SampleBatch
from rigcore.errors import LinkError, RigRefused, UserError
from rigcore.events import EventKind, RigEvent
from wire.links import byte_framing

from .book import StreamBook
from .canlog import CanFrameLog
from .display import Status, StatusDisplay, format_estimate
from .live_estimates import warm_up
from .loss import NOT_LOSSES, Loss
from .options import SessionError, SessionSettings
from .recorder import Recorder
from .signals import StopRequest

RECONNECT_FIRST_DELAY_S = 0.1
RECONNECT_MAX_DELAY_S = 2.0
"""Reconnection attempts back off from the first delay, doubling up to the longest."""

EXIT_COMPLETED, EXIT_ENDED_EARLY, EXIT_LOSS = 0, 1, 3
"""The exit statuses of a session that ran (docs/acquisition.md, "Exit statuses"); a user
mistake is 2 (the `rig` command), a signal 128 + its number."""


class SpinUpTimeout(UserError):
    """The discs did not reach their speeds in time (the discs are stopped, nothing is kept)."""


class Observer(Protocol):
    """Something that follows a session live (the live plot); called on the session's thread
    with every batch and the latest estimates of each method."""

    def batch(self, batch: SampleBatch, estimates: dict) -> None: ...


@dataclass(frozen=True)
class Outcome:
    """How a session ended."""

    status: str
    """'completed', 'interrupted', 'link_lost', 'rig_fault' or 'disk_full'."""
    reason: str
    exit_code: int
    samples: int
    recorded_s: float
    gaps: int
    lost_rows: int
    path: Path
    loss: Loss | None = None
    max_loss: float = 0.0
    notices: tuple[str, ...] = ()
    """The live estimators' one-line messages about the run (e.g. why there is no rate)."""

    def summary(self) -> str:
        return (f"{self.path}: {self.samples} samples, {self.recorded_s:.2f} s at speed, {self.gaps} gaps "
                f"({self.lost_rows} samples lost); {self.status}: {self.reason}")

    def loss_line(self) -> str | None:
        """What was lost and why, if more than --max-loss was."""
        if self.loss is None or not self.loss.exceeds(self.max_loss):
            return None
        return self.loss.line(self.path, self.max_loss)


def check_writable(path: Path, option: str, overwrite: bool) -> None:
    """Refuse an output path before the rig is touched: existing without --overwrite, being
    written by another writer, not a regular file, or in a folder that does not exist or cannot
    be written."""
    try:
        check_output(path, overwrite)
    except UserError as exc:
        raise SessionError(f"{option} {exc}") from None
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise SessionError(f"{option} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise SessionError(f"{option} {path}: cannot write in folder {folder}")


def _rates(values) -> list[float]:
    return [float(v) for v in values]


class Session:
    """Runs `settings` once (`run`); `stop` ends it early (signals), `display` shows it."""

    def __init__(self, settings: SessionSettings, *, display: StatusDisplay, stop: StopRequest,
                 observers: tuple[Observer, ...] = ()) -> None:
        self.s = settings
        self.display = display
        self.stop = stop
        self.observers = observers
        self.book = StreamBook(settings.tolerance)
        self._disc_rates_rad_s = np.array(settings.disc_rates_rad_s, dtype=np.float64)
        self._next_reversal_s = settings.reversal_period_s or math.inf
        self._can_log: CanFrameLog | None = None
        self._recorder: Recorder | None = None
        self._rig: Rig | None = None
        self._info = None
        """What the rig said in the first identify(): a reconnection must find the same rig."""
        self._t0 = time.monotonic()
        self._last_samples = 0
        self._last_tick = self._t0
        self._phase = "spin-up"
        self._last_rates: tuple[float, float, float] | None = None
        self._decoder_drops: dict[str, int] = {}
        """Frames dropped by the decoders of every link of the session, by counter."""
        self._overrun_reported = False
        self._watchdog_stopped = False
        """The driver reported a watchdog stop on the current link (since the last identify)."""
        stop.on_urgent(self._hurry)

    def _hurry(self) -> None:
        """A second signal: the rig's waits are cut short (called from the signal watcher)."""
        rig = self._rig
        if rig is not None:
            rig.hurry()

    # --- the whole session ----------------------------------------------------------------
    def run(self) -> Outcome:
        s = self.s
        check_writable(s.output, "-o", s.overwrite)
        cal = None
        if s.calibration is not None:  # imports the estimator package (numba) only when needed
            from daq.calfile import calibration_json, read_calibration
            from estimator.calibration import check_rig

            cal = read_calibration(s.calibration)
        if s.methods:
            warm_up(s.methods, s.estimator_params)
        if s.can_log is not None:
            check_writable(s.can_log, "--can-log", s.overwrite)
            self._can_log = CanFrameLog(s.can_log, overwrite=s.overwrite)
        try:
            rig = self._rig = self._open()
            try:
                info = rig.identify()
                self._info = info
                attrs = {"rig": info.to_dict(), "session": s.session}
                if cal is not None:
                    check_rig(cal, info, str(s.calibration))
                    attrs["calibration"] = calibration_json(cal)
                self._recorder = Recorder(s.output, rig=info, attrs=attrs, methods=s.methods,
                                          estimator_params=s.estimator_params, overwrite=s.overwrite,
                                          calibration=cal)
            except BaseException:
                rig.close()
                raise
            return self._run_recording(rig)
        finally:
            if self._can_log is not None:  # kept with the log, gone with it
                if self._recorder is not None and not self._recorder.discarded:
                    self._can_log.stop()
                else:
                    self._can_log.discard()

    def _open(self) -> Rig:
        kwargs = {}
        if self.s.framing is not None:
            kwargs["framing"] = byte_framing(self.s.framing)
        if self.s.is_can:
            if self.s.bitrate is not None:
                kwargs["bitrate"] = self.s.bitrate
            if self._can_log is not None:
                kwargs["frame_listener"] = self._can_log
        rig = open_rig(self.s.link, **kwargs)
        if self.stop.urgent.is_set():
            rig.hurry()
        return rig

    def _run_recording(self, rig: Rig) -> Outcome:
        rec = self._recorder
        self._rig = rig
        try:
            status, reason = self._record_with_reconnects()
        except UserError as exc:  # a spin-up timeout, a refused command: nothing worth keeping yet?
            self._close_rig()
            self.display.close()
            if self.book.recorded_s == 0:
                rec.discard()
            else:
                rec.event("error", self.book.last_t_s, message=str(exc))
                rec.close()
            raise
        except BaseException as exc:
            rec.event("error", self.book.last_t_s, message=f"{type(exc).__name__}: {exc}")
            self._close_rig()
            self.display.close()
            rec.close()
            raise
        self._close_rig()
        self._phase = status
        self.display.close(self._status())
        book = self.book
        loss = Loss(rec.n_samples, book.gaps - book.reconnect_gaps, book.lost_rows - book.reconnect_lost_rows,
                    book.reconnect_gaps, book.reconnect_lost_rows, rec.rows_not_written if rec.failure else 0,
                    dict(self._decoder_drops), self._overrun_reported)
        outcome = Outcome(status, reason, self._exit_code(status, loss), rec.n_samples, book.recorded_s,
                          book.gaps, loss.lost_rows, self.s.output, loss, self.s.max_loss)
        detail = {"outcome": status, "reason": reason, "samples": outcome.samples,
                  "recorded_s": outcome.recorded_s, "gaps": outcome.gaps, "lost_rows": outcome.lost_rows,
                  **loss.detail(), "max_loss": self.s.max_loss, "exit_status": outcome.exit_code}
        if rec.failure is not None:
            detail["rows_not_written"] = rec.rows_not_written
        if self._can_log is not None:
            detail["can_frames_logged"] = self._can_log.frames
            if self._can_log.failure:
                detail["can_log_failure"] = self._can_log.failure
        rec.finish_estimators()  # their last estimates and notices before the stop event
        rec.event("stop", self.book.last_t_s, **detail)
        rec.close()
        return dataclasses.replace(outcome, notices=tuple(rec.notices))

    def _exit_code(self, status: str, loss: Loss) -> int:
        if status == "interrupted":
            return 128 + (self.stop.signal_number or 2)
        if status != "completed":
            return EXIT_ENDED_EARLY
        return EXIT_LOSS if loss.exceeds(self.s.max_loss) else EXIT_COMPLETED

    def _close_rig(self) -> None:
        """Discs to 0 and stream off (the driver's close), then its last events into the log."""
        if self._rig is None:
            return
        rig, self._rig = self._rig, None
        self._recorder.event("speed_command", self.book.last_t_s, disc_rates_rad_s=[0.0, 0.0, 0.0], reason="stop")
        try:
            rig.close()
        finally:
            self._driver_events(rig)
            for k, v in rig.stats.link.items():
                if k not in NOT_LOSSES:
                    self._decoder_drops[k] = self._decoder_drops.get(k, 0) + int(v)

    # --- streams and reconnection ---------------------------------------------------------
    def _record_with_reconnects(self) -> tuple[str, str]:
        """Streams until one ends the session; with --reconnect-s, a lost link (or a watchdog
        stop: the host stalled) is followed by a new link and a new stream."""
        while True:
            try:
                status, reason = self._stream(self._rig)
                if not (status == "rig_fault" and self.s.reconnect_s > 0 and self._watchdog_stopped):
                    return status, reason
                cause, ended = reason, "rig_fault"
            except LinkError as exc:
                cause, ended = str(exc), "link_lost"
                self._recorder.event("link_lost", self.book.last_t_s, message=cause)
                self.display.message(f"link lost: {exc}")
            lost_at = time.monotonic()
            self._close_rig()
            if self.s.reconnect_s <= 0:
                return ended, cause
            if self.stop.requested:
                return "interrupted", f"{self.stop.signal_name} while the link was lost"
            rig, why = self._reconnect(lost_at + self.s.reconnect_s)
            if rig is None:
                if self.stop.requested:
                    return "interrupted", f"{self.stop.signal_name} while reconnecting"
                return ended, f"{cause}; no reconnection within {self.s.reconnect_s:g} s ({why})"
            self._rig = rig
            self._watchdog_stopped = False
            self.book.new_stream()
            self._recorder.new_segment()
            self._recorder.event("reconnect", math.nan, after_s=time.monotonic() - lost_at,
                                 segment=self.book.segment)
            self.display.message(f"reconnected after {time.monotonic() - lost_at:.1f} s")

    def _reconnect(self, deadline: float) -> tuple[Rig | None, str]:
        """A new rig on the same link, identified and the same as before; (None, why) at the deadline."""
        self._phase = "reconnecting"
        delay = RECONNECT_FIRST_DELAY_S
        why = "no attempt"
        while not self.stop.requested:
            rig = None
            try:
                rig = self._open()
                info = rig.identify()
                if info != self._info:
                    rig.close()
                    return None, f"another rig answered (serial number {info.serial_number})"
                return rig, ""
            except (LinkError, RigRefused) as exc:
                why = str(exc)
                if rig is not None:
                    rig.close()
            left = deadline - time.monotonic()
            if left <= 0:
                return None, why
            self._tick(force=True)
            if self.stop.wait(min(delay, left)):  # the last attempt at the deadline itself
                break
            delay = min(2 * delay, RECONNECT_MAX_DELAY_S)
        return None, "stop requested"

    def _stream(self, rig: Rig) -> tuple[str, str]:
        """One stream: speeds, start, rows until the duration is recorded, a stop is requested or
        the rig ends the stream. Raises LinkError if the link is lost, SpinUpTimeout."""
        rec, book = self._recorder, self.book
        self._phase = "spin-up"
        self._start_stream(rig)
        rec.event("stream_start", book.last_t_s, segment=book.segment)
        ending: tuple[str, str] | None = None
        try:
            for batch in rig.batches():
                self._take(batch, self._driver_events(rig, batch_follows=True))
                if ending is None:
                    ending = self._control(rig)
                    if ending is not None:
                        self._phase = "stopping"
                        try:
                            rig.stop_stream()
                        finally:  # asked for, even if the rig did not acknowledge it
                            rec.event("stream_stop", book.last_t_s, reason=ending[1])
                self._tick()
        except LinkError as exc:
            if ending is None:
                raise
            rec.event("link_lost", book.last_t_s, message=str(exc), while_stopping=True)
        self._driver_events(rig)
        if ending is not None:
            return ending
        st = rig.last_status
        return "rig_fault", (f"the rig ended the stream: {st.state.name} {st.reason}".strip() if st
                             else "the rig ended the stream")

    def _start_stream(self, rig: Rig) -> None:
        """Speeds, then START_STREAM. A watchdog stop before the stream (the host stalled for
        half a second after identifying) is cleared by identifying again, once."""
        for attempt in (1, 2):
            try:
                rig.set_disc_rates(self._disc_rates_rad_s)
                self._recorder.event("speed_command", self.book.last_t_s,
                                     disc_rates_rad_s=_rates(self._disc_rates_rad_s), reason="start")
                rig.start_stream()
                return
            except RigRefused:
                self._driver_events(rig)
                if attempt == 2 or not self._watchdog_stopped:
                    raise
                rig.identify()  # HELLO clears the latched fault
                self._watchdog_stopped = False

    def _take(self, batch: SampleBatch, driver_events: list[RigEvent]) -> None:
        rec = self._recorder
        for f in self.book.observe(batch, self._disc_rates_rad_s, driver_events):
            if f.kind == "reboot" and not f.detail.get("during_link_loss"):
                rec.new_segment()
                self.display.message(f"rig rebooted: segment {f.detail['segment']}")
            elif f.kind == "at_speed":
                self._phase = "recording"
                self.display.message(f"at speed after {f.detail['spin_up_s']:.2f} s: recording")
            rec.event(f.kind, f.t_s, **f.detail)
        rec.append(batch)
        self._last_rates = tuple(float(r) for r in batch.disc_rate_rad_s[-1])
        for o in self.observers:
            o.batch(batch, rec.latest_estimates)

    def _control(self, rig: Rig) -> tuple[str, str] | None:
        """What to do after a batch: (status, reason) to end the stream, or None to go on."""
        book, s = self.book, self.s
        if self._recorder.failure is not None:
            self.display.message(f"disk full: {self._recorder.failure}")
            return "disk_full", str(self._recorder.failure)
        if self.stop.requested:
            return "interrupted", f"{self.stop.signal_name} received"
        if book.at_speed:
            if book.recorded_s >= s.duration_s:
                return "completed", f"{s.duration_s:g} s recorded"
            if book.recorded_s >= self._next_reversal_s:
                self._disc_rates_rad_s = -self._disc_rates_rad_s
                self._next_reversal_s += s.reversal_period_s
                rig.set_disc_rates(self._disc_rates_rad_s)
                self._recorder.event("speed_command", book.last_t_s, disc_rates_rad_s=_rates(self._disc_rates_rad_s),
                                     reason="reversal")
        elif book.spin_up_s > s.spin_up_timeout_s:
            rates = ", ".join(f"{r:.1f}" for r in (self._last_rates or ()))
            if book.recorded_s > 0:  # after a reconnection: keep what was recorded, end the run
                return "rig_fault", f"not at speed {s.spin_up_timeout_s:g} s after reconnecting (at {rates} rad/s)"
            raise SpinUpTimeout(
                f"spin-up timeout: the discs were not within {s.tolerance:.0%} of "
                f"({', '.join(f'{r:g}' for r in self._disc_rates_rad_s)}) rad/s after {s.spin_up_timeout_s:g} s "
                f"(at {rates} rad/s); discs stopped, {s.output} not written")
        return None

    def _driver_events(self, rig: Rig, batch_follows: bool = False) -> list[RigEvent]:
        """The driver's new events, each logged once: a gap or reboot by the book when the batch
        after it follows (`_take`), the rest here as the driver's (a gap or reboot too, when no
        batch follows it: the stream ended between the two)."""
        events = rig.take_events()
        for e in events:
            if e.jump is not None and batch_follows:
                continue
            if e.kind == EventKind.WATCHDOG:
                self._watchdog_stopped = True
            if e.kind == EventKind.FAULT and "TX_OVERRUN" in e.faults:
                self._overrun_reported = True
            self._recorder.event(e.kind, math.nan, e.host_time_s, message=e.detail, source="driver")
            if e.kind in (EventKind.FAULT, EventKind.WATCHDOG):
                self.display.message(f"rig fault: {e.detail}")
        return events

    # --- live display ---------------------------------------------------------------------
    def _tick(self, force: bool = False) -> None:
        if force or self.display.due():
            self.display.show(self._status())

    def _status(self) -> Status:
        now = time.monotonic()
        n = self._recorder.n_samples
        dt = now - self._last_tick
        rate = (n - self._last_samples) / dt if dt > 0 else 0.0
        self._last_tick, self._last_samples = now, n
        link = self._rig.stats.link if self._rig is not None else {}
        errors = sum(v for k, v in link.items() if k not in GOOD_COUNTERS)
        estimate = ""
        for method, e in self._recorder.latest_estimates.items():
            ok = np.flatnonzero(e.valid)
            if len(ok):
                estimate = format_estimate(method, e.accel_m_s2[ok[-1]], e.omega_rad_s[ok[-1]])
                break
        return Status(self._phase, now - self._t0, self.book.recorded_s, n, rate, self.book.gaps,
                      self.book.lost_rows, int(link.get("crc_errors", 0)), int(errors), self._last_rates, estimate)
