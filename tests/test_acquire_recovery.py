"""The session's recovery logic against a scripted rig double (no link): a watchdog stop before
the stream, a watchdog stop or a lost link mid-run with and without --reconnect-s, a spin-up
that fails after a reconnection, reconnection attempts that run out; the rows lost in gaps and
across reconnections counted, and held against --max-loss."""
from __future__ import annotations

import numpy as np
import pytest

from daq.layout import LogReader
from daq.session import Session, StopRequest, runner
from daq.session.display import StatusDisplay
from daq.session.options import SessionSettings
from rigcore.batch import SampleBatch
from rigcore.errors import LinkError, RigRefused
from rigcore.events import EventKind, RigEvent, SeqJump
from rigcore.riginfo import RigInfo
from wire import Fault, State, Status

ODR_HZ = 1000.0
BATCH = 50
SPEEDS = (100.0, -100.0, 100.0)


class FakeRig:
    """Rows at ODR_HZ of device time, `BATCH` per batch, discs at whatever was commanded.
    `plan` says what goes wrong: 'refuse_once' (the first SET_SPEED finds the watchdog tripped),
    ('watchdog', rows) / ('lost', rows) (after that many rows), ('slow', rate) (discs stuck),
    ('overrun', rows) (that many rows skipped after each batch, TX_OVERRUN reported once, and
    the decoder's counters show 3 CRC errors), ('gap_then_end', rows) (a gap, then the stream
    ends before another batch). Its events are typed as a driver's: a watchdog
    stop, and a gap just before the batch after it."""

    def __init__(self, plan=None, first_seq: int = 0) -> None:
        self.plan = plan
        self.info = RigInfo(odr_hz=ODR_HZ)
        self.last_status = None
        self.identified = 0
        self.commands: list = []
        self.closed = False
        self._seq = first_seq
        self._streaming = False
        self._rates = np.zeros(3)
        self._events: list[RigEvent] = []

    def identify(self) -> RigInfo:
        self.identified += 1
        self.last_status = Status(State.IDLE, 0, (0.0, 0.0, 0.0), "")
        return self.info

    def set_disc_rates(self, rates) -> None:
        if self.plan == "refuse_once" and self.identified == 1:
            self._watchdog()
            raise RigRefused("rig refused SET_SPEED: in FAULT (watchdog): send HELLO first")
        self.commands.append(tuple(rates))
        self._rates = np.array(rates, dtype=float)

    def start_stream(self) -> None:
        self._streaming = True

    def stop_stream(self) -> None:
        self._streaming = False

    def batches(self):
        sent = 0
        while self._streaming:
            kind, limit = self.plan if isinstance(self.plan, tuple) else (None, None)
            if kind == "gap_then_end" and sent >= limit:  # the stream ends before the batch after a gap
                last = self._seq - 1
                self._events.append(RigEvent(0.0, EventKind.GAP, "lost 7 rows",
                                             SeqJump(last, last / ODR_HZ, self._seq + 7, (self._seq + 7) / ODR_HZ)))
                return
            if kind in ("watchdog", "lost") and sent >= limit:
                if kind == "lost":
                    raise LinkError("fake: link lost")
                self._watchdog()
                return
            seq = np.arange(self._seq, self._seq + BATCH)
            rate = np.full((BATCH, 3), limit) if kind == "slow" else np.tile(self._rates, (BATCH, 1))
            z = np.zeros((BATCH, 3))
            yield SampleBatch(seq / ODR_HZ, z, z.copy(), rate, seq)
            self._seq += BATCH
            sent += BATCH
            if kind == "overrun":
                if sent == BATCH:
                    self._events.append(RigEvent(0.0, EventKind.FAULT, "TX_OVERRUN", faults=frozenset({"TX_OVERRUN"})))
                last = self._seq - 1
                self._seq += limit
                self._events.append(RigEvent(0.0, EventKind.GAP, f"lost {limit} rows",
                                             SeqJump(last, last / ODR_HZ, self._seq, self._seq / ODR_HZ)))
        yield from ()

    def _watchdog(self) -> None:
        self.last_status = Status(State.FAULT, int(Fault.WATCHDOG), (0.0, 0.0, 0.0), "watchdog")
        self._events.append(RigEvent(0.0, EventKind.WATCHDOG, "WATCHDOG: watchdog", faults=frozenset({"WATCHDOG"})))

    def take_events(self) -> list:
        new, self._events = self._events, []
        return new

    @property
    def stats(self):
        link = {"frames_ok": 10, "crc_errors": 3} if self.plan and self.plan[0] == "overrun" else {}
        return type("Stats", (), {"link": link})()

    def close(self) -> None:
        self.closed = True


def _run(tmp_path, monkeypatch, rigs: list, **settings):
    """A session over the rig doubles in `rigs` (one per open); returns (outcome, log path, opens)."""
    opened = []

    def fake_open(spec, **kw):
        if not rigs:
            raise LinkError(f"{spec}: cannot open: gone")
        opened.append(rigs.pop(0))
        return opened[-1]

    monkeypatch.setattr(runner, "open_rig", fake_open)
    monkeypatch.setattr(runner, "RECONNECT_FIRST_DELAY_S", 0.01)
    out = tmp_path / "run.h5"
    s = SessionSettings(link="fake", disc_rates_rad_s=SPEEDS, duration_s=settings.pop("duration_s", 1.0),
                        output=out, **settings)
    outcome = Session(s, display=StatusDisplay(s.duration_s, "off"), stop=StopRequest()).run()
    return outcome, out, opened


def test_a_watchdog_stop_before_the_stream_is_cleared_by_identifying_again(tmp_path, monkeypatch):
    outcome, out, (rig,) = _run(tmp_path, monkeypatch, [FakeRig("refuse_once")])
    assert outcome.status == "completed" and outcome.exit_code == 0
    assert rig.identified == 2 and rig.commands == [SPEEDS] and rig.closed
    with LogReader(out) as log:
        assert log.complete and log.n_samples >= ODR_HZ


def test_a_gap_with_no_batch_after_it_is_still_logged(tmp_path, monkeypatch):
    """The driver's gap comes with the batch after it; a stream that ends between the two still
    leaves the gap in the log (as the driver's event)."""
    outcome, out, _ = _run(tmp_path, monkeypatch, [FakeRig(("gap_then_end", 300))])
    assert outcome.status == "rig_fault"
    with LogReader(out) as log:
        gaps = [e for e in log.events() if e["kind"] == "gap"]
        assert log.n_samples == 300 and len(gaps) == 1 and gaps[0]["message"] == "lost 7 rows", gaps


def test_a_watchdog_stop_mid_run_ends_it_without_reconnection(tmp_path, monkeypatch):
    outcome, out, _ = _run(tmp_path, monkeypatch, [FakeRig(("watchdog", 300))])
    assert outcome.status == "rig_fault" and outcome.exit_code == 1 and "FAULT" in outcome.reason
    with LogReader(out) as log:
        assert log.complete and log.n_samples == 300


@pytest.mark.parametrize("failure", ["watchdog", "lost"])
def test_reconnection_after_a_watchdog_stop_or_a_lost_link(failure, tmp_path, monkeypatch):
    first, second = FakeRig((failure, 600)), FakeRig(first_seq=800)
    outcome, out, opened = _run(tmp_path, monkeypatch, [first, second], reconnect_s=5.0)
    assert opened == [first, second] and first.closed and second.closed
    assert outcome.status == "completed"
    with LogReader(out) as log:
        seg = log.segments()
        assert log.n_samples == 600 + int(np.sum(seg == 1)) and set(seg) == {0, 1}
        k = [e["kind"] for e in log.events()]
        assert k.count("reconnect") == 1 and k.count("stream_start") == 2
        assert ("link_lost" in k) == (failure == "lost")
        # recorded time: 0.599 s before the stop (at speed from the first row), the rest after it
        t, seq = log.column("samples/t"), log.column("samples/seq")
        second_span = t[seg == 1][-1] - t[seg == 1][0]
        assert 0.599 + second_span == pytest.approx(outcome.recorded_s) and outcome.recorded_s >= 1.0
        assert seq[seg == 1][0] == 800


def test_reconnection_attempts_run_out(tmp_path, monkeypatch):
    outcome, out, opened = _run(tmp_path, monkeypatch, [FakeRig(("lost", 200))], reconnect_s=0.3)
    assert outcome.status == "link_lost" and outcome.exit_code == 1
    assert "no reconnection within 0.3 s" in outcome.reason and "gone" in outcome.reason
    with LogReader(out) as log:
        assert log.complete and log.n_samples == 200


def test_spin_up_failing_after_a_reconnection_keeps_the_recording(tmp_path, monkeypatch):
    rigs = [FakeRig(("lost", 500)), FakeRig(("slow", 50.0), first_seq=600)]
    outcome, out, _ = _run(tmp_path, monkeypatch, rigs, reconnect_s=5.0, spin_up_timeout_s=0.2)
    assert outcome.status == "rig_fault" and "not at speed" in outcome.reason
    with LogReader(out) as log:
        assert log.complete and np.sum(log.segments() == 0) == 500


def test_spin_up_timeout_before_any_recording_writes_nothing(tmp_path, monkeypatch):
    with pytest.raises(runner.SpinUpTimeout, match="spin-up timeout"):
        _run(tmp_path, monkeypatch, [FakeRig(("slow", 50.0))], spin_up_timeout_s=0.2)
    assert not (tmp_path / "run.h5").exists()


@pytest.mark.parametrize("max_loss, status", [(0.0, runner.EXIT_LOSS), (0.1, runner.EXIT_LOSS), (0.2, 0)])
def test_rows_lost_across_a_reconnection_are_counted_and_held_against_max_loss(max_loss, status, tmp_path,
                                                                               monkeypatch):
    """600 rows, a lost link, and the same boot of the rig streams again from seq 800: 200 rows
    (16 % of the rows) are lost across the reconnection, in the summary, the stop event and a gap."""
    rigs = [FakeRig(("lost", 600)), FakeRig(first_seq=800)]
    outcome, out, _ = _run(tmp_path, monkeypatch, rigs, reconnect_s=5.0, max_loss=max_loss)
    assert outcome.status == "completed" and outcome.exit_code == status
    assert outcome.lost_rows == 200 and outcome.gaps == 1 and "1 gaps (200 samples lost)" in outcome.summary()
    with LogReader(out) as log:
        stored = log.n_samples
        ev = log.events()
        (gap,) = [e for e in ev if e["kind"] == "gap"]
        assert gap["across_reconnect"] and gap["from_seq"] == 600 and gap["missing"] == 200 and gap["segment"] == 1
        stop = ev[-1]
        assert stop["lost_rows"] == stop["lost_across_reconnects"] == 200 and stop["lost_in_gaps"] == 0
        assert stop["loss_fraction"] == pytest.approx(200 / (stored + 200)) and stop["exit_status"] == status
    line = outcome.loss_line()
    if status:
        assert "LOSS: 200 of" in line and "200 across 1 reconnection" in line and f"--max-loss {max_loss:g}" in line
    else:
        assert line is None


def test_rows_lost_in_gaps_say_why_they_were_lost(tmp_path, monkeypatch):
    outcome, out, _ = _run(tmp_path, monkeypatch, [FakeRig(("overrun", 5))], duration_s=0.5)
    assert outcome.status == "completed" and outcome.exit_code == runner.EXIT_LOSS
    assert outcome.gaps > 5 and outcome.lost_rows == 5 * outcome.gaps
    line = outcome.loss_line()
    assert f"{outcome.lost_rows} in {outcome.gaps} gaps" in line
    assert "TX_OVERRUN" in line and "crc_errors 3" in line
    with LogReader(out) as log:
        assert log.events()[-1]["lost_in_gaps"] == outcome.lost_rows
