"""Every number of the reproduction: the Table 1 comparison and the rate-from-DC steps, from the
logs and estimates of the runs."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daq.layout import LogReader, read_estimates

from .turns import VARIANTS, at, derived_pairs, paper_turns

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = ROOT / "scenes" / "paper-table1.toml"

# Rate scenes: the Table 1 rig and sensors (drift off), rate steps about one axis from an attitude
# with gravity along that axis, so the specific force the discs see stays constant.
RATE_STEPS_RAD_S = [0.0, 0.5, 1.0, 2.0, -0.5, -1.0, -2.0]
RATE_STEP_S = 4.0
RATE_TRANSITION_S = 0.2
RATE_ATTITUDE = {"x": {"pitch_deg": 90.0}, "y": {"roll_deg": 90.0}, "z": {}}
CALIBRATION_S = 3.0
"""At-rest bias calibration of the rate channel: the first step (0 rad/s) is longer than this."""


@dataclass
class Run:
    """One simulated log: samples, truth, strapdown reference, scene, and each method's estimates."""

    t_s: np.ndarray
    accel: np.ndarray
    angle: np.ndarray
    disc_rate: np.ndarray
    fixed: np.ndarray
    truth_accel: np.ndarray
    truth_omega: np.ndarray
    scene: dict
    est: dict


def load_run(log: Path, est: Path, methods: list[str]) -> Run:
    with LogReader(log) as r:
        t, truth_accel, truth_omega = r.truth()
        run = Run(t, r.column("samples/accel"), r.column("samples/angle"), r.column("samples/disc_rate"),
                  r.column("reference/fixed_accel"), truth_accel, truth_omega, r.attr("scene"), {})
    run.est = {m: read_estimates(est, m) for m in methods}
    return run


def half_differences(run: Run, rows: np.ndarray, spec: dict):
    """Per body axis, each (disc, pair) term's half-difference with its truth (the axis's true value
    averaged over the two instants used), and the two-disc average. Returns
    (terms[axis] = [(disc, value, truth)], fused (n, 3), fused truth (n, 3), time (n,))."""
    terms: dict[str, list] = {}
    fused, fused_truth = np.empty((len(rows), 3)), np.empty((len(rows), 3))
    for axis, pairs in spec.items():
        terms[axis] = []
        for disc, (i, j) in pairs:
            ri, rj = at(rows, i), at(rows, j)
            value = 0.5 * (run.accel[ri, disc] - run.accel[rj, disc])
            truth = 0.5 * (run.truth_accel[ri, axis] + run.truth_accel[rj, axis])
            terms[axis].append((disc, value, truth))
        fused[:, axis] = np.mean([v for _, v, _ in terms[axis]], axis=0)
        fused_truth[:, axis] = np.mean([tr for _, _, tr in terms[axis]], axis=0)
    return terms, fused, fused_truth, run.t_s[rows].mean(axis=1)


def interp_truth(t_s: np.ndarray, t_truth: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Truth (given at the sample instants) at the estimate times (means of sample times)."""
    return np.column_stack([np.interp(t_s, t_truth, truth[:, i]) for i in range(truth.shape[1])])


def trend(t: np.ndarray, e: np.ndarray):
    """Per column: least-squares slope of e against t, its standard error, and the intercept."""
    dt = t - t.mean()
    sxx = (dt ** 2).sum()
    slope = dt @ (e - e.mean(axis=0)) / sxx
    intercept = e.mean(axis=0) - slope * t.mean()
    resid = e - intercept - np.outer(t, slope)
    return slope, np.sqrt((resid ** 2).sum(axis=0) / (len(t) - 2) / sxx), intercept


def mean_se(e: np.ndarray):
    return e.mean(axis=0), e.std(axis=0, ddof=1) / math.sqrt(len(e))


def table1_numbers(run: Run) -> dict:
    """Every number of the Table 1 comparison."""
    sensors = run.scene["sensors"]
    var = np.array([s["noise_var_m2_s4"] for s in sensors])
    bias = np.array([s["bias_m_s2"] for s in sensors])
    drift = np.array([s["drift_m_s3"] for s in sensors])
    w = float(run.scene["rig"]["disc_rates_rad_s"][0])
    n_samples = len(run.t_s)
    num = {"var": var, "bias": bias, "drift": drift, "w": w, "n_samples": n_samples,
           "duration_s": float(run.scene["duration_s"]),
           "rate_meas": (n_samples - 1) / (run.t_s[-1] - run.t_s[0]), "rate_paper": 4.0 * abs(w) / (2 * math.pi)}
    # the estimator's two-disc output (quarter-turn) against the truth
    q = run.est["quarter-turn"]
    ok = q["valid"].astype(bool)
    qt_t, qt_e = q["t"][ok], q["accel"][ok] - interp_truth(q["t"][ok], run.t_s, run.truth_accel)
    spec = derived_pairs()
    qt_var_paper = np.array([(var[spec[a][0][0]] + var[spec[a][1][0]]) / 8 for a in range(3)])
    num.update(qt_t=qt_t, qt_e=qt_e, qt_n=int(ok.sum()), qt_valid=float(ok.mean()), qt_var=qt_e.var(axis=0, ddof=1),
               qt_var_paper=qt_var_paper, qt_rms=np.sqrt((qt_e ** 2).mean(axis=0)))
    num["qt_mean"], num["qt_mean_se"] = mean_se(qt_e)
    num["qt_slope"], num["qt_slope_se"], num["qt_icpt"] = trend(qt_t, qt_e)
    # strapdown baseline: the fixed twins read directly
    s = run.est["strapdown"]
    ok = s["valid"].astype(bool)
    sd_t, sd_e = s["t"][ok], s["accel"][ok] - interp_truth(s["t"][ok], run.t_s, run.truth_accel)
    num.update(sd_t=sd_t, sd_e=sd_e, sd_abs=np.abs(sd_e).mean(axis=0), sd_rms=np.sqrt((sd_e ** 2).mean(axis=0)),
               sd_mean_expected=bias + drift * sd_t.mean())
    num["sd_mean"], num["sd_mean_se"] = mean_se(sd_e)
    num["sd_slope"], num["sd_slope_se"], num["sd_icpt"] = trend(sd_t, sd_e)
    resid = sd_e - (num["sd_icpt"] + np.outer(sd_t, num["sd_slope"]))
    m4 = len(resid) // 4 * 4
    num["sd_var"] = resid.var(axis=0, ddof=1)
    num["sd_var_turn"] = resid[:m4].reshape(-1, 4, 3).mean(axis=1).var(axis=0, ddof=1)
    # half-differences from the raw samples: single discs, the two-disc average, the typeset pairs
    rows = paper_turns(run.angle)
    num["turns"] = len(rows)
    num["angle_4n3"] = float(run.angle[at(rows, 3), 0].mean())
    terms, fused, fused_truth, t_turn = half_differences(run, rows, spec)
    num["t_turn"] = t_turn
    num["single"] = {a: [(d, v - tr, var[d] / 2) for d, v, tr in terms[a]] for a in range(3)}
    num["raw_fused_e"] = fused - fused_truth
    num["variants"] = {}
    for key, (label, vspec) in VARIANTS.items():
        _, f, ft, _ = half_differences(run, rows, vspec)
        e = f - ft
        num["variants"][key] = {"label": label, "est": f, "truth": ft, "mean": e.mean(axis=0),
                                "rms": np.sqrt((e ** 2).mean(axis=0))}
    return num


# ---------------------------------------------------------------------------------------------
def rate_scene_toml(axis: str) -> dict:
    """A rate-table scene about one body axis with the Table 1 rig and sensors (drift off)."""
    doc = tomllib.loads(TABLE1.read_text())
    scene = {k: v for k, v in doc.items() if k not in ("motion", "description", "duration_s")}
    scene["sensor"] = {k: {**v, "drift_m_s3": 0.0} for k, v in doc["sensor"].items()}
    scene["description"] = (f"Rate steps about body {axis.upper()} from an attitude with gravity along "
                            f"{axis.upper()}; Table 1 rig, bias and noise, no drift")
    scene["duration_s"] = len(RATE_STEPS_RAD_S) * RATE_STEP_S + RATE_TRANSITION_S + 0.8
    scene["motion"] = {"kind": "rate-table", "axes": axis, "steps_rad_s": RATE_STEPS_RAD_S,
                       "step_s": RATE_STEP_S, "transition_s": RATE_TRANSITION_S, **RATE_ATTITUDE[axis]}
    return scene


def rate_numbers(runs: list[Run]) -> dict:
    """The DC level and rate of the disc on each rate scene's axis: measured, physics, eqs 51-53."""
    per_axis, xs, ys = [], [], []
    for k, run in enumerate(runs):
        sensors, r = run.scene["sensors"], float(run.scene["discs"][k]["radius_m"])
        bias = np.array([s["bias_m_s2"] for s in sensors])
        radius = np.array([d["radius_m"] for d in run.scene["discs"]])
        rows = paper_turns(run.angle)
        t = run.t_s[rows].mean(axis=1)
        dc = run.accel[rows].mean(axis=1)                    # (n, 3): mean of the four samples
        om = run.truth_omega[rows].mean(axis=1)
        wd = run.disc_rate[rows].mean(axis=1)
        cross = np.column_stack([om[:, (d + 1) % 3] ** 2 + om[:, (d + 2) % 3] ** 2 for d in range(3)])
        physics = bias - radius * (wd + om) ** 2 - radius * cross / 2
        rest = t < RATE_STEP_S
        ddc = dc[:, k] - dc[rest, k].mean()
        x = ((wd[:, k] + om[:, k]) ** 2 - wd[rest, k].mean() ** 2) / r  # eq 51: b^r = m W^2 / r
        xs.append(x)
        ys.append(ddc)
        # eqs 49-50 as typeset: (E1 - E2) / 2 within a turn, a quarter turn apart
        e1 = 0.5 * (run.accel[at(rows, 0), k] + run.accel[at(rows, 2), k])
        e2 = 0.5 * (run.accel[at(rows, 1), k] + run.accel[at(rows, 3), k])
        # rate read at rest with no bias calibration (bias taken as 0)
        w_rest = wd[rest].mean(axis=0)
        uncal = np.sign(w_rest) * np.sqrt(-dc[rest].mean(axis=0) / radius) - w_rest
        q = run.est["quarter-turn"]
        est_om = q["omega"][:, k]
        est_truth = np.interp(q["t"], run.t_s, run.truth_omega[:, k])
        per_axis.append({"t": t, "dc": dc[:, k], "ddc": ddc, "physics_ddc": physics[:, k] - physics[rest, k].mean(),
                         "dc_resid": dc - physics, "om": om[:, k], "half_e": 0.5 * (e1 - e2), "r": r,
                         "w": float(w_rest[k]), "bias": bias, "uncal": uncal, "radius": radius,
                         "est_t": q["t"], "est_om": est_om, "est_truth": est_truth})
    x, y = np.concatenate(xs), np.concatenate(ys)
    m_fit = float((x * y).sum() / (x * x).sum())
    steps = []
    for k, p in enumerate(per_axis):
        with np.errstate(invalid="ignore"):
            p["eq53"] = np.sqrt(p["ddc"] * p["r"] / (2 * m_fit))     # eq 53, NaN where the root is imaginary
        for j, rate in enumerate(RATE_STEPS_RAD_S):
            lo, hi = j * RATE_STEP_S + RATE_TRANSITION_S + 0.1, (j + 1) * RATE_STEP_S - 0.05
            sel = (p["t"] >= lo) & (p["t"] < hi)
            esel = (p["est_t"] >= lo) & (p["est_t"] < hi) & np.isfinite(p["est_om"])
            eq53 = p["eq53"][sel]
            steps.append({
                "axis": k, "rate": rate, "true": float(p["om"][sel].mean()),
                "ddc": float(p["ddc"][sel].mean()), "physics_ddc": float(p["physics_ddc"][sel].mean()),
                "half_e": float(p["half_e"][sel].mean()), "half_e_sd": float(p["half_e"][sel].std(ddof=1)),
                "eq53": float(np.nanmean(eq53)) if np.isfinite(eq53).any() else math.nan,
                "eq53_nan": float(np.isnan(eq53).mean()),
                "est": float(p["est_om"][esel].mean()) if esel.any() else math.nan,
                "est_sd": float(p["est_om"][esel].std(ddof=1)) if esel.sum() > 1 else math.nan,
                "est_truth": float(p["est_truth"][esel].mean()) if esel.any() else math.nan})
    moving = [s for s in steps if s["rate"] != 0.0]
    est_err = np.array([s["est"] - s["est_truth"] for s in moving])
    eq53_err = np.array([s["eq53"] - s["true"] for s in moving])
    return {"axes": per_axis, "steps": steps, "m_fit": m_fit, "r": per_axis[0]["r"],
            "est_rms": float(np.sqrt(np.nanmean(est_err ** 2))), "est_nan": int(np.isnan(est_err).sum()),
            "eq53_rms": float(np.sqrt(np.nanmean(eq53_err ** 2))), "eq53_nan_steps": int(np.isnan(eq53_err).sum()),
            "n_moving": len(moving),
            "dc_resid_rms": np.array([float(np.sqrt((p["dc_resid"][:, k] ** 2).mean()))
                                      for k, p in enumerate(per_axis)]),
            "dc_resid_mean": np.array([float(p["dc_resid"][:, k].mean()) for k, p in enumerate(per_axis)])}
