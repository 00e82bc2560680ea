"""A stalled host: the acquiring process is stopped (SIGSTOP) mid-recording, so its heartbeats
stop; the emulator (in real time, serving a pty from this process so that its event log can
be watched) trips its watchdog 0.5 s after the last host frame and stops the discs; the host
is resumed (SIGCONT) once it has, after 0.6 s at least. The session records the watchdog stop and, with
`--reconnect-s`, identifies the rig again (clearing the fault), spins the discs up again and
records on in a new segment, until it is interrupted once it has recorded there; the rows the
rig sampled meanwhile are counted as lost across the reconnection. Over the serial protocol on
a pty, and over the CAN mapping through the emulated slcan adapter (a pty too; at a lower output
rate, as python-can's slcan client reads a byte per call).

Every step waits on what the processes say (their event logs and status lines), never on a
time: on a busy machine the host may read its link late (the rig then drops the rows it cannot
send, TX_OVERRUN, and the test allows exactly those), and only the watchdog's upper bound is a
real-time bound, with slack."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from acquire_support import AcquireProcess
from daq.layout import LogReader
from fault_support import GUARD_S, RATE_RAD_S, Outcome, check_rows, events, fault_scene, report
from mock_hw.emulator import EmulatorConfig
from mock_hw.firmware import WATCHDOG_S
from mock_hw.model import load_scene
from mock_hw.serve import EmulatorThread, make_emulator

pytestmark = pytest.mark.timeout(180)
LINKS = {
    # link: (transport, output data rate in rows/s, what the outcome calls the link)
    "serial": ("pty", 4000.0, "serial (pty, real time)"),
    "can": ("slcan-pty", 250.0, "CAN (slcan on a pty, real time)"),
}
MIN_STALL_S = 0.6
"""The host is stopped until the watchdog has tripped, and for at least this long."""
SCHEDULING_SLACK_S = 0.5
"""The watchdog's own deadline is exact (the firmware's clock); what the trip can lag behind it
is the emulator thread's wake-up on a busy machine. (It can also come early: a loaded host may
have sent its last heartbeat well before it was stopped.)"""


def watchdog_trip(emulator, since: float) -> dict:
    """The emulator's first watchdog event after wall time `since` (polled: its event log is
    appended by the emulator thread)."""
    deadline = time.monotonic() + GUARD_S
    while time.monotonic() < deadline:
        for e in list(emulator.events):
            if e.what == "watchdog" and e.t_wall_s >= since:
                return {"t_wall_s": e.t_wall_s, **e.detail}
        time.sleep(0.005)  # polling period of the watch
    raise AssertionError("the emulator's watchdog did not trip")


@pytest.mark.parametrize("link", LINKS)
def test_stalled_host_trips_the_watchdog_and_the_session_recovers(tmp_path, link):
    transport, odr_hz, link_name = LINKS[link]
    scene = fault_scene(tmp_path / "scene.toml", odr_hz)
    emu = EmulatorThread(make_emulator(load_scene(scene), transport, None, EmulatorConfig(realtime=True),
                                       unbounded=True))
    out = tmp_path / "run.h5"
    with emu:
        rig = ["--port", emu.url] if link == "serial" else ["--can", f"slcan:{emu.url}?sleep_after_open=0"]
        acq = AcquireProcess([*rig, "--speed", str(RATE_RAD_S), "-o", str(out), "--duration", "600",
                              "--reconnect-s", "30"])
        try:
            acq.wait_for(lambda phase, n: phase == "recording" and n >= odr_hz)
            t_stop = time.time()
            os.kill(acq.proc.pid, signal.SIGSTOP)
            try:
                trip = watchdog_trip(emu.emulator, t_stop)
                time.sleep(max(0.0, t_stop + MIN_STALL_S - time.time()))  # the stall itself: the fault injected
            finally:
                t_cont = time.time()
                os.kill(acq.proc.pid, signal.SIGCONT)
            acq.wait_for_line(r"reconnected after")
            again = int(acq.wait_for(lambda phase, n: phase == "recording")["samples"])
            acq.wait_for(lambda phase, n: phase == "recording" and n >= again + odr_hz / 2)
            acq.proc.send_signal(signal.SIGINT)  # enough recorded in the new segment
            rc, stdout, err = acq.finish(GUARD_S)
        finally:
            acq.kill()
    summary = emu.emulator.summary()
    latency_s = trip["t_wall_s"] - t_stop
    assert rc == 128 + signal.SIGINT, err
    assert trip["reason"] == f"watchdog: no host frame for {WATCHDOG_S * 1000:.0f} ms"
    # the last host frame came before the stop: the trip follows within 0.5 s (and slack)
    assert latency_s <= WATCHDOG_S + SCHEDULING_SLACK_S
    assert summary["discs_stopped"]
    with LogReader(out) as log:
        assert log.complete
        k = [e["kind"] for e in log.events()]
        wds = events(log, "watchdog")
        assert any(wd["host_time_s"] >= t_cont for wd in wds)  # the stall's: seen once the host ran again
        # the stall's trip is recovered from in segment 1; on a heavily loaded machine the host can
        # starve for half a second again (another trip) or see no rows for 2 s (a lost link), and
        # recovers from each the same way, in a segment of its own
        reconnects = k.count("reconnect")
        assert reconnects >= 1 and k.index("watchdog") < k.index("reconnect")
        seg = log.segments()
        assert set(np.unique(seg)) == set(range(reconnects + 1))
        rate = log.column("samples/disc_rate", 0, log.n_samples)
        first_after = int(np.argmax(seg == 1))
        assert np.all(rate[first_after] < 0.95 * RATE_RAD_S)  # the watchdog had stopped the discs
        at_speed = [e for e in events(log, "at_speed") if e["segment"] == 1]
        assert len(at_speed) == 1 and at_speed[0]["spin_up_s"] > 0  # and they were spun up again
        stop = events(log, "stop")[-1]
        assert stop["outcome"] == "interrupted" and stop["recorded_s"] > 0.5
        seq = log.column("samples/seq", 0, log.n_samples)
        across = int(seq[first_after] - seq[first_after - 1] - 1)  # the same boot: the numbering goes on
        gaps = [e["missing"] for e in events(log, "gap") if e.get("across_reconnect")]
        assert across > 0 and gaps[0] == across and stop["lost_across_reconnects"] == sum(gaps)
        seg0 = int((seg == 0).sum())
        host = log.column("batches/host_time")
        first_row = log.column("batches/first_row")
        resumed_s = float(host[np.searchsorted(first_row, first_after)]) - trip["t_wall_s"]
        check_first_segment(log, scene, can=link == "can", overrun_rows=summary["rows_overrun"])
        n = log.n_samples
    report(Outcome(
        fault="host stall (SIGSTOP of rig acquire)", link=link_name, order=50 if link == "serial" else 51,
        injected=f"rig acquire stopped (SIGSTOP) for {t_cont - t_stop:.2f} s, then resumed (SIGCONT)",
        detected=f"rig watchdog tripped {latency_s * 1e3:.0f} ms after the stall began (discs commanded to 0); "
                 "session: watchdog event, reconnect, segment 1",
        samples_sent=summary["rows_sent"], samples_stored=n, samples_lost=summary["rows_sent"] - n,
        recovery=f"rows again {resumed_s:.2f} s after the trip; at speed again after {at_speed[0]['spin_up_s']:.2f} s "
                 "of spin-up",
        extra={"rows_overrun": summary["rows_overrun"], "rows_in_segment_0": seg0,
               "rows_lost_across_the_reconnection": across,
               "note": "real time: rows due while the link was full (overrun) or the stream off were never sent"}))


def check_first_segment(log: LogReader, scene, can: bool, overrun_rows: int) -> None:
    """The rows before the stall are the Simulator's (to one count: a real-time session
    commands the scene's own rate at some model time, which perturbs the model by ~1e-12), and
    consecutive but for rows the rig reported it could not send (TX_OVERRUN: a loaded host read
    its link too late), each jump a gap event."""
    seg = log.segments()
    seq = log.column("samples/seq", 0, log.n_samples)[seg == 0]
    missing = int(seq[-1] - seq[0] + 1 - len(seq))
    in_gaps = sum(int(e["missing"]) for e in events(log, "gap") if e["segment"] == 0)
    assert np.all(np.diff(seq) >= 1) and missing == in_gaps <= overrun_rows
    if missing:
        assert any("TX_OVERRUN" in e["message"] for e in events(log, "fault"))
    assert check_rows(log, scene, can=can, counts=1.0, segments={0}) == len(seq)
