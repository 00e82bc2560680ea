"""rig bench: the Pareto front against brute force, group delay and settling against closed forms,
the Cramer-Rao bound against an efficient estimator's and the fixed sensors' actual error, the
step test against its definition, and the command's outputs and user errors."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import bench.benchmark as benchmark
from bench.configs import config
from bench.metrics import crb_m2_s4, group_delay_s, rms, scored, settling_s
from bench.pareto import pareto_front
from bench.runner import run_config
from bench.scenes import STEP_AFTER_S, STEP_AT_S, STEP_M_S2, build_scene, simulate, standard_step_test
from bench_support import shorten_motion
from daq.cli import main
from rigcore.constants import STANDARD_GRAVITY_M_S2

REQUIRED = {"method", "params", "scene", "samples_per_s", "latency_s", "rms_error_m_s2", "crb_ratio",
            "settling_s", "machine"}


def _dominated(i, a, b) -> bool:
    return any(a[j] <= a[i] and b[j] <= b[i] and (a[j] < a[i] or b[j] < b[i]) for j in range(len(a)))


@pytest.mark.parametrize("seed", range(5))
def test_pareto_front_is_exactly_the_undominated_points(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, 12, 40).astype(float), rng.integers(0, 12, 40).astype(float)
    a[3] = np.nan
    front = set(pareto_front(a, b).tolist())
    expected = {i for i in range(len(a)) if np.isfinite(a[i]) and not _dominated(i, a, b)}
    # ties on both costs: one representative suffices
    assert front <= expected and {(a[i], b[i]) for i in front} == {(a[i], b[i]) for i in expected}


def test_group_delay_and_settling_of_a_pure_delay_and_a_ramp():
    dt, end = 0.01, STEP_AT_S + 3.0
    t = np.arange(0.0, end, dt)
    delay = 0.12
    resp = np.repeat((t >= STEP_AT_S + delay - 1e-9)[:, None].astype(float), 3, axis=1)
    assert group_delay_s(t, resp, end) == pytest.approx(delay, abs=1e-9)
    assert settling_s(t, resp) == pytest.approx(delay, abs=1e-9)
    # linear ramp over W, sampled every dt and held: the sum of dt (1 - k dt / W) for k = 0..floor(W/dt),
    # about W/2 + dt/2; settles at the first sample past 0.98 W
    w = 0.505
    k = math.floor(w / dt)
    ramp = np.clip((t - STEP_AT_S) / w, 0.0, 1.0)[:, None] * np.ones(3)
    assert group_delay_s(t, ramp, end) == pytest.approx(dt * (k + 1) - dt * dt * k * (k + 1) / (2 * w), abs=1e-9)
    assert settling_s(t, ramp) == pytest.approx(math.ceil(0.98 * w / dt - 1e-9) * dt, abs=1e-9)
    # a response that never settles into the band
    wobbly = ramp + 0.05 * np.sin(40 * t)[:, None]
    assert math.isnan(settling_s(t, wobbly))


def test_the_step_test_adds_a_sharp_step_to_the_same_samples():
    test = standard_step_test(4000.0)
    bg, st = test.background, test.stepped
    assert bg.duration_s == st.duration_s == STEP_AT_S + STEP_AFTER_S
    t = bg.samples.t_s
    np.testing.assert_array_equal(t, st.samples.t_s)
    np.testing.assert_array_equal(bg.samples.angle_rad, st.samples.angle_rad)
    # the fixed twins read each body axis: the same noise, plus exactly the step from STEP_AT_S on
    diff = st.fixed_accel_m_s2 - bg.fixed_accel_m_s2
    assert np.all(diff[t < STEP_AT_S] == 0.0)
    np.testing.assert_allclose(diff[t >= STEP_AT_S], STEP_M_S2, atol=1e-12)
    g = STANDARD_GRAVITY_M_S2
    probe = np.array([STEP_AT_S - 1e-4, STEP_AT_S])
    np.testing.assert_allclose(st.truth_accel_m_s2(probe) - bg.truth_accel_m_s2(probe), [[0, 0, 0], [1, 1, 1]])
    assert np.allclose(bg.truth_accel_m_s2(probe), [0.0, 0.0, g]) and bg.scene.sensors[0].noise_var_m2_s4 > 0


def test_latency_on_a_step_test_is_the_methods_own_delay():
    """Linear methods respond to the step alone, whatever the noise: strapdown's 10 ms means lag by one
    bin; demod's window of K turns centred on its instant is available half a window later."""
    test = standard_step_test(4000.0)
    delay, settle = benchmark.latency(config("strapdown", rate_hz=100.0), test)
    assert delay == pytest.approx(0.010, abs=0.0015) and settle == pytest.approx(0.010, abs=0.0015)
    delay, _ = benchmark.latency(config("demod", window_turns=2), test)
    half_window = 2 * math.pi / 100.0
    assert half_window < delay < half_window + 0.015  # plus at most one output interval and the block


@pytest.fixture(scope="module")
def white():
    return simulate("white", build_scene("white-noise-4k", {"duration_s": 20.0}))


def test_strapdown_reaches_the_bound_of_its_own_samples(white):
    """Fixed sensors read sigma^2 per sample: the bound for one sample, and for a 10 ms mean of 40."""
    for cfg in (config("strapdown"), config("strapdown", rate_hz=100.0)):
        err, valid = scored(run_config(cfg, white).estimates, white)
        ratio = float(np.mean(err * err)) / crb_m2_s4(cfg, white, math.nan)
        assert valid == 1.0 and ratio == pytest.approx(1.0, abs=0.06)


def test_demod_on_white_noise_is_near_the_bound_and_quarter_turn_far_above_it(white):
    """The bound sigma^2/N over K turns of 4 kHz samples: the full least-squares fit is close to it,
    the paper's four samples a turn sit about N/4 = 63 times above the bound of a one-turn span."""
    demod = config("demod", window_turns=4)
    err, _ = scored(run_config(demod, white).estimates, white)
    n = 4 * 4000 * 2 * math.pi / 100
    assert crb_m2_s4(demod, white, math.nan) == pytest.approx(0.01 / n, rel=1e-9)
    assert 0.8 < float(np.mean(err * err)) / (0.01 / n) < 1.5
    qt = config("quarter-turn")
    err_q, _ = scored(run_config(qt, white).estimates, white)
    ratio = float(np.mean(err_q * err_q)) / crb_m2_s4(qt, white, math.nan)
    assert 50 < ratio < 90
    assert float(rms(err_q)) == pytest.approx(0.05, rel=0.15)  # sigma / 2: the paper's sigma^2/4


@pytest.fixture()
def small_plan(monkeypatch):
    """A two-configuration, short-scene benchmark (the full grid is for the command itself)."""
    cfgs = [config("demod", window_turns=1), config("strapdown", rate_hz=100.0)]
    scenes = (("white-noise-4k", 3.0), ("quadcopter", 3.0), ("paper-table1", 5.0))
    monkeypatch.setattr(benchmark, "plan", lambda quick: benchmark.BenchPlan(quick, 2, cfgs, scenes, 1.0))
    shorten_motion(monkeypatch)


def test_rig_bench_writes_results_charts_and_summary(small_plan, tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--quiet", "-o", str(out), "--figures", str(tmp_path / "fig")]) == 0
    results = json.loads((out / "results.json").read_text())
    records = results["standard"]
    assert len(records) == 2 * 3
    for r in records:
        assert REQUIRED <= set(r)
        assert r["machine"]["cpu_count"] >= 1 and r["machine"]["platform"]
        assert r["samples_per_s"] > 0 and r["rms_error_m_s2"] is None or r["rms_error_m_s2"] >= 0
    by = {(r["method"], r["scene"]): r for r in records}
    # the 10 ms means of the fixed sensors lag a step by one bin (10 ms, within the feed's resolution)
    assert by[("strapdown", "white-noise-4k")]["latency_s"] == pytest.approx(0.010, abs=0.0015)
    motion = results["real_motion"]
    scenes = {r["scene"] for r in motion["records"]}
    assert "flight-101" in scenes and len(motion["records"]) == 2 * len(scenes)
    assert {(r["label"], r["disc_rate_rad_s"]) for r in motion["disc_rate_trade"]} == {
        (label, w) for label in ("quarter-turn", "demod K=1") for w in (100.0, 200.0)}
    charts = ["bench-accuracy-throughput.png", "bench-accuracy-latency.png", "bench-inband-throughput.png",
              "bench-inband-latency.png", "bench-error-psd.png", "bench-disc-rate.png"]
    for name in charts:
        assert (tmp_path / "fig" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (out / "summary.md").read_text()
    assert "machine:" in summary and "quadcopter" in summary
    assert "# Real motion" in summary and "## flight-101" in summary and "## Disc rate and radius" in summary
    assert "results.json: written" in capsys.readouterr().out
    # a second run does not replace the first unless told
    args = ["bench", "--quick", "--quiet", "-o", str(out), "--figures", str(tmp_path / "fig")]
    assert main(args) == 2
    assert "file exists, from an earlier run (use --overwrite" in capsys.readouterr().err
    assert (out / "summary.md").read_text() == summary
    assert main([*args, "--overwrite"]) == 0
    assert "--overwrite" in (out / "summary.md").read_text()  # the command that made it


def test_rig_bench_output_that_is_a_file_is_a_user_error(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    assert main(["bench", "--quick", "-o", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "-o" in err and str(f) in err
