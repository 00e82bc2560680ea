"""A controller reboot mid-stream (the emulator restarts its sample sequence and device clock at
a model time, docs/mock.md): detected, recorded as a `reboot` event, and the session goes on in
a new segment of the same file. Every row of both segments is the Simulator's row of its boot
(segment 1's row `seq` is model row `boot + seq`, its time counts from the reboot).

- `--reboot-to streaming`: the rig streams on with the new numbering; nothing is lost;
- `--reboot-to idle`: the rig comes up stopped, the rows stop; with `--reconnect-s` the session
  identifies the rig again and restarts the stream (the reboot is seen at its first row)."""
from __future__ import annotations

import numpy as np
import pytest

from daq.layout import LogReader
from daq.session.book import StreamBook
from fault_support import (  # noqa: F401 (fixtures)
    Outcome,
    boot_of,
    can_scene,
    can_session,
    check_rows,
    events,
    report,
    serial_scene,
    serial_session,
)
from mock_hw.faults import FaultConfig
from rigcore.batch import SampleBatch

pytestmark = pytest.mark.timeout(180)

REBOOT_AT_S = 1.5


def check_two_segments(log: LogReader, scene, boot: tuple[int, float]) -> tuple[np.ndarray, np.ndarray]:
    """Segment 0 is the first boot up to the reboot, segment 1 the new boot from its row 0 (or
    a little later, if the stream restarted later), each without a gap; both true."""
    seg = log.segments()
    seq = log.column("samples/seq", 0, log.n_samples)
    assert set(np.unique(seg)) == {0, 1} and np.all(np.diff(seg) >= 0)
    first, second = seq[seg == 0], seq[seg == 1]
    np.testing.assert_array_equal(first, np.arange(boot[0]))  # every row up to the reboot
    np.testing.assert_array_equal(second, second[0] + np.arange(len(second)))
    check_rows(log, scene, {1: boot})
    return first, second


def switch_time_s(log: LogReader) -> float:
    """Host time from the last batch of segment 0 to the first batch of segment 1."""
    seg = log.segments()
    first_row = log.column("batches/first_row")
    host = log.column("batches/host_time")
    k = int(np.searchsorted(first_row, int(np.argmax(seg == 1))))
    return float(host[k] - host[k - 1])


def test_serial_reboot_streaming_on_is_a_new_segment_and_nothing_is_lost(serial_scene, tmp_path):
    s = serial_session(serial_scene, tmp_path, ["--reboot-at", str(REBOOT_AT_S), "--reboot-to", "streaming"],
                       ["--duration", "3"])
    assert s.rc == 0, s.stderr
    boot = boot_of(serial_scene, REBOOT_AT_S)
    with LogReader(s.log) as log:
        first, second = check_two_segments(log, serial_scene, boot)
        assert second[0] == 0 and log.n_samples == s.summary["rows_sent"]  # nothing lost
        (reboot,) = events(log, "reboot")
        assert (reboot["segment"], reboot["last_seq"], reboot["first_seq"]) == (1, boot[0] - 1, 0)
        assert reboot["t_s"] == 0.0  # the new boot's clock
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "completed" and stop["recorded_s"] >= 3.0 and stop["gaps"] == 0
        switch_s = switch_time_s(log)
    assert s.summary["injected"]["reboots"] == 1
    report(Outcome(
        fault="controller reboot, streaming on", link="serial (pty)", order=30,
        injected=f"1 reboot at {REBOOT_AT_S:g} s (model row {boot[0]})",
        detected=f"1 reboot event (seq {reboot['last_seq']} -> {reboot['first_seq']}, clock back to 0); segment 1",
        samples_sent=s.summary["rows_sent"], samples_stored=log_rows(s.log),
        samples_lost=s.summary["rows_sent"] - log_rows(s.log),
        recovery=f"at once: {switch_s * 1e3:.1f} ms host time between the segments' batches",
        extra={"wall_s": s.wall_s}))


def test_serial_reboot_to_idle_reconnects_into_a_new_segment(serial_scene, tmp_path):
    s = serial_session(serial_scene, tmp_path, ["--reboot-at", str(REBOOT_AT_S), "--reboot-to", "idle"],
                       ["--duration", "3", "--reconnect-s", "10"])
    assert s.rc == 0, s.stderr
    boot = boot_of(serial_scene, REBOOT_AT_S)
    with LogReader(s.log) as log:
        check_two_segments(log, serial_scene, boot)
        k = [e["kind"] for e in log.events()]
        assert k.count("link_lost") == 1 and k.count("reconnect") == 1 and k.count("stream_start") == 2
        (reboot,) = events(log, "reboot")
        assert reboot["during_link_loss"] and reboot["segment"] == 1 and reboot["last_seq"] == boot[0] - 1
        assert k.index("link_lost") < k.index("reconnect") < k.index("reboot")
        (lost,) = events(log, "link_lost")
        (reconnect,) = events(log, "reconnect")
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "completed" and stop["recorded_s"] >= 3.0
        n = log.n_samples
        switch_s = switch_time_s(log)
    assert s.summary["discs_stopped"]
    report(Outcome(
        fault="controller reboot, comes up idle", link="serial (pty)", order=31,
        injected=f"1 reboot at {REBOOT_AT_S:g} s (model row {boot[0]}), stream off, discs stopped",
        detected=f"link_lost ({lost['message'].split(': ', 1)[1]}), reconnect, reboot event at the first row; "
                 "segment 1",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"{switch_s:.2f} s host time between the segments' batches (reconnected {reconnect['after_s']:.3f} s "
                 "after the link was given up)",
        extra={"wall_s": s.wall_s}))


def test_can_reboot_streaming_on_is_a_new_segment(can_scene, tmp_path):
    s = can_session(can_scene, tmp_path, FaultConfig(reboot_at_s=REBOOT_AT_S, reboot_to="streaming"),
                    ["--duration", "2.5"], "fault-reboot")
    assert s.rc == 0, s.stderr
    boot = boot_of(can_scene, REBOOT_AT_S)
    with LogReader(s.log) as log:
        seg = log.segments()
        seq = log.column("samples/seq", 0, log.n_samples)
        np.testing.assert_array_equal(seq[seg == 0], np.arange(boot[0]))
        np.testing.assert_array_equal(seq[seg == 1], np.arange((seg == 1).sum()))
        check_rows(log, can_scene, {1: boot}, can=True)
        (reboot,) = events(log, "reboot")
        assert reboot["segment"] == 1 and reboot["first_seq"] == 0
        n = log.n_samples
        switch_s = switch_time_s(log)
    report(Outcome(
        fault="controller reboot, streaming on", link="CAN (virtual)", order=32,
        injected=f"1 reboot at {REBOOT_AT_S:g} s (model row {boot[0]})",
        detected=f"1 reboot event (seq {reboot['last_seq']} -> {reboot['first_seq']}); segment 1",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"at once: {switch_s * 1e3:.1f} ms host time between the segments' batches",
        extra={"wall_s": s.wall_s, "note": "rows in flight after the STOP_STREAM acknowledgement are taken too"}))


def log_rows(path) -> int:
    with LogReader(path) as log:
        return log.n_samples


def rows(seq0: int, n: int, t0_s: float) -> SampleBatch:
    z = np.zeros((n, 3))
    return SampleBatch(t0_s + np.arange(n) * 1e-3, z, z, z + 100.0, seq0 + np.arange(n, dtype=np.int64))


@pytest.mark.parametrize("seq0, t0_s, rebooted", [(0, 0.0, True), (500, 0.0, True), (50, 9.0, True),
                                                  (500, 9.0, False)])
def test_a_reboot_while_the_link_was_down_is_found_at_the_next_stream(seq0, t0_s, rebooted):
    """The book compares the first row after a reconnection with the last row before it: the
    sequence or the clock going back means the rig restarted its counters meanwhile."""
    book = StreamBook(0.02)
    book.observe(rows(0, 100, 0.0), (100.0,) * 3)
    book.new_stream()
    found = [f for f in book.observe(rows(seq0, 10, t0_s), (100.0,) * 3) if f.kind == "reboot"]
    assert bool(found) == rebooted and book.segment == 1  # the reconnection's segment, no other
    if rebooted:
        assert found[0].detail == {"segment": 1, "last_seq": 99, "first_seq": seq0, "during_link_loss": True}
