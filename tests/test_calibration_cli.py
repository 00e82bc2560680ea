"""`rig calibrate` end to end against `rig mock` (as fast as possible, pty and slcan) of the
shipped calibration scene, as the README and docs/calibration.md run it, recorded sweeps (`--log`,
`--from-log`), calibration files, and `rig reprocess --cal`."""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import subprocess
import tomllib

import h5py
import numpy as np
import pytest
import tomli_w

from calibration_support import DIAGONAL_DEG, check_against_truth, rig_table, scene
from daq.calfile import CalibrationFileError, read_calibration, to_toml_dict, write_calibration
from daq.cli import main
from daq.layout import LogReader
from mock_hw.emulator import EmulatorConfig
from mock_hw.serve import virtual_rig
from mock_support import REPO, RigMockProcess, write_scene

ATTITUDE = f"{DIAGONAL_DEG[0]},{DIAGONAL_DEG[1]}"
SHIPPED_SCENE = REPO / "scenes" / "calibration-tilted.toml"
"""The scene the README's `rig calibrate --port` example is run against (docs/calibration.md)."""


def rig(*args) -> subprocess.CompletedProcess:
    """`rig ARGS...` run in this process (the CLI entry point; no interpreter start-up per call)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse
            code = exc.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def one_line_error(p: subprocess.CompletedProcess, *needles: str) -> None:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and all(n in lines[0] for n in needles), p.stderr


@pytest.fixture(scope="module")
def mock_rig(tmp_path_factory):
    """`rig mock --fast` of the shipped calibration scene, the miscalibrated rig at rest in the
    diagonal pose (one pty, served to one host after another); yields (url, scene table)."""
    tmp = tmp_path_factory.mktemp("calmock")
    table = tomllib.loads(SHIPPED_SCENE.read_text())
    assert (table["motion"]["roll_deg"], table["motion"]["pitch_deg"]) == DIAGONAL_DEG
    mock = RigMockProcess(SHIPPED_SCENE, ["--pty", "--fast"], tmp / "faults.json")
    yield mock.url, table
    mock.stop()


@pytest.fixture(scope="module")
def calibrated(mock_rig, tmp_path_factory):
    """One `rig calibrate --port` run with --log: (result, cal path, log path)."""
    url, _ = mock_rig
    tmp = tmp_path_factory.mktemp("cal")
    cal, log = tmp / "cal.toml", tmp / "sweep.h5"
    p = rig("calibrate", "--port", url, "-o", cal, "--attitude", ATTITUDE, "--dwell-s", "1", "--log", log)
    return p, cal, log


def test_calibrate_through_the_mock_finds_the_scenes_true_values(calibrated, mock_rig):
    p, cal_path, _ = calibrated
    assert p.returncode == 0, p.stderr
    assert f"{cal_path}: calibration of rig SIM-CAL-1 written" in p.stdout
    steps = [line for line in p.stderr.splitlines() if line.startswith("rig calibrate: step ")]
    assert len(steps) == 10 and steps[0].startswith("rig calibrate: step 1/10: discs to +")  # progress
    assert "sweep done" in p.stderr
    cal = read_calibration(cal_path)
    assert cal.serial_number == "SIM-CAL-1" and cal.format_version == 1 and cal.created_utc.endswith("Z")
    assert cal.nominal_radius_m == (0.005, 0.005, 0.005)
    check_against_truth(cal.discs, scene(mock_rig[1]))


def test_the_recorded_sweep_gives_the_same_calibration(calibrated, tmp_path):
    _, cal_path, log_path = calibrated
    with LogReader(log_path) as log:
        assert log.complete and log.rig_info.serial_number == "SIM-CAL-1"
        session = log.attr("session")
        assert session["kind"] == "calibration-sweep" and session["attitude_deg"] == list(DIAGONAL_DEG)
        commands = [e for e in log.events() if e["kind"] == "speed_command"]
        assert [e["disc_rates_rad_s"][0] for e in commands] == session["disc_rates_rad_s"] + [0.0]
    again = tmp_path / "again.toml"
    p = rig("calibrate", "--from-log", log_path, "-o", again)  # the attitude recorded with the sweep
    assert p.returncode == 0, p.stderr
    assert read_calibration(again).discs == read_calibration(cal_path).discs


def test_a_sweep_with_too_few_speeds_is_not_written(mock_rig, tmp_path):
    out = tmp_path / "cal.toml"
    p = rig("calibrate", "--port", mock_rig[0], "-o", out, "--attitude", ATTITUDE, "--speeds", "50,80",
            "--dwell-s", "1.5")
    assert p.returncode == 3 and not out.exists()
    assert "unreliable: disc x: too few speeds: 2 distinct |rate| level(s)" in p.stderr
    assert f"{out} not written" in p.stderr


def test_one_pose_without_attitude_is_not_written(calibrated, tmp_path):
    out = tmp_path / "cal.toml"
    p = rig("calibrate", "--from-log", calibrated[2], "--attitude", "0,0", "-o", out)
    assert p.returncode == 3 and not out.exists() and "scale z, phase z" in p.stderr


def test_calibrate_over_virtual_can(tmp_path):
    table = rig_table(odr_hz=1000.0, serial="CAL-CAN")
    out = tmp_path / "cal.toml"
    with virtual_rig(scene(table), "calibration-test", EmulatorConfig(realtime=False), unbounded=True):
        p = rig("calibrate", "--can", "virtual:calibration-test", "-o", out, "--attitude", ATTITUDE, "--dwell-s", "1")
    assert p.returncode == 0, p.stderr
    check_against_truth(read_calibration(out).discs, scene(table))


def test_a_rig_moving_during_calibration_is_refused(tmp_path):
    motion = {"kind": "sines", "accel_offset_m_s2": [5.66, 5.66, 5.66], "accel_amp_m_s2": [0.0, 0.05, 0.0],
              "accel_freq_hz": [0.0, 0.4, 0.0]}
    mock = RigMockProcess(write_scene(tmp_path / "moving.toml", rig_table(odr_hz=1000.0, motion=motion)),
                          ["--pty", "--fast"], tmp_path / "faults.json")
    try:
        out, log = tmp_path / "cal.toml", tmp_path / "sweep.h5"
        p = rig("calibrate", "--port", mock.url, "-o", out, "--attitude", ATTITUDE, "--dwell-s", "1", "--log", log)
    finally:
        mock.stop()
    assert p.returncode == 3 and not out.exists()
    assert "the rig moved" in p.stderr and log.exists()  # the sweep is kept for diagnosis


def test_user_mistakes_are_one_line_exit_2(calibrated, tmp_path):
    _, cal_path, log_path = calibrated
    one_line_error(rig("calibrate", "--from-log", log_path, "-o", cal_path), str(cal_path), "--overwrite")
    one_line_error(rig("calibrate", "--from-log", tmp_path / "nope.h5", "-o", tmp_path / "c.toml"), "nope.h5")
    one_line_error(rig("calibrate", "--from-log", log_path, "--attitude", "1,2", "--attitude", "3,4",
                       "-o", tmp_path / "c.toml"), "--attitude")
    one_line_error(rig("calibrate", "--port", "/dev/nonexistent-rig", "-o", tmp_path / "c.toml"),
                   "/dev/nonexistent-rig")
    p = rig("calibrate", "--port", "x", "-o", tmp_path / "c.toml", "--dwell-s", "-1")
    assert p.returncode == 2 and "--dwell-s" in p.stderr


# --- calibration files ------------------------------------------------------------------------
def test_calibration_file_round_trip(calibrated, tmp_path):
    cal = read_calibration(calibrated[1])
    path = tmp_path / "copy.toml"
    write_calibration(path, cal)
    assert read_calibration(path) == cal
    with pytest.raises(Exception, match="file exists"):
        write_calibration(path, cal)


def test_a_file_written_before_the_rename_of_its_dwell_rates_still_reads(calibrated, tmp_path):
    """[fit] speeds_rad_s, the former name of disc_rates_rad_s, reads as the same calibration."""
    cal = read_calibration(calibrated[1])
    data = to_toml_dict(cal)
    data["fit"] = {("speeds_rad_s" if k == "disc_rates_rad_s" else k): v for k, v in data["fit"].items()}
    old = tmp_path / "old.toml"
    old.write_text(tomli_w.dumps(data))
    assert "speeds_rad_s" in old.read_text() and read_calibration(old) == cal


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d.update(format_version=2), "format_version: version 2 is not supported"),
    (lambda d: d["disc"]["y"].pop("scale_error"), "[disc.y] scale_error: missing"),
    (lambda d: d["disc"]["z"].update(radius_m="5 mm"), "[disc.z] radius_m: expected a number, got \"5 mm\""),
    (lambda d: d["disc"]["x"].update(radius_sigma_m=-1.0), "[disc.x] radius_sigma_m: must be >= 0"),
    (lambda d: d["fit"].update(colour="red"), "[fit] colour: unknown key"),
    (lambda d: d["fit"].update(reduced_chi2=float("inf")), "[fit] reduced_chi2: expected a finite number or nan"),
    (lambda d: d.update(serial_number=7), "serial_number: expected a string, got 7"),
])
def test_bad_calibration_files_name_the_file_and_key(calibrated, tmp_path, edit, needle):
    data = to_toml_dict(read_calibration(calibrated[1]))
    edit(data)
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(data))
    with pytest.raises(CalibrationFileError) as info:
        read_calibration(bad)
    assert str(info.value).startswith(f"{bad}: ") and needle in str(info.value)


# --- applying a calibration: rig reprocess --cal ------------------------------------------------
@pytest.fixture(scope="module")
def flight_log(mock_rig, tmp_path_factory):
    """`rig sim` of the same (miscalibrated) rig turning on a rate table, discs spinning, with spin
    reversal; and the same run on the ideal rig."""
    tmp = tmp_path_factory.mktemp("flight")
    paths = {}
    for name, ideal in (("run", False), ("ideal", True)):
        motion = {"kind": "rate-table", "steps_rad_s": [0.0, 1.0, -2.0], "axes": "x", "step_s": 3.0, "roll_deg": 10.0}
        table = rig_table(odr_hz=2000.0, serial="SIM-CAL-1", motion=motion)
        table["duration_s"] = 9.0
        table["rig"].update(disc_rate_rad_s=100.0, spin_reversal_period_s=1.0, spin_up_tau_s=0.0)
        if ideal:
            for i, axis in enumerate("xyz"):
                table["sensor"][axis]["scale_error"] = 0.0
                table["disc"][axis].update(radius_m=0.005, encoder_offset_rad=table["rig"]["encoder_offset_rad"][i])
        scene_path = write_scene(tmp / f"{name}.toml", table)
        paths[name] = tmp / f"{name}.h5"
        p = rig("sim", scene_path, "-o", paths[name], "--quiet")
        assert p.returncode == 0, p.stderr
    return paths


def _estimates(path) -> dict:
    with h5py.File(path, "r") as f:
        return {"attrs": dict(f.attrs), **{k: f[f"estimates/demod/{k}"][:] for k in ("t", "accel", "omega")}}


def test_reprocess_with_the_calibration_matches_the_ideal_rig(calibrated, flight_log, tmp_path):
    outs = {}
    for name, src, extra in (("raw", "run", []), ("cal", "run", ["--cal", calibrated[1]]), ("ideal", "ideal", [])):
        outs[name] = tmp_path / f"{name}.est.h5"
        p = rig("reprocess", flight_log[src], "--method", "demod", "-o", outs[name], "--quiet", *extra)
        assert p.returncode == 0, p.stderr
    raw, cal, ideal = (_estimates(outs[k]) for k in ("raw", "cal", "ideal"))
    stored = json.loads(cal["attrs"]["calibration"])
    assert stored["serial_number"] == "SIM-CAL-1" and stored["format_version"] == 1
    assert stored["disc"] == to_toml_dict(read_calibration(calibrated[1]))["disc"]
    assert "calibration" not in raw["attrs"]
    for q in ("accel", "omega"):
        assert np.array_equal(raw["t"], ideal["t"]) and np.array_equal(cal["t"], ideal["t"])
        ok = np.isfinite(ideal[q]).all(axis=1) & np.isfinite(raw[q]).all(axis=1) & np.isfinite(cal[q]).all(axis=1)
        assert ok.sum() > 100
        err_raw = np.sqrt(np.mean(np.sum((raw[q][ok] - ideal[q][ok]) ** 2, axis=1)))
        err_cal = np.sqrt(np.mean(np.sum((cal[q][ok] - ideal[q][ok]) ** 2, axis=1)))
        assert err_raw > 10.0 * err_cal, (q, err_raw, err_cal)


def test_reprocess_refuses_a_calibration_of_another_rig(calibrated, flight_log, tmp_path):
    cal = read_calibration(calibrated[1])
    other = tmp_path / "other.toml"
    write_calibration(other, dataclasses.replace(cal, serial_number="OTHER-9"))
    out = tmp_path / "x.est.h5"
    one_line_error(rig("reprocess", flight_log["run"], "--cal", other, "-o", out),
                   str(other), "calibration is for rig 'OTHER-9', this rig is 'SIM-CAL-1'")
    assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\n")
    one_line_error(rig("reprocess", flight_log["run"], "--cal", bad, "-o", out), str(bad), "format")


# --- rig acquire --cal ----------------------------------------------------------------------------
def test_acquire_applies_the_calibration_to_the_live_estimates(calibrated, mock_rig, tmp_path):
    """The live estimates of `rig acquire --cal` equal `rig reprocess --cal` of the raw log it wrote."""
    cal_path = calibrated[1]
    out, est = tmp_path / "run.h5", tmp_path / "run.est.h5"
    with virtual_rig(scene(mock_rig[1]), "calibration-acquire", EmulatorConfig(realtime=False), unbounded=True):
        p = rig("acquire", "--can", "virtual:calibration-acquire", "--speed", "100", "--duration", "1", "-o", out,
                "--quiet", "--method", "demod", "--cal", cal_path)
    assert p.returncode == 0, p.stderr
    with LogReader(out) as log:
        assert log.attr("calibration") == json.loads(json.dumps(to_toml_dict(read_calibration(cal_path))))
        live = log.estimates("demod")
        raw_rows = log.column("samples/accel")
        angle = log.column("samples/angle")[:, 0]
        disc_rate = log.column("samples/disc_rate")[:, 0]
    assert rig("reprocess", out, "--method", "demod", "--cal", cal_path, "-o", est, "--quiet").returncode == 0
    again = _estimates(est)
    assert len(live["t"]) == len(again["t"]) > 10
    np.testing.assert_allclose(live["accel"], again["accel"], rtol=0, atol=1e-9, equal_nan=True)
    # the log keeps what the rig measured: the DC level (fitted with the gravity harmonic, over
    # the middle of the run, at speed) still holds the bias and the raw scale
    n = len(raw_rows)
    mid = slice(n // 3, n - n // 6)
    design = np.column_stack([np.ones(mid.stop - mid.start), np.cos(angle[mid]), np.sin(angle[mid])])
    dc = np.linalg.lstsq(design, raw_rows[mid, 0], rcond=None)[0][0]
    w = np.mean(disc_rate[mid])
    assert abs(dc + (1 + 0.012) * 0.00515 * w**2 - 0.05) < 0.01


def test_acquire_refuses_a_calibration_of_another_rig(calibrated, mock_rig, tmp_path):
    other = tmp_path / "other.toml"
    write_calibration(other, dataclasses.replace(read_calibration(calibrated[1]), serial_number="OTHER-9"))
    out = tmp_path / "run.h5"
    with virtual_rig(scene(mock_rig[1]), "calibration-refuse", EmulatorConfig(realtime=False), unbounded=True):
        p = rig("acquire", "--can", "virtual:calibration-refuse", "--speed", "100", "--duration", "1", "-o", out,
                "--quiet", "--cal", other)
    one_line_error(p, str(other), "calibration is for rig 'OTHER-9', this rig is 'SIM-CAL-1'")
    assert not out.exists()
