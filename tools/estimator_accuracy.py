"""Accuracy of every estimator against the Simulator's truth on the shipped scenes: the numbers
docs/estimators.md quotes (Table 1, the Cramer-Rao bound, demod against quarter-turn on the
same data, bias and drift over 600 s, rate from the DC level with spin reversal and with an
at-rest calibration only, the trend terms' cost and what they keep out, spin reversal with a
drifting bias). Deterministic (seeded scenes); takes a few minutes. `scripts/estimator_accuracy`."""
from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from estimator import Estimates, Inputs, make_estimator, method_spec
from mock_hw.model import SimBlock, Simulator, load_scene
from rigcore.batch import SampleBatch

ROOT = Path(__file__).resolve().parents[1]
SIGMA2 = 0.01


def simulate(name, duration_s=None, reversal_s=None):
    scene = load_scene(ROOT / "scenes" / f"{name}.toml")
    if duration_s:
        scene = scene.with_overrides(duration_s=duration_s)
    if reversal_s is not None:
        scene = dataclasses.replace(scene, rig=dataclasses.replace(scene.rig, spin_reversal_period_s=reversal_s))
    sim = Simulator(scene)
    return sim.rig_info(), sim.next_until(scene.duration_s)


def modified(name, duration_s, motion=None, sensors=None):
    """A shipped scene with some [motion] keys and every sensor's keys replaced."""
    scene = load_scene(ROOT / "scenes" / f"{name}.toml").with_overrides(duration_s=duration_s)
    if motion:
        scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **motion))
    if sensors:
        scene = dataclasses.replace(scene, sensors=tuple(dataclasses.replace(x, **sensors) for x in scene.sensors))
    sim = Simulator(scene)
    return sim.rig_info(), sim.next_until(scene.duration_s)


def inputs(method: str, block: SimBlock) -> SampleBatch:
    """The batch of the accelerometers `method` declares it reads: the discs, or the fixed ones."""
    if method_spec(method).inputs is Inputs.FIXED:
        s = block.samples
        return SampleBatch(s.t_s, block.fixed_accel_m_s2, s.angle_rad, s.disc_rate_rad_s, s.seq)
    return block.samples


def run(method, rig, block, **params):
    batch = inputs(method, block)
    est = make_estimator(method, rig, **params)
    return Estimates.concat([est.update(batch.slice(i, i + 65536)) for i in range(0, len(batch), 65536)]
                            + [est.finish()])


def truth(block, t):
    tt = block.samples.t_s
    a = np.stack([np.interp(t, tt, block.truth_accel_m_s2[:, k]) for k in range(3)], 1)
    w = np.stack([np.interp(t, tt, block.truth_omega_rad_s[:, k]) for k in range(3)], 1)
    return a, w


def accel_err(est, block):
    return (est.accel_m_s2 - truth(block, est.t_s)[0])[est.valid]


def fmt(v):
    return "[" + ", ".join(f"{x:.3g}" for x in np.atleast_1d(v)) + "]"


def settled(block, est, hold_s=3.8, ahead_s=4 * math.pi / 100 + 0.01):
    tt, om = block.samples.t_s, block.truth_omega_rad_s
    ch = tt[1:][np.any(np.diff(om, axis=0) != 0.0, axis=1)]
    t = est.t_s
    return (np.searchsorted(ch, t - hold_s, side="right") == np.searchsorted(ch, t + ahead_s, side="right")) & (t > 9)


def rate_line(label, rig, block, method="demod", **params):
    est = run(method, rig, block, **params)
    err = est.omega_rad_s - truth(block, est.t_s)[1]
    m = settled(block, est)
    good = m & np.isfinite(err).all(1)
    rms = np.sqrt((err[good] ** 2).mean(0))
    print(f"{label}: RMS rate error once settled {fmt(rms)} rad/s (max {fmt(np.abs(err[good]).max(0))}), "
          f"{good.sum()} of {m.sum()} settled estimates valid")
    return est, err, good


def table1() -> None:
    print("== paper-table1 (60 s, quarter-turn sampling, Table 1 errors)")
    rig, block = simulate("paper-table1")
    e = accel_err(run("quarter-turn", rig, block), block)
    print(f"quarter-turn: error variance per axis {fmt(e.var(0))} (sigma^2/4 = {SIGMA2 / 4:g}), ratio "
          f"{fmt(e.var(0) / (SIGMA2 / 4))}, mean error {fmt(e.mean(0))} m/s^2")
    for m in ("demod",):
        e = accel_err(run(m, rig, block), block)
        print(f"{m} (4 turns, on the same quarter-turn samples): error variance {fmt(e.var(0))}, mean {fmt(e.mean(0))}")
    e = accel_err(run("strapdown", rig, block), block)
    print(f"strapdown: mean |error| per axis {fmt(np.abs(e).mean(0))} m/s^2, mean error {fmt(e.mean(0))}")


def white_noise() -> None:
    print("\n== white-noise-4k (extended to 240 s; sigma^2 = 0.01, 4000 samples/s, 100 rad/s)")
    rig, block = simulate("white-noise-4k", duration_s=240.0)
    for turns, trend in ((1, False), (4, False), (4, True)):
        period = turns * 2 * math.pi / 100.0
        e = accel_err(run("demod", rig, block, window_turns=turns, trend=trend, rate_hz=1 / period), block)
        n = turns * 2 * math.pi / 100.0 * 4000
        print(f"demod K={turns} trend={trend}: variance / (sigma^2/N, N = {n:.0f}) = {fmt(e.var(0) / (SIGMA2 / n))}"
              f" over {len(e)} windows")
    qt = accel_err(run("quarter-turn", rig, block), block)
    dm = accel_err(run("demod", rig, block, window_turns=1, rate_hz=100 / (2 * math.pi)), block)
    print(f"same raw data, one turn each: quarter-turn variance {fmt(qt.var(0))}, demod {fmt(dm.var(0))}, "
          f"ratio {fmt(qt.var(0) / dm.var(0))}")
    for m in ("kalman", "smoother"):
        e = accel_err(run(m, rig, block), block)
        print(f"{m} (defaults, 100 Hz output): variance {fmt(e.var(0))}")


def trend_cost() -> None:
    print("\n== white-noise-4k at a constant tilt (roll 20 deg, pitch -30 deg; 240 s): the trend terms' cost")
    rig, block = modified("white-noise-4k", 240.0, motion={"roll_deg": 20.0, "pitch_deg": -30.0})
    for turns in (1, 2, 4):  # the closed form: per-disc variance factors of the full fit over the phase at the middle
        fs, w = 4000.0, 100.0
        nn = int(round(turns * 2 * math.pi / w * fs))
        tau = (np.arange(nn) - (nn - 1) / 2) / fs
        f_cos, f_dc = [], []
        for phi in np.linspace(0.0, math.pi, 181):
            th = w * tau + phi
            x = np.stack([np.cos(th), np.sin(th), np.ones(nn), tau * np.cos(th), tau * np.sin(th), tau], 1)
            cov = np.linalg.inv(x.T @ x)
            f_cos.append(cov[0, 0] * nn / 2)
            f_dc.append(cov[2, 2] * nn)
        print(f"K={turns}: fitting the trend terms multiplies one disc's cos variance by {min(f_cos):.3g}-"
              f"{max(f_cos):.3g} (over the phase at the window's middle), its DC variance by {np.mean(f_dc):.3g}")
    for turns, label, params in ((1, "no trend", {"trend": False}),
                                 (1, "trend always", {"trend": True, "trend_sigmas": 0.0}),
                                 (2, "no trend", {"trend": False}),
                                 (2, "trend always (trend_sigmas=0)", {"trend_sigmas": 0.0}),
                                 (2, "default (gated trend)", {}),
                                 (4, "no trend", {"trend": False}), (4, "trend always", {"trend_sigmas": 0.0}),
                                 (4, "default (gated trend)", {})):
        period = turns * 2 * math.pi / 100.0
        e = accel_err(run("demod", rig, block, window_turns=turns, rate_hz=1 / period, **params), block)
        n = turns * 2 * math.pi / 100.0 * 4000
        print(f"demod K={turns} {label}: variance / (sigma^2/N, N = {n:.0f}) = {fmt(e.var(0) / (SIGMA2 / n))}"
              f" over {len(e)} windows")


def bias_drift() -> None:
    print("\n== bias-drift-600s (bias 0.5 m/s^2 + drift 0.005 m/s^3 on every sensor)")
    rig, block = simulate("bias-drift-600s")
    for m in ("demod", "kalman", "smoother", "quarter-turn"):
        e = accel_err(run(m, rig, block), block)
        print(f"{m}: mean error {fmt(e.mean(0))} m/s^2, RMS {fmt(np.sqrt((e ** 2).mean(0)))}")
    e = accel_err(run("strapdown", rig, block, rate_hz=1.0), block)
    print(f"strapdown: error at start {fmt(e[0])}, at end {fmt(e[-1])} m/s^2")


def rate_from_dc() -> None:
    print("\n== rate from the DC level: rate-steps (0, +1, -2 rad/s about X, Y, Z; reversal every 1.25 s)")
    for scene in ("rate-steps", "rate-steps-bias"):
        rig, block = simulate(scene)
        rate_line(f"{scene} demod, spin reversal", rig, block)
        rate_line(f"{scene} kalman (defaults), spin reversal", rig, block, "kalman")
        rate_line(f"{scene} smoother (defaults), spin reversal", rig, block, "smoother")
        rate_line(f"{scene} quarter-turn, spin reversal", rig, block, "quarter-turn")
    rig, block = simulate("rate-steps-bias", reversal_s=0.0)
    rate_line("rate-steps-bias without reversal, demod, at-rest calibration 4 s", rig, block, calibration_s=4.0)
    rig, block = simulate("rate-steps-drift")
    est, err, good = rate_line("rate-steps-drift (drift 0.005 m/s^3), demod, at-rest calibration 4 s only", rig,
                               block, calibration_s=4.0)
    slope = [np.polyfit(est.t_s[good], err[good, k], 1)[0] for k in range(3)]
    print(f"   error grows at {fmt(slope)} rad/s per s (physics: -drift / (2 r w) = {-0.005 / (2 * 0.005 * 100):g}), "
          f"{fmt(err[good][-20:].mean(0))} rad/s at t = 45 s")
    rig, block = simulate("rate-steps-drift", reversal_s=1.25)
    rate_line("the same drift with spin reversal every 1.25 s, demod", rig, block)


def trend_leak() -> None:
    print("\n== the trend terms keep a turning gravity out of the rate: demod, 2 turns, rate-steps at sigma^2 = 0.01")
    for steps in ((0.0, 1.0, -2.0), (0.0, 0.1, -0.3)):
        rig, block = modified("rate-steps", 46.0, motion={"steps_rad_s": steps}, sensors={"noise_var_m2_s4": 0.01})
        for label, params in (("no trend", {"trend": False}), ("trend always", {"trend_sigmas": 0.0}),
                              ("default (gated trend)", {})):
            rate_line(f"steps {steps} rad/s, {label}", rig, block, window_turns=2, **params)


def calm(block, est, margin_s=4 * math.pi / 100 + 0.02):
    """True where the true rate was steady over the estimate's window and 20 ms either side."""
    tt, om = block.samples.t_s, block.truth_omega_rad_s
    ch = tt[1:][np.any(np.diff(om, axis=0) != 0.0, axis=1)]
    t = est.t_s
    return np.searchsorted(ch, t - margin_s, side="right") == np.searchsorted(ch, t + margin_s, side="right")


def drift_sweep() -> None:
    print("\n== spin reversal with a drifting bias: rate-steps, every sensor drifting (demod); transition 0.01 s "
          "puts every rate step inside a reversal transient")
    for transition in (0.2, 0.01):
        for drift in (0.0, 0.01, 0.025, 0.05, 0.1):
            rig, block = modified("rate-steps", 46.0, motion={"transition_s": transition},
                                  sensors={"drift_m_s3": drift})
            est, err, good = rate_line(f"transition {transition} s, drift {drift} m/s^3", rig, block)
            c = calm(block, est)
            first = est.t_s[np.isfinite(est.omega_rad_s).all(1)][0]
            print(f"   largest finite rate error where the rate was steady {fmt(np.nanmax(np.abs(err[c]), 0))} rad/s; "
                  f"first rate at t = {first:.2f} s")
            if transition == 0.01 and drift == 0.05:
                est = run("demod", rig, block, reversal_reject_m_s2=100.0)
                err = est.omega_rad_s - truth(block, est.t_s)[1]
                print(f"   without the rejection (reversal_reject_m_s2=100): largest finite rate error where steady "
                      f"{fmt(np.nanmax(np.abs(err[calm(block, est)]), 0))} rad/s")


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog="scripts/estimator_accuracy", description=__doc__).parse_args(argv)
    np.set_printoptions(precision=5, suppress=False)
    table1()
    white_noise()
    trend_cost()
    bias_drift()
    rate_from_dc()
    trend_leak()
    drift_sweep()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
