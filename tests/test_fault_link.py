"""Link loss mid-session: the session records it, reconnects with backoff for `--reconnect-s`
seconds and goes on in a new segment, or stops cleanly (discs commanded to stop where the link
allows, the file closed complete, exit 1).

- TCP reset: a relay between `rig acquire` and `rig mock --tcp` resets the host's connection
  (RST) after a set number of bytes; the session reconnects through it to the same rig, and
  counts the rows that were in flight, if any (the reset discards what the host had not read:
  it varies from run to run), as lost across the reconnection (a gap event, the stop event,
  exit 3 with the default --max-loss 0);
- rig gone: `rig mock` is killed and comes back on the same TCP port (a new boot) while the
  session retries;
- pty closed: `rig mock` ends (its pty and its `--link` name go away) and does not come back:
  after `--reconnect-s` the session stops, the file complete;
- CAN: the rig leaves the (virtual) bus; the session notices the silence and reconnects;
- overrun: a rig at 4000 rows/s on slcan (which carries a fraction of that) drops rows in its
  transmit buffer and says TX_OVERRUN: the session records what came, counts the rest as gaps,
  and exits 3 with a last line that says so."""
from __future__ import annotations

import signal
import subprocess

import numpy as np
import pytest

from acquire_support import AcquireProcess, link_args, rig_mock
from daq.layout import LogReader
from daq.session.runner import EXIT_LOSS
from fault_support import (
    GUARD_S,
    RATE_RAD_S,
    Outcome,
    Probe,
    ResettingProxy,
    can_session,
    check_rows,
    events,
    fault_scene,
    free_tcp_port,
    gap_rows,
    report,
    report_probe,
    rig_command,
    rig_env,
)
from mock_hw.faults import FaultConfig
from mock_support import RigMockProcess

pytestmark = pytest.mark.timeout(180)
ODR_HZ = 4000.0
ROW_BYTES = 40 + 16 / 40
"""Bytes per row on the wire in 40-row SAMPLES frames (10 ms at 4000 rows/s)."""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return fault_scene(tmp_path_factory.mktemp("link") / "scene.toml", ODR_HZ)


def acquire(url: str, out, *extra: str) -> AcquireProcess:
    return AcquireProcess(["--port", url, "--speed", str(RATE_RAD_S), "-o", str(out), *extra])


def host_gap_s(log: LogReader, segment: int) -> float:
    """Host time from the last batch before `segment` to its first batch."""
    seg = log.segments()
    first_row = log.column("batches/first_row")
    host = log.column("batches/host_time")
    k = int(np.searchsorted(first_row, int(np.argmax(seg == segment))))
    return float(host[k] - host[k - 1])


def test_tcp_reset_reconnects_to_the_same_rig_in_a_new_segment(scene, tmp_path):
    port = free_tcp_port()
    mock = RigMockProcess(scene, ["--tcp", f"127.0.0.1:{port}", "--fast", "--batch-ms", "10"], tmp_path / "mock.json")
    proxy = ResettingProxy(port, reset_after_bytes=int(8 * ODR_HZ * ROW_BYTES))  # after ~8 s of rows
    out = tmp_path / "run.h5"
    try:
        acq = acquire(proxy.url, out, "--duration", "10", "--reconnect-s", "10")
        try:
            rc, stdout, err = acq.finish(GUARD_S)
        finally:
            acq.kill()
        _, summary, _ = mock.stop()
    finally:
        proxy.close()
        if mock.proc.poll() is None:
            mock.proc.kill()
    assert proxy.resets == 1 and proxy.connections == 2 and summary["clients"] == 2
    assert summary["discs_stopped"]
    with LogReader(out) as log:
        assert log.complete
        k = [e["kind"] for e in log.events()]
        assert k.count("link_lost") == 1 and k.count("reconnect") == 1 and "reboot" not in k
        (lost,) = events(log, "link_lost")
        (again,) = events(log, "reconnect")
        seg = log.segments()
        seq = log.column("samples/seq", 0, log.n_samples)
        assert set(np.unique(seg)) == {0, 1}
        assert np.all(np.diff(seq[seg == 0]) == 1) and np.all(np.diff(seq[seg == 1]) == 1)
        assert seq[seg == 1][0] > seq[seg == 0][-1]  # the same boot: the numbering goes on
        check_rows(log, scene, counts=1.0)  # both segments are the Simulator's rows of one boot
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "completed" and stop["recorded_s"] >= 10.0
        n, in_flight = log.n_samples, int(seq[seg == 1][0] - seq[seg == 0][-1] - 1)
        assert in_flight == summary["rows_sent"] - n  # as fast as possible: every row not stored was sent
        gaps = events(log, "gap")
        assert [(g["across_reconnect"], g["missing"], g["segment"]) for g in gaps] == ([(True, in_flight, 1)]
                                                                                       if in_flight else [])
        assert stop["lost_rows"] == stop["lost_across_reconnects"] == in_flight and stop["gaps"] == len(gaps)
        switch_s = host_gap_s(log, 1)
    assert rc == (EXIT_LOSS if in_flight else 0), err
    summary_line, *verdict = stdout.strip().splitlines()
    assert f"{len(gaps)} gaps ({in_flight} samples lost); completed" in summary_line
    if in_flight:
        (line,) = verdict
        assert line.startswith(f"{out}: LOSS: {in_flight} of {n + in_flight} rows lost")
        assert f"{in_flight} across 1 reconnection" in line
    else:
        assert verdict == []
    report_probe(Probe(input="a TCP reset mid-session, `rig acquire --reconnect-s 10` (default --max-loss 0)",
                       outcome=f"exit {rc}: {stdout.strip().splitlines()[-1].replace(str(out), 'run.h5')}",
                       kept=f"{n} rows, all true; the {in_flight} in flight at the reset (if any) counted as lost: "
                            "summary line, stop event, a gap event across the reconnection", order=70))
    report(Outcome(
        fault="link loss: TCP reset", link="serial (TCP)", order=40,
        injected=f"1 RST from a relay after {proxy_bytes(proxy)} bytes",
        detected=f"link_lost ({lost['message'].split(': ', 1)[-1]}); reconnect; segment 1; "
                 + (f"the {in_flight} rows in flight a gap across the reconnection, exit 3" if in_flight
                    else "no row was in flight, exit 0"),
        samples_sent=summary["rows_sent"], samples_stored=n, samples_lost=summary["rows_sent"] - n,
        recovery=f"reconnected {again['after_s']:.3f} s after the loss; {switch_s:.3f} s host time between the "
                 "segments' batches",
        extra={"rows_in_flight_at_the_reset": in_flight}))


def proxy_bytes(proxy: ResettingProxy) -> str:
    return f"{proxy.reset_after_bytes:,}".replace(",", " ")


def test_rig_gone_and_back_on_the_same_port_is_a_reconnection_and_a_reboot(scene, tmp_path):
    """Stopped with SIGINT once the second rig has streamed a while (as fast as possible the
    duration would otherwise be reached before the first rig could be killed)."""
    port = free_tcp_port()
    link = ["--tcp", f"127.0.0.1:{port}", "--fast", "--batch-ms", "10"]
    out = tmp_path / "run.h5"
    first = RigMockProcess(scene, link, tmp_path / "first.json")
    second = None
    try:
        acq = acquire(first.url, out, "--duration", "600", "--reconnect-s", "20")
        try:
            before = int(acq.wait_for(lambda phase, n: n >= 20_000)["samples"])
            first.proc.send_signal(signal.SIGKILL)  # the rig is gone without a word
            first.proc.wait()
            acq.wait_for(lambda phase, n: phase == "reconnecting")
            second = RigMockProcess(scene, link, tmp_path / "second.json")
            acq.wait_for(lambda phase, n: phase == "recording" and n >= before + 20_000)
            acq.proc.send_signal(signal.SIGINT)  # enough of the second rig: stop the session
            rc, stdout, err = acq.finish(GUARD_S)
        finally:
            acq.kill()
        _, summary, _ = second.stop()
    finally:
        for m in (first, second):
            if m is not None and m.proc.poll() is None:
                m.proc.kill()
    assert rc == 128 + signal.SIGINT, err
    assert summary["discs_stopped"] and summary["clients"] == 1
    with LogReader(out) as log:
        k = [e["kind"] for e in log.events()]
        assert k.count("link_lost") == 1 and k.count("reconnect") == 1
        (reboot,) = events(log, "reboot")  # the new process is a new boot: counters from 0
        assert reboot["during_link_loss"] and reboot["segment"] == 1 and reboot["first_seq"] == 0
        (again,) = events(log, "reconnect")
        seg = log.segments()
        seq = log.column("samples/seq", 0, log.n_samples)
        np.testing.assert_array_equal(seq[seg == 0], np.arange((seg == 0).sum()))
        np.testing.assert_array_equal(seq[seg == 1], np.arange((seg == 1).sum()))
        check_rows(log, scene, {1: (0, 0.0)})  # the second rig's rows from its model time 0
        assert events(log, "stop")[-1]["outcome"] == "interrupted" and log.complete
        n0, n1 = int((seg == 0).sum()), int((seg == 1).sum())
        switch_s = host_gap_s(log, 1)
    assert n1 == summary["rows_sent"]
    report(Outcome(
        fault="link loss: rig process killed, back on the same port", link="serial (TCP)", order=41,
        injected="SIGKILL of rig mock after >= 20000 rows; a new rig mock once the session was reconnecting",
        detected="link_lost; reconnect; reboot at the new stream's first row (seq and clock from 0); segment 1",
        samples_sent=None, samples_stored=n0 + n1, samples_lost=None,
        recovery=f"reconnected {again['after_s']:.2f} s after the loss (backoff 0.1 s doubling to 2 s, while the rig "
                 f"was starting); {switch_s:.2f} s host time between the segments' batches",
        extra={"note": "the killed rig's count of rows sent died with it; every row stored from either rig is "
                       "consecutive from 0 and true; what it had in flight is unknown"}))


def test_pty_closed_for_good_stops_cleanly_after_the_reconnect_time(scene, tmp_path):
    reconnect_s = 1.5
    # by its link: the freed pty's number may go to another program's pty while the session retries
    link = ["--pty", "--link", str(tmp_path / "rig.tty"), "--fast", "--batch-ms", "10"]
    mock = RigMockProcess(scene, link, tmp_path / "mock.json")
    out = tmp_path / "run.h5"
    try:
        acq = acquire(mock.url, out, "--duration", "600", "--reconnect-s", str(reconnect_s))
        try:
            acq.wait_for(lambda phase, n: n >= 20_000)
            mrc, summary, _ = mock.stop()  # rig mock ends: its pty is gone
            rc, stdout, err = acq.finish(GUARD_S)
        finally:
            acq.kill()
    finally:
        if mock.proc.poll() is None:
            mock.proc.kill()
    assert rc == 1, err
    assert summary["discs_stopped"]
    with LogReader(out) as log:
        assert log.complete
        k = [e["kind"] for e in log.events()]
        assert k.count("link_lost") == 1 and "reconnect" not in k and k[-1] == "stop"
        (lost,) = events(log, "link_lost")
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "link_lost" and f"no reconnection within {reconnect_s:g} s" in stop["reason"]
        n = log.n_samples
        np.testing.assert_array_equal(log.column("samples/seq", 0, n), np.arange(n))
        check_rows(log, scene)
        gave_up_s = stop["host_time_s"] - lost["host_time_s"]
    assert gave_up_s >= reconnect_s - 0.01  # tried for the whole time (the loss is noted just after it happened)
    assert n <= summary["rows_sent"]
    assert "link_lost" in stdout
    report(Outcome(
        fault="link loss: pty closed for good", link="serial (pty)", order=42,
        injected="rig mock ended (SIGTERM) after >= 20000 rows: its pty is gone",
        detected=f"link_lost ({lost['message'].split(': ', 1)[-1]}); reconnection tried for {reconnect_s:g} s",
        samples_sent=summary["rows_sent"], samples_stored=n, samples_lost=summary["rows_sent"] - n,
        recovery=f"no recovery (the rig is gone): clean stop {gave_up_s:.2f} s after the loss, exit 1, file complete",
        extra={}))


def test_can_rig_leaving_the_bus_is_a_lost_link_and_a_reconnection(tmp_path):
    """On python-can's virtual bus the emulator cannot close the host's end: it leaves the channel
    and joins it again (docs/mock.md). The host hears no rows, gives the link up after its idle
    timeout and reconnects to the same rig."""
    scene = fault_scene(tmp_path / "can.toml", 1000.0)
    # --max-loss: rows in flight when the rig leaves are lost, or not, as the moment falls (the
    # loss policy is tested in test_acquire_recovery.py)
    s = can_session(scene, tmp_path, FaultConfig(disconnect_at_s=1.0),
                    ["--duration", "2", "--reconnect-s", "10", "--max-loss", "0.5"], "fault-can-leaves")
    assert s.rc == 0, s.stderr
    assert s.summary["injected"]["disconnects"] == 1 and s.summary["discs_stopped"]
    with LogReader(s.log) as log:
        k = [e["kind"] for e in log.events()]
        assert k.count("link_lost") == 1 and k.count("reconnect") == 1 and "reboot" not in k
        (lost,) = events(log, "link_lost")
        (again,) = events(log, "reconnect")
        assert "no samples" in lost["message"]
        seg = log.segments()
        seq = log.column("samples/seq", 0, log.n_samples)
        assert set(np.unique(seg)) == {0, 1}
        assert np.all(np.diff(seq[seg == 0]) == 1) and np.all(np.diff(seq[seg == 1]) == 1)
        assert seq[seg == 1][0] > seq[seg == 0][-1]
        check_rows(log, scene, can=True, counts=1.0)
        assert events(log, "stop")[-1]["outcome"] == "completed"
        n = log.n_samples
        switch_s = host_gap_s(log, 1)
    report(Outcome(
        fault="link loss: rig leaves the bus", link="CAN (virtual)", order=43,
        injected="the rig left the channel at model time 1 s (and joined it again)",
        detected=f"link_lost ({lost['message'].split(': ', 1)[-1]}); reconnect; segment 1",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"reconnected {again['after_s']:.2f} s after the link was given up; {switch_s:.2f} s host time "
                 "between the segments' batches (2 s of it the idle timeout that notices the silence)",
        extra={"wall_s": s.wall_s}))


def test_a_rig_faster_than_its_slcan_link_overruns_and_the_session_exits_3_saying_so(scene, tmp_path):
    """4000 rows/s (real time) through the emulated slcan adapter on a classic 1 Mbit/s bus, which
    carries fewer (the adapter passes frames at the bus's bit rate): the rig's transmit buffer
    overflows. The rows that came are the Simulator's,
    the ones the rig dropped between them are gaps, and the session is not a success."""
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "slcan", fast=False) as mock:
        p = subprocess.run(rig_command("acquire", *link_args("slcan", mock.url), "--speed", str(RATE_RAD_S),
                                       "--duration", "1", "-o", str(out), "--quiet"),
                           env=rig_env(), capture_output=True, text=True, timeout=GUARD_S)
        _, summary, _ = mock.stop()
    assert p.returncode == EXIT_LOSS, p.stderr
    assert summary["rows_overrun"] > 0 and summary["discs_stopped"]
    last = p.stdout.strip().splitlines()[-1]
    assert last.startswith(f"{out}: LOSS: ") and "TX_OVERRUN" in last and "--max-loss 0" in last, p.stdout
    with LogReader(out) as log:
        assert log.complete
        n = log.n_samples
        check_rows(log, scene, can=True, counts=1.0)  # every stored row is true
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "completed" and stop["exit_status"] == EXIT_LOSS
        assert 0 < stop["lost_rows"] == stop["lost_in_gaps"] == gap_rows(log) <= summary["rows_overrun"]
        assert any("TX_OVERRUN" in e["message"] for e in events(log, "fault"))
    assert f"LOSS: {stop['lost_rows']} of {n + stop['lost_rows']} rows lost" in last
    report_probe(Probe(input="`rig acquire --can slcan:PTY` of a rig at 4000 rows/s (more than slcan carries)",
                       outcome=f"exit {p.returncode}: {last.replace(str(out), 'run.h5')}",
                       kept=f"{n} rows, all true; the {stop['lost_rows']} the rig dropped between them (TX_OVERRUN) "
                            "counted as lost: gap events, stop event", order=71))
