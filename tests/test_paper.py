"""The paper's Table 1 claim end to end: `rig sim` of the Table 1 scene, `rig reprocess` with the
quarter-turn method and the strapdown baseline, estimates against the log's truth. Also the
reproduction script (scripts/paper_figures) run short."""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from daq.cli import main
from daq.layout import LogReader, read_estimates
from mock_hw.model import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "paper-table1.toml"
FIGURES = ("paper-accel.png", "paper-error.png", "paper-noise.png", "paper-sample-indices.png", "paper-rate.png")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def errors(est: dict, t_truth: np.ndarray, truth: np.ndarray):
    """(t, error) of the valid estimates; truth is given at the sample instants, so it is interpolated
    to the estimate times (means of sample times)."""
    ok = est["valid"].astype(bool)
    t = est["t"][ok]
    ref = np.column_stack([np.interp(t, t_truth, truth[:, i]) for i in range(3)])
    return t, est["accel"][ok] - ref, ok


@pytest.fixture(scope="module")
def table1(tmp_path_factory):
    d = tmp_path_factory.mktemp("table1")
    log, est = d / "run.h5", d / "run.est.h5"
    assert main(["sim", str(SCENE), "-o", str(log), "--quiet"]) == 0
    assert main(["reprocess", str(log), "--method", "quarter-turn", "--method", "strapdown", "-o", str(est),
                 "--quiet"]) == 0
    with LogReader(log) as r:
        t_s, accel, _ = r.truth()
    return {"n_samples": len(t_s),
            "quarter-turn": errors(read_estimates(est, "quarter-turn"), t_s, accel),
            "strapdown": errors(read_estimates(est, "strapdown"), t_s, accel)}


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


def test_the_scene_is_table_1(scene):
    """The acceptance numbers below presume the paper's setting."""
    assert scene.duration_s == 60.0 and scene.rig.quarter_turn
    assert scene.rig.disc_rates_rad_s == (100.0, 100.0, 100.0)
    assert [s.bias_m_s2 for s in scene.sensors] == [0.2, -0.5, 0.5]
    assert [s.drift_m_s3 for s in scene.sensors] == [0.002, 0.005, 0.003]
    assert [s.noise_var_m2_s4 for s in scene.sensors] == [0.01, 0.01, 0.01]


def test_one_two_disc_estimate_per_turn(table1, scene):
    _, _, ok = table1["quarter-turn"]
    turns = scene.duration_s * scene.rig.disc_rates_rad_s[0] / (2 * math.pi)
    assert len(ok) == pytest.approx(turns, abs=2)
    assert ok.mean() >= 0.99


def test_two_disc_error_variance_is_sigma2_over_4(table1, scene):
    """Each body axis is seen by the two discs not about it; two half-differences of noise sigma^2,
    averaged: (sigma_a^2 + sigma_b^2) / 8 = sigma^2 / 4 (eq 44)."""
    _, e, _ = table1["quarter-turn"]
    var = [s.noise_var_m2_s4 for s in scene.sensors]
    expected = np.array([sum(var[d] for d in range(3) if d != a) / 8 for a in range(3)])
    assert expected == pytest.approx(0.0025)
    ratio = e.var(axis=0, ddof=1) / expected
    assert np.all(np.abs(ratio - 1) <= 0.15), ratio


def test_two_disc_estimate_has_no_residual_bias(table1):
    _, e, _ = table1["quarter-turn"]
    assert np.all(np.abs(e.mean(axis=0)) < 0.01), e.mean(axis=0)


def test_strapdown_baseline_carries_bias_and_drift(table1, scene):
    t, e, ok = table1["strapdown"]
    assert len(ok) == table1["n_samples"] and ok.all()
    assert np.all(np.abs(e).mean(axis=0) >= 0.2), np.abs(e).mean(axis=0)
    bias = np.array([s.bias_m_s2 for s in scene.sensors])
    drift = np.array([s.drift_m_s3 for s in scene.sensors])
    np.testing.assert_allclose(e.mean(axis=0), bias + drift * t.mean(), atol=0.01)


def test_reproduction_script_runs_short(tmp_path):
    out = tmp_path / "docs"
    proc = subprocess.run([str(ROOT / "scripts" / "paper_figures"), "--out", str(out), "--duration", "5",
                           "--work", str(tmp_path / "work")], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    doc = (out / "paper-reproduction.md").read_text()
    assert "--duration 5" in doc
    # quarter-turn samples at theta = k pi/2 from t = 0: those before 5 s at 100 rad/s
    n_samples = math.ceil(5.0 / (0.5 * math.pi / 100.0))
    assert f"{n_samples} samples in 5 s" in doc
    for name in FIGURES:
        png = out / "figures" / name
        assert png.read_bytes()[:8] == PNG_SIGNATURE
        assert png.stat().st_size > 20_000
        assert f"(figures/{name})" in doc
    assert (tmp_path / "work" / "table1.est.h5").is_file()
