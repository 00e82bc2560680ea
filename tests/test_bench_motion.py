"""The real-motion benchmark: the in-band metric and the error spectrum on errors whose answer is
known, the benchmark on a short quick run (every configuration scored against quarter-turn, a
self-tuned method's latency on the scene's own step test, the disc-rate trade), a scene whose
record is absent, and the offline column of the latency charts."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from bench import charts, inband, realmotion
from bench.configs import config
from bench.motion_report import scene_table
from bench.realmotion import MotionScene, run_motion
from bench.scenes import build_scene, simulate
from bench_support import shorten_motion
from daq.cli import main
from estimator import Estimates, method_specs

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flight():
    return simulate("flight", build_scene("flight", {"duration_s": 8.0}))


def _estimates(t, accel, valid=None) -> Estimates:
    n = len(t)
    return Estimates(t, accel, np.full((n, 3), np.nan), np.ones(n, bool) if valid is None else valid,
                     np.zeros(n, np.uint32))


def _sine(t, amp, f_hz):
    return amp * np.sin(2 * np.pi * f_hz * t)


def test_in_band_error_keeps_what_lies_below_the_band_edge_and_nothing_above(flight):
    t = np.arange(0.0, flight.duration_s, 0.01)
    truth = flight.truth_accel_m_s2(t)
    err = np.column_stack([_sine(t, 0.1, 2.0) + _sine(t, 0.3, 30.0), np.full(len(t), 0.05), _sine(t, 0.02, 1.0)])
    valid = ~((t >= 3.0) & (t < 3.5))  # a gap: neither run scores within EDGE_S of it
    est = _estimates(t, truth + err, valid)
    ref_err = _sine(t, 0.2, 1.0)[:, None] + np.column_stack([_sine(t, 1.0, 30.0), np.zeros((len(t), 2))])
    ref = _estimates(t, truth + ref_err)

    assert inband.band_edge_hz(flight) == pytest.approx(100.0 / (4 * math.pi))
    got = inband.compare(flight, est, ref)
    expected = np.array([0.1 / math.sqrt(2), 0.05, 0.02 / math.sqrt(2)])
    np.testing.assert_allclose(got.rms_m_s2, expected, rtol=0.03)
    np.testing.assert_allclose(got.reference_rms_m_s2, 0.2 / math.sqrt(2), rtol=0.03)  # 30 Hz left out
    np.testing.assert_allclose(got.ratio, expected / (0.2 / math.sqrt(2)), rtol=0.05)
    # scored: grid 1 s .. duration - 1 s, less the gap and EDGE_S either side of it
    e = inband.EDGE_S
    span = flight.duration_s - 2.0
    assert got.coverage == pytest.approx((span - (0.5 + 0.01 + 2 * e)) / span, abs=0.01)


def test_error_spectrum_peaks_at_the_error_and_integrates_to_its_variance(flight):
    t = np.arange(0.0, flight.duration_s, 1.0 / inband.GRID_HZ)  # on the grid: nothing from interpolation
    est = _estimates(t, flight.truth_accel_m_s2(t) + _sine(t, 0.1, 10.0)[:, None])
    f, psd = inband.error_psd(flight, est)
    assert psd.shape == (len(f), 3)
    assert np.all(np.abs(f[np.argmax(psd, axis=0)] - 10.0) <= f[1])
    np.testing.assert_allclose(psd.sum(axis=0) * f[1], 0.1 ** 2 / 2, rtol=0.1)


def test_the_real_motion_benchmark_scores_every_configuration_against_quarter_turn(monkeypatch):
    shorten_motion(monkeypatch, step_at_s=5.0)  # after kalman's 4 s warm-up
    res = run_motion([config("quarter-turn"), config("kalman"), config("strapdown")], quick=True, progress=False)
    scenes = [s.name for s in realmotion.MOTION_SCENES if s.missing() is None]
    assert [r["scene"] for r in res.records] == [s for s in scenes for _ in range(3)]
    for r in res.records:
        assert r["duration_s"] == 6.0 and 0.0 < r["coverage"] <= 1.0 and r["samples_per_s"] > 0
        assert r["band_edge_hz"] == pytest.approx(100.0 / (4 * math.pi))
        assert all(math.isfinite(v) and v > 0 for v in r["inband_rms_axes_m_s2"] + r["fullband_ratio_axes"])
    by = {(r["label"], r["scene"]): r for r in res.records}
    for scene in scenes:
        qt = by["quarter-turn", scene]
        assert qt["inband_ratio_axes"] == [1.0, 1.0, 1.0] and qt["fullband_ratio_axes"] == [1.0, 1.0, 1.0]
        assert qt["latency_s"] == pytest.approx(0.063, abs=0.006)  # 3/8 turn after the turn's middle
        # the self-tuned filter's latency, from the step added to this scene's own motion
        assert 0.05 < by["kalman", scene]["latency_s"] < 0.5
        assert by["strapdown", scene]["latency_s"] < 0.002
    assert set(res.psd) == {s for s in scenes if s in realmotion.PSD_SCENES}
    for entries in res.psd.values():
        assert {"truth", "quarter-turn", "kalman", "strapdown"} <= set(entries)
    trade = {(r["label"], r["disc_rate_rad_s"]): r for r in res.trade}
    assert set(trade) == {(m, w) for m in ("quarter-turn", "demod K=1") for w in (100.0, 200.0)}
    full_scale = 78.4532
    for (label, w), r in trade.items():
        assert r["radius_m"] * w * w == pytest.approx(realmotion.RANGE_SHARE * full_scale)
        assert r["band_edge_hz"] == pytest.approx(w / (4 * math.pi))
    lines = scene_table([r for r in res.records if r["scene"] == scenes[0]])
    assert len(lines) == 2 + 3 and lines[2].startswith("| quarter-turn | ")


def test_a_scene_whose_record_is_absent_is_skipped_with_a_message(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(realmotion, "SCENES_DIR", tmp_path)  # where the record's relative path finds nothing
    message = MotionScene("real-flight").missing()
    assert message.startswith("real-flight: skipped: ") and "px4_sample_auav_x21_250hz.csv" in message
    scenes, skipped = realmotion.scenes_here()
    assert "real-flight" not in [s.name for s in scenes] and skipped == [message]
    assert MotionScene("flight", 7).missing() is None

    shorten_motion(monkeypatch)
    monkeypatch.setattr("bench.real_flight.real_flight_configs", lambda: [(config("quarter-turn"), "reference")])
    out = tmp_path / "docs"
    assert main(["bench", "--real-flight", "--quick", "--quiet", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip() == f"rig bench: {message}"
    doc = (out / "real-flight.md").read_text()
    assert message in doc and "## flight-101" in doc and "| quarter-turn | reference | " in doc
    assert (out / "real-flight-error-psd.png").read_bytes()[:4] == b"\x89PNG"


def test_an_offline_method_sits_right_of_every_live_one_on_the_latency_chart():
    specs = method_specs()
    records = [{"method": s.name, "label": s.name, "latency_s": 0.01 * (i + 1) if s.causal else math.nan,
                "rms_error_m_s2": 0.1 / (i + 1)} for i, s in enumerate(specs)]
    assert any(not s.causal for s in specs)
    fig, ax = plt.subplots()
    charts._panel(ax, records, charts.LATENCY)
    xs = {c.get_label(): c.get_offsets()[:, 0] for c in ax.collections}
    plt.close(fig)
    live = max(x for s in specs if s.causal for x in xs[s.name])
    assert all(xs[s.name].min() > live for s in specs if not s.causal)
    fig, ax = plt.subplots()  # on the throughput chart a missing figure is left out, not put aside
    charts._panel(ax, [dict(r, samples_per_s=r["latency_s"]) for r in records], charts.THROUGHPUT)
    assert {c.get_label() for c in ax.collections} == {s.name for s in specs if s.causal}
    plt.close(fig)

