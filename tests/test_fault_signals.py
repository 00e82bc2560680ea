"""`rig acquire` stopped by signals: SIGINT or SIGTERM (the discs stopped, the file complete, the
status of the signal), a second signal soon after the first (the stop hurried, the session's
record still written), SIGKILL (every row received up to the last flush kept). The second signal
and the kill are rows of docs/reliability.md's probe table."""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from acquire_support import (
    ODR_HZ,
    SCENE_RATE,
    AcquireProcess,
    assert_rows_match_simulator,
    kinds,
    rig_mock,
    scene,  # noqa: F401 (the fixture)
)
from daq.cli import main
from daq.layout import LogReader
from fault_support import Probe, report_probe
from mock_support import host_stopped_discs

pytestmark = pytest.mark.timeout(180)


def signalled(scene, tmp_path, signals: list[tuple[int, float]]):
    """A session (as fast as possible) sent each signal once it records, each after the delay
    given with it (the interval between signals: the fault injected); (exit status, stdout,
    stderr, the emulator's summary, samples seen before the first signal)."""
    with rig_mock(scene, tmp_path, "pty") as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600",
                              "-o", str(tmp_path / "run.h5")])
        try:
            seen = int(acq.wait_for(lambda phase, n: phase == "recording" and n >= 3000)["samples"])
            for sig, after_s in signals:
                time.sleep(after_s)
                acq.proc.send_signal(sig)
            rc, stdout, err = acq.finish()
        finally:
            acq.kill()
        _, summary, _ = mock.stop()
    return rc, stdout, err, summary, seen


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_discs_and_closes_a_complete_file(sig, scene, tmp_path):
    out = tmp_path / "run.h5"
    rc, stdout, err, summary, _ = signalled(scene, tmp_path, [(sig, 0.0)])
    assert rc == 128 + sig, err
    assert host_stopped_discs(summary), summary["events"][-3:]
    with LogReader(out) as log:
        assert log.complete
        assert log.n_samples == summary["rows_sent"] >= 3000
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(log.n_samples))
        stop = log.events()[-1]
        assert stop["kind"] == "stop" and stop["outcome"] == "interrupted"
        assert signal.Signals(sig).name in stop["reason"]
        assert stop["recorded_s"] < 600
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3)
    assert "interrupted" in stdout


SECOND_SIGNALS = [(signal.SIGTERM, signal.SIGTERM, 0.01), (signal.SIGINT, signal.SIGINT, 0.06),
                  (signal.SIGTERM, signal.SIGINT, 0.15)]


@pytest.mark.parametrize("first, second, after_s", SECOND_SIGNALS)
def test_a_second_signal_keeps_the_session_record(first, second, after_s, scene, tmp_path):
    """A second signal 10-150 ms after the first (an impatient Ctrl-C) cuts the waits short;
    the session still records the stream's stop and its outcome, prints its summary, stops the
    discs and exits with the status of the first signal."""
    out = tmp_path / "run.h5"
    rc, stdout, err, summary, seen = signalled(scene, tmp_path, [(first, 0.0), (second, after_s)])
    assert rc == 128 + first, err
    assert "Traceback" not in err
    assert host_stopped_discs(summary), summary["events"][-3:]
    assert f"interrupted: {signal.Signals(first).name}" in stdout.strip().splitlines()[-1]
    with LogReader(out) as log:
        assert log.complete
        k = kinds(log)
        assert "stream_stop" in k and k[-1] == "stop"
        stop = log.events()[-1]
        assert stop["outcome"] == "interrupted" and signal.Signals(first).name in stop["reason"]
        assert stop["samples"] == log.n_samples >= seen
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(log.n_samples))
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3)
        n = log.n_samples
    names = [signal.Signals(s).name for s in (first, second)]
    report_probe(Probe(input=f"`rig acquire` sent {names[0]}, then {names[1]} {after_s * 1e3:.0f} ms later",
                       outcome=f"exit {rc}: {stdout.strip().splitlines()[-1].replace(str(out), 'run.h5')}",
                       kept=f"{n} rows, all true; file complete with stream_stop and stop events; discs commanded "
                            "to 0", order=60 + SECOND_SIGNALS.index((first, second, after_s))))


def test_sigkill_leaves_every_sample_up_to_a_second_before_the_kill(scene, tmp_path, capsys):
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        try:
            acq.wait_for(lambda phase, n: n > 0)  # the file exists
            with LogReader(out) as follower:
                while True:  # follow the file's growth (SWMR reader)
                    follower.refresh()
                    seen = follower.n_samples
                    if seen >= 2 * ODR_HZ:
                        break
                    time.sleep(0.02)  # polling period of the follower
            acq.proc.send_signal(signal.SIGKILL)
            t_kill = time.time()
            acq.proc.wait()
        finally:
            acq.kill()
        mrc, summary, _ = mock.stop()
    # the emulator saw the link close with the discs commanded: its own safe stop stopped them
    assert summary["discs_stopped"]
    with LogReader(out) as log:
        assert not log.complete
        n = log.n_samples
        assert n >= seen
        host_time = log.column("batches/host_time")
        last_row = log.column("batches/first_row")[-1] + log.column("batches/n_rows")[-1]
        lag_s = t_kill - float(host_time[-1])
        assert lag_s <= 1.0  # rows received up to 1 s before the kill are there
        assert last_row <= n
        assert np.all(np.diff(log.column("samples/seq", 0, n)) == 1)  # real time: from the stream's start on
        assert_rows_match_simulator(log, scene, (SCENE_RATE,) * 3, counts=1.0)
    assert main(["inspect", str(out)]) == 0
    assert "INCOMPLETE" in capsys.readouterr().out
    report_probe(Probe(input="SIGKILL of `rig acquire` mid-run (real time, 2000 rows/s)",
                       outcome="killed; the emulator's own safe stop stopped the discs",
                       kept=f"{n} rows, all true: every row received until {lag_s:.2f} s before the kill "
                            "(the last flush); file readable, complete = false", order=63))
