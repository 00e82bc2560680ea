"""Closed-form expectations for the stability sweeps: the error each condition adds to each
method (first order), hence where that error reaches twice the method's floor, and why.

Symbols: disc rate w, radius r, gravity g (on body Z: the discs about X and Y carry it in their
plane), noise sigma per sample, floor F (the method's measured error at the benign value). The
error is judged on the RMS over the three axes; it doubles when the added error reaches sqrt(3) F.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

from .conditions import BASE_NOISE_VAR, DISC_RATE_RAD_S, FULL_SCALE_M_S2, RADIUS_M
from .stability import FAIL_FACTOR, SWEEP_METHODS

G = STANDARD_GRAVITY_M_S2
W = DISC_RATE_RAD_S
TURN_S = 2.0 * math.pi / W
SIGMA = math.sqrt(BASE_NOISE_VAR)
ODR_HZ = 4000.0
ACCEL_AMP_M_S2 = 1.0


@dataclass(frozen=True)
class Expectation:
    """What physics says about one method under one condition."""

    boundary: float | None
    """Predicted value where the error reaches FAIL_FACTOR x floor (None: none, or no closed form)."""
    why: str


def _excess(floor: float) -> float:
    """Added RMS error (in quadrature) that takes the total from floor to FAIL_FACTOR x floor."""
    return math.sqrt(FAIL_FACTOR ** 2 - 1.0) * floor


def _window_turns() -> int:
    return SWEEP_METHODS["demod"][0].param_dict.get("window_turns", 4)


def _response(method: str, f_hz: float) -> complex:
    """Response of a method's estimate to a sinusoid at f_hz, at the instant the estimate refers to."""
    if method == "demod":
        return complex(np.sinc(f_hz * _window_turns() * TURN_S))
    if method == "quarter-turn":  # cos pair T/2 apart and sin pair T/2 apart, centred T/8 either side
        return complex(math.cos(math.pi * f_hz * TURN_S / 2) * math.cos(math.pi * f_hz * TURN_S / 4))
    if method == "strapdown":
        return complex(np.sinc(f_hz / SWEEP_METHODS["strapdown"][0].param_dict["rate_hz"]))
    raise ValueError(f"no closed-form response for {method}")


def _accel_freq(method: str, floor: float, delay_s: float) -> Expectation:
    if method == "kalman":
        return Expectation(None, "bandwidth: the acceleration states are random walks of intensity "
                                 "accel_process_noise, so the estimate follows the motion with a lag (its group "
                                 f"delay here {delay_s * 1e3:.0f} ms, output hold included); no closed form for "
                                 "this six-state filter's response, hence no prediction")

    def excess(f):
        return ACCEL_AMP_M_S2 * abs(1.0 - _response(method, f)) / math.sqrt(2.0) - _excess(floor)

    grid = np.geomspace(1e-3, 1e3, 241)
    above = [i for i, f in enumerate(grid) if excess(f) > 0]
    boundary = brentq(excess, grid[above[0] - 1], grid[above[0]]) if above and above[0] > 0 else None
    k = _window_turns()
    why = {
        "demod": f"bandwidth: the fit averages A over its window of {k} turns, response sinc(f K T); above "
                 f"w/2 ({W / 4 / math.pi:.1f} Hz) content folds into the estimate, at w ({W / 2 / math.pi:.1f} Hz) "
                 "it moves into the DC level (the rate channel), at 2w it aliases to a steady false "
                 "acceleration",
        "quarter-turn": "bandwidth and aliasing: each axis is the mean of two half-differences taken half a turn "
                        "apart (response cos(pi f T/2) cos(pi f T/4)); one estimate per turn, so content above "
                        "w/2 aliases",
        "strapdown": "averaging: the 1/rate_hz bins (sinc(f / rate_hz)); the fixed sensors themselves have no "
                     "band limit",
    }[method]
    return Expectation(boundary, why)


def _ripple(method: str, floor: float, delay_s: float) -> Expectation:
    centripetal = ("the centripetal term r w^2 (1 + eps sin theta)^2 gains 2 eps r w^2 sin theta, at the disc "
                   "frequency like an acceleration: eps r w^2 per axis after the two-disc average")
    if method == "demod":
        return Expectation(_excess(floor) / (RADIUS_M * W * W),
                           centripetal + "; the readings alone cannot tell it from acceleration and the "
                           "window's rate checks see whole turns (not flagged; subtracting r w_measured^2 per "
                           "sample, as kalman does, removes it)")
    if method == "quarter-turn":
        return Expectation(_excess(floor) / (RADIUS_M * W * W),
                           centripetal + "; flagged NOT_AT_SPEED once r |w_a^2 - w_b^2| between the turn's "
                           "halves exceeds max_dc_change_m_s2 (0.05 m/s^2), i.e. from eps of a few 1e-4, "
                           "before the error grows")
    if method == "kalman":
        return Expectation(None, "subtracts r w_measured^2 from every reading, so the ripple's centripetal "
                                 "term cancels (given an instantaneous rate measurement); a ripple beyond "
                                 "rate_tolerance of the slow rate reference skips the samples (NOT_AT_SPEED)")
    return Expectation(None, "fixed sensors: no disc")


def _jitter(method: str, floor: float, delay_s: float) -> Expectation:
    if method == "strapdown":
        return Expectation(None, "a static scene: reading a little early or late changes nothing")
    return Expectation(
        3.0 * SIGMA / (W * G),
        "the reading is taken at t + delta but fitted at the angle of t: an angle error w delta, so gravity "
        "leaks as w delta g cos theta, an extra noise that adds (w g sigma_j)^2 / 3 to sigma^2 over the axes: "
        "doubles the error at sigma_j = 3 sigma / (w g) whatever the averaging; not flagged (it is noise)")


def _encoder(method: str, floor: float, delay_s: float) -> Expectation:
    if method == "quarter-turn":
        return Expectation(None, "samples are triggered on the reference disc's count edges (exact quarter "
                                 "angles) and only the readings enter the half-differences; the other discs' "
                                 "counts only name the quarter")
    if method == "strapdown":
        return Expectation(None, "no encoder")
    return Expectation(
        None,
        "counts name the centre of their interval (rounded to the nearest count), so the angle error is "
        "uniform within +-pi/cpr with zero mean: gravity in the disc plane leaks as extra noise of variance "
        "g^2 pi^2 / (6 cpr^2) per sample, which doubles the error when it reaches 3 sigma^2, at "
        "cpr = g pi / (3 sqrt(2) sigma) (73 counts for sigma = 0.1 m/s^2: below the sweep); not flagged "
        "(it is noise, not a bias)")


def _body_rate(method: str, floor: float, delay_s: float) -> Expectation:
    why = {
        "demod": "cross-axis rates add DC and 2 theta terms (r O_p O_q sin 2 theta = r Omega^2 / 3 here): the 2 "
                 "theta terms are orthogonal to cos, sin and 1 over whole turns, the DC is fitted",
        "quarter-turn": "the 2 theta terms vanish at the quarter angles (sin 2 theta = 0) or cancel in the "
                        "half-differences (cos 2 theta equal at theta and theta + pi)",
        "kalman": "its measurement model has no 2 theta terms: r Omega^2 / 3 at twice the disc frequency passes "
                  "the acceleration states' band edge and shows as error; not flagged",
        "strapdown": "fixed sensors at the body origin: no centripetal term",
    }[method]
    return Expectation(None, why)


def _demod_trend() -> bool:
    """Whether the sweep's demod fits the trend terms (tau cos, tau sin, tau)."""
    est = SWEEP_METHODS["demod"][0].make(RigInfo())
    return bool(getattr(est, "trend", False))


def _drift(method: str, floor: float, delay_s: float, duration_s: float) -> Expectation:
    if method == "demod":
        if _demod_trend():
            return Expectation(None, "the fit's trend terms include a DC ramp (tau), which takes a linear drift "
                                     "whole; without them a ramp d t would project onto the sine term, -2 d / w on "
                                     "one disc, d / w per axis")
        return Expectation(_excess(floor) * W, "a ramp d t projects onto the sine term over whole turns: "
                           "-2 d / w on one disc, d / w per axis after the average; not flagged")
    if method == "quarter-turn":
        return Expectation(_excess(floor) * 2.0 * W / math.pi, "opposite samples are half a turn apart: the "
                           "half-differences keep d pi / (2 w) of the drift on every axis; not flagged")
    if method == "strapdown":
        t_rms = math.sqrt((duration_s ** 3 - 1.0) / (3.0 * (duration_s - 1.0)))
        return Expectation(_excess(floor) / t_rms, "no modulation: the bias grows as d t and is read as "
                           "acceleration (the paper's point)")
    return Expectation(None, "the DC levels are random walks of intensity bias_process_noise: a steeper ramp "
                             "leaves a lag in the DC state whose innovations the fast acceleration states "
                             "absorb at the disc frequency; not flagged")


def _noise(method: str, floor: float, delay_s: float) -> Expectation:
    return Expectation(None, "linear in the readings with gains that do not depend on the data: error / "
                             "sqrt(CRB) stays constant over the sweep (for kalman too: its gains are fixed by its "
                             "tuning, not by the noise it sees); only noise peaks reaching the saturation "
                             "margin would end it (SATURATED)")


def _saturation(method: str, floor: float, delay_s: float) -> Expectation:
    if method == "strapdown":
        return Expectation(None, "fixed sensors see only |A| = g, far inside the range")
    onset = 0.98 - G / FULL_SCALE_M_S2
    why = (f"the discs about X and Y read -r w^2 +- g: from r w^2 / FS = {onset:.3f} (0.98 FS with gravity) "
           "part of each turn lies in the saturation margin (SATURATED), before the readings clip at FS")
    if method == "kalman":
        why += ("; kalman skips only those samples and keeps the rest of each turn, so it stays valid and "
                "accurate until r w^2 itself reaches the margin (every sample of the disc about Z saturated)")
    else:
        why += ("; a window (turn) holding one is unusable for that disc, so Z (seen only by those two discs) "
                "is NaN and the estimate invalid; X and Y come from the disc about Z until r w^2 reaches 0.98 FS")
    return Expectation(None, why)


def _drops(method: str, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
    if method == "kalman":
        return Expectation(None, "the filter predicts across lost samples (GAP is noted, the estimate stays "
                                 "valid); only an output instant more than max_gap_s after the last sample is "
                                 "invalid")
    if hidden:
        what = ("turns missing a quarter sample are BAD_ORDER" if method == "quarter-turn" else
                "only two or more consecutive losses exceed max_gap_s = 2.5 periods (probability p^2 per row)")
        return Expectation(None, f"seq numbers are contiguous, so only the time steps show the loss: {what}; "
                                 "the error of what stays valid does not change")
    p50 = 1.0 - 0.5 ** (1.0 / span_samples)
    return Expectation(None, f"any lost sample in the span invalidates the estimate (GAP): valid fraction "
                             f"(1 - p)^N with N = {span_samples:.0f} samples, half at p = {p50:.2g}; the fit "
                             "itself needs no uniform sampling, so this is conservative")


def _disc_z(method: str, floor: float, delay_s: float) -> Expectation:
    if method == "strapdown":
        return Expectation(None, "no disc")
    return Expectation(None, "below min_rate_rad_s (10) the disc about Z is DISC_STOPPED: X and Y are then seen "
                             "by one disc each (variance doubled, RMS over axes x sqrt(5/3)), every axis stays "
                             "valid; the windows of a slow disc are longer (K turns of that disc)")


def expectation(condition: str, method: str, floor: float, delay_s: float, duration_s: float,
                span_samples: float) -> Expectation:
    if condition == "accel_freq":
        return _accel_freq(method, floor, delay_s)
    if condition == "drift":
        return _drift(method, floor, delay_s, duration_s)
    if condition in ("drops", "hidden_drops"):
        return _drops(method, floor, delay_s, span_samples, condition == "hidden_drops")
    simple = {"ripple": _ripple, "jitter": _jitter, "encoder_cpr": _encoder, "body_rate": _body_rate,
              "noise": _noise, "saturation": _saturation, "disc_z_rate": _disc_z}
    return simple[condition](method, floor, delay_s)
