"""`fit_calibration`: from one or more at-rest speed sweeps (one per pose) to per-disc radius,
scale error, bias and phase offset with 1-sigma uncertainties, and the reasons a fit is not
reliable (too few speeds, the rig moving, parameters not observable or not precise enough)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.constants import AXES, STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

from .dwells import find_dwells, rate_levels
from .gravity import GravityFit, fit_gravity, force_to_attitude
from .harmonic import DiscFit, fit_disc
from .model import DiscCalibration, FitLimits, FitResult, FitSummary

SATURATION_FRACTION = 0.98
"""A reading at this fraction of the rig's full scale counts as saturated."""


@dataclass(frozen=True)
class Sweep:
    """One sweep of speeds with the rig at rest in one pose; `attitude_deg` (roll, pitch) if known."""

    batch: SampleBatch
    attitude_deg: tuple[float, float] | None = None


def fit_calibration(sweeps: list[Sweep], rig: RigInfo, gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
                    limits: FitLimits = FitLimits()) -> FitResult:
    """Fit every disc's calibration from `sweeps`; `rig` gives the nominal radius and full scale."""
    problems: list[str] = []
    warnings: list[str] = []
    dwells = [[find_dwells(s.batch, d, limits) for s in sweeps] for d in range(3)]
    for d, axis in enumerate(AXES):
        for p, ds in enumerate(dwells[d]):
            if not ds:
                problems.append(f"disc {axis}: no steady dwell at |rate| >= {limits.min_rate_rad_s:g} rad/s"
                                + (f" in pose {p + 1}" if len(sweeps) > 1 else ""))
    if problems:
        return FitResult(None, None, tuple(problems))
    for d, axis in enumerate(AXES):
        rates = [dw.rate_rad_s for ds in dwells[d] for dw in ds]
        levels = rate_levels(rates, limits.rate_tolerance)
        if len(levels) < limits.min_speed_levels:
            problems.append(f"disc {axis}: too few speeds: {len(levels)} distinct |rate| level(s) "
                            f"({', '.join(f'{v:.1f}' for v in levels)} rad/s), need {limits.min_speed_levels}")
        elif min(rates) > 0 or max(rates) < 0:
            warnings.append(f"disc {axis}: all dwells turn one way: the body-rate check is weaker")
    if problems:
        return FitResult(None, None, tuple(problems))
    batches = [s.batch for s in sweeps]
    stage1 = [fit_disc(batches, dwells[d], d) for d in range(3)]
    moving = _motion_problems(stage1, limits, rig)
    problems += moving
    attitudes = [None if s.attitude_deg is None else tuple(math.radians(a) for a in s.attitude_deg)
                 for s in sweeps]
    meas = np.array([[f.harmonic(p)[0] for p in range(len(sweeps))] for f in stage1])
    covs = np.array([[f.harmonic(p)[1] for p in range(len(sweeps))] for f in stage1])
    grav = fit_gravity(meas, covs, attitudes, gravity_m_s2)
    if grav.unobservable:
        problems.append("not observable: " + ", ".join(grav.unobservable) + _observability_hint(sweeps))
    if grav.dof > 0 and grav.chi2 / grav.dof > limits.max_reduced_chi2 and not moving:
        problems.append(f"the discs' gravity amplitudes fit no gravity vector of {gravity_m_s2:g} m/s^2 per pose "
                        f"(scatter {grav.chi2 / grav.dof:.3g} x the noise): wrong --attitude or --g, or the rig "
                        "moved within a sweep")
    discs = tuple(_disc(stage1[d], grav, d, len(sweeps), warnings) for d in range(3))
    if not grav.unobservable and not moving:  # precision means little for a rig that moved
        problems += _precision_problems(discs, grav, limits)
    for d, f in enumerate(stage1):
        red = _scatter(f)
        if 2.0 < red <= limits.max_reduced_chi2:
            warnings.append(f"disc {AXES[d]}: window scatter {red:.1f} x the noise; uncertainties inflated")
    summary = _summary(sweeps, dwells, stage1, grav, gravity_m_s2, attitudes, warnings)
    return FitResult(discs, summary, tuple(problems), _details(stage1, grav, len(sweeps)))


def _scatter(f: DiscFit) -> float:
    """The larger of a disc's two window-scatter statistics (NaN if neither could be computed)."""
    return _max_finite([f.reduced_chi2_dc, f.reduced_chi2_harm])


def _max_finite(values) -> float:
    finite = [float(v) for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def _summary(sweeps, dwells, stage1: list[DiscFit], grav: GravityFit, gravity_m_s2: float, attitudes,
             warnings: list[str]) -> FitSummary:
    poses = range(len(sweeps))
    return FitSummary(
        gravity_m_s2=gravity_m_s2, poses=len(sweeps), attitude_known=all(a is not None for a in attitudes),
        disc_rates_rad_s=tuple(sorted({round(dw.rate_rad_s, 1) for ds in dwells[0] for dw in ds})),
        dwells=sum(len(ds) for ds in dwells[0]), samples=max(f.n_samples for f in stage1),
        reduced_chi2=_max_finite([_scatter(f) for f in stage1]),
        body_rate_rad_s=tuple(f.body_rate_rad_s[0] for f in stage1),
        attitudes_deg=tuple(tuple(math.degrees(v) for v in force_to_attitude(grav.forces_m_s2[p])) for p in poses),
        attitudes_sigma_deg=tuple(tuple(math.degrees(v) for v in grav.attitude_sigma_rad[p]) for p in poses),
        warnings=tuple(warnings))


def _details(stage1: list[DiscFit], grav: GravityFit, poses: int) -> dict:
    """Per-disc diagnostics for reports (not part of the calibration file)."""
    out: dict = {AXES[d]: {"reduced_chi2_dc": f.reduced_chi2_dc, "reduced_chi2_gravity": f.reduced_chi2_harm,
                           "in_plane_gravity_m_s2": grav.in_plane_m_s2(d).tolist(),
                           "bias_per_pose_m_s2": [f.bias(p)[0] for p in range(poses)],
                           "bias_reference_t_s": list(f.t_ref_s),
                           "drift_m_s3": [f.drift(p)[0] for p in range(poses)]}
                 for d, f in enumerate(stage1)}
    out["gravity_fit_chi2"] = grav.chi2
    out["gravity_fit_dof"] = grav.dof
    return out


def _motion_problems(stage1: list[DiscFit], limits: FitLimits, rig: RigInfo) -> list[str]:
    out = []
    for f in stage1:
        axis = AXES[f.disc]
        if f.reduced_chi2_harm > limits.max_reduced_chi2:
            out.append(f"disc {axis}: gravity seen by the disc changed during the sweep (window scatter "
                       f"{f.reduced_chi2_harm:.3g} x the noise): the rig moved")
        if f.reduced_chi2_dc > limits.max_reduced_chi2:
            out.append(f"disc {axis}: DC level does not follow b - k w^2 (window scatter "
                       f"{f.reduced_chi2_dc:.3g} x the noise): the rig moved or the bias jumped")
        om, om_sigma = f.body_rate_rad_s
        if abs(om) > limits.max_body_rate_rad_s and abs(om) > 5.0 * om_sigma:
            out.append(f"disc {axis}: the body turned at {om:.2g} rad/s about the disc axis during the sweep")
        if f.max_abs_reading_m_s2 >= SATURATION_FRACTION * rig.accel_full_scale_m_s2:
            out.append(f"disc {axis}: readings reach the full scale ({rig.accel_full_scale_m_s2:g} m/s^2): "
                       f"use lower speeds")
    return out


def _observability_hint(sweeps: list[Sweep]) -> str:
    if len(sweeps) == 1 and sweeps[0].attitude_deg is None:
        return (" (one pose of unknown attitude: the gravity direction trades off against the scales and "
                "phases; give the attitude, or sweep in two or more poses)")
    return " (a disc whose plane sees no gravity in any pose: tilt the rig)"


def _disc(f: DiscFit, grav: GravityFit, d: int, poses: int, warnings: list[str]) -> DiscCalibration:
    s, s_sig = grav.scale(d)
    ph, ph_sig = grav.phase(d)
    k, k_sig = f.k
    r = k / (1.0 + s)
    r_sig = math.hypot(k_sig / (1.0 + s), k * s_sig / (1.0 + s) ** 2)
    b, b_sig = _combined_bias(f, poses, d, warnings)
    return DiscCalibration(r, r_sig, s, s_sig, b, b_sig, ph, ph_sig, f.residual_rms_m_s2)


def _combined_bias(f: DiscFit, poses: int, d: int, warnings: list[str]) -> tuple[float, float]:
    """Inverse-variance mean of the per-pose biases, inflated by their scatter."""
    vals = np.array([f.bias(p) for p in range(poses)])
    w = 1.0 / vals[:, 1] ** 2
    mean = float(np.sum(w * vals[:, 0]) / np.sum(w))
    sigma = math.sqrt(1.0 / np.sum(w))
    if poses > 1:
        red = float(np.sum(w * (vals[:, 0] - mean) ** 2)) / (poses - 1)
        if red > 9.0:
            warnings.append(f"disc {AXES[d]}: bias differs between poses (spread {np.ptp(vals[:, 0]):.3g} m/s^2): "
                            "cross-axis sensitivity or turn-on bias")
        sigma *= math.sqrt(max(1.0, red))
    return mean, sigma


def _precision_problems(discs, grav: GravityFit, limits: FitLimits) -> list[str]:
    out = []
    for d, (axis, c) in enumerate(zip(AXES, discs)):
        plane = float(np.max(grav.in_plane_m_s2(d)))
        g = float(np.linalg.norm(grav.forces_m_s2[0]))
        hint = (f"; gravity in its plane is only {plane:.2g} m/s^2: tilt the rig" if plane < 0.3 * g
                else "; use longer dwells (--dwell-s) or more speeds")
        checks = (("scale error", c.scale_error_sigma, limits.max_scale_sigma, "{:.2g}"),
                  ("radius", c.radius_sigma_m / c.radius_m, limits.max_radius_sigma_rel, "{:.2g} (relative)"),
                  ("phase offset", math.degrees(c.phase_offset_sigma_rad), math.degrees(limits.max_phase_sigma_rad),
                   "{:.2g} deg"),
                  ("bias", c.bias_sigma_m_s2, limits.max_bias_sigma_m_s2, "{:.2g} m/s^2"))
        bad = [f"{name} sigma {fmt.format(v)} > {fmt.format(lim)}" for name, v, lim, fmt in checks
               if not v <= lim]
        if bad:
            out.append(f"disc {axis}: poorly determined: " + ", ".join(bad) + hint)
    return out
