"""`rig acquire` live: a second process follows the file while it is written, the status line,
periodic spin reversals feeding the estimator's rate from DC, and the live plot (headless)."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from acquire_support import AcquireProcess, rig_mock
from daq.cli import main
from daq.layout import LogReader
from mock_support import REPO, host_stopped_discs, scene_table, write_scene

OMEGA_RAD_S = (0.1, -0.2, 0.15)


def test_inspect_follows_a_live_acquisition(tmp_path):
    """`rig inspect --follow` watches the file grow; once the acquisition is stopped it prints the
    summary of the complete file."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0))
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(out)])
        follower = None
        try:
            acq.wait_for(lambda phase, n: phase == "recording")
            env = {**os.environ, "PYTHONPATH": str(REPO)}
            follower = subprocess.Popen(
                [sys.executable, "-m", "daq.cli", "inspect", str(out), "--follow", "--interval", "0.1",
                 "--idle-timeout", "1.0"], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            seen = b""
            while len(set(re.findall(rb"\rsamples (\d+)", seen))) < 3:  # it sees the file grow
                chunk = os.read(follower.stdout.fileno(), 4096)
                assert chunk, follower.stderr.read().decode()
                seen += chunk
            acq.proc.send_signal(signal.SIGINT)
            rc, _, err = acq.finish()
            rest, f_err = follower.communicate(timeout=30)
        finally:
            acq.kill()
            if follower is not None and follower.poll() is None:
                follower.kill()
        mock.stop()
    assert rc == 130, err
    assert follower.returncode == 0, f_err.decode()
    f_out = (seen + rest).decode()
    progress = [int(m) for m in re.findall(r"\rsamples (\d+)", f_out)]
    with LogReader(out) as log:
        n = log.n_samples
        assert log.complete
    assert progress == sorted(progress) and progress[0] < n and progress[-1] == n
    assert re.search(rf"^samples\s+{n}\s", f_out, re.M)  # the summary of the closed file
    assert "complete" in f_out and "INCOMPLETE" not in f_out
    status = [line for line in acq.lines if line.startswith("rig acquire: recording")]
    assert status and all(re.search(r"samples \d+ .* gaps 0 \(0 lost\)  crc 0 .*disc\s+\+\d+\.\d", s)
                          for s in status)


def test_reversals_flip_the_discs_and_give_the_rate_from_dc(tmp_path, capsys):
    table = scene_table(odr_hz=1000.0, spin_up_tau_s=0.05)
    table["motion"] = {"kind": "constant", "omega_rad_s": list(OMEGA_RAD_S)}
    table["disc"] = {a: {} for a in "xyz"}
    table["sensor"] = {a: {"bias_m_s2": b, "noise_var_m2_s4": 1e-4} for a, b in zip("xyz", (0.05, -0.03, 0.02))}
    scene = write_scene(tmp_path / "scene.toml", table)
    out = tmp_path / "run.h5"
    # real time: a command takes effect as it would on a rig, not behind a link's worth of rows
    with rig_mock(scene, tmp_path, "pty", fast=False) as mock:
        rc = main(["acquire", "--port", mock.url, "--speeds", "100,-100,100", "--duration", "5",
                   "--reversal-period", "1.5", "--method", "kalman", "-o", str(out), "--quiet"])
        assert rc == 0, "".join(capsys.readouterr())
        _, summary, _ = mock.stop()
    assert host_stopped_discs(summary)
    with LogReader(out) as log:
        commands = [e for e in log.events() if e["kind"] == "speed_command"]
        assert [c["reason"] for c in commands] == ["start", "reversal", "reversal", "reversal", "stop"]
        start = np.array(commands[0]["rates_rad_s"])
        np.testing.assert_array_equal(commands[1]["rates_rad_s"], -start)
        np.testing.assert_array_equal(commands[2]["rates_rad_s"], start)
        np.testing.assert_array_equal(commands[3]["rates_rad_s"], -start)
        rate = log.column("samples/disc_rate")
        at = np.flatnonzero(np.all(np.abs(rate - start) <= 2, axis=1))[0]
        flips = np.sum(np.diff(np.signbit(rate[at:]).astype(int), axis=0) != 0, axis=0)
        np.testing.assert_array_equal(flips, [3, 3, 3])  # each disc turned round three times
        est = log.estimates("kalman")
    ok = np.all(np.isfinite(est["omega"]), axis=1) & (est["valid"] == 1)
    assert ok.sum() > 100  # rate from DC once a reversal calibrated each disc's bias
    assert est["t"][ok][0] > commands[1]["t_s"] - 0.1  # the fixed-lag estimate sees lag_s (0.03 s) ahead
    np.testing.assert_allclose(np.median(est["omega"][ok], axis=0), OMEGA_RAD_S, atol=0.01)


@pytest.fixture
def agg(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg", force=True)


def test_live_plot_follows_a_session_headless(agg, tmp_path, capsys, monkeypatch):
    from daq import plotting

    made = []

    class Recording(plotting.LivePlot):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

    monkeypatch.setattr(plotting, "LivePlot", Recording)
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0))
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        rc = main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "2", "-o", str(out),
                   "--quiet", "--plot", "--method", "quarter-turn"])
        out_err = capsys.readouterr()
        assert rc == 0, "".join(out_err)
        mock.stop()
    # headless: said so, and recorded anyway
    assert "--plot: no window can be shown (matplotlib backend agg" in out_err.err.lower()
    (plot,) = made
    assert plot.draws >= 2  # while recording, and the final state
    t, accel = plot.accel_lines[0].get_data()
    with LogReader(out) as log:
        rows_t = log.column("samples/t")
        rows_a = log.column("samples/accel")
    assert len(t) > 100 and rows_t[-1] - t[-1] < 0.01  # up to the last rows
    # what is drawn are recorded rows, the latest window of them
    i = np.searchsorted(rows_t, t)
    np.testing.assert_array_equal(rows_t[i], t)
    np.testing.assert_array_equal(rows_a[i, 0], accel)
    assert t[-1] - t[0] <= plot.window_s
