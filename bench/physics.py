"""Closed-form expectations for the stability sweeps: the error each condition adds to each
method (first order), hence where that error reaches twice the method's floor, and why.

One `Theory` per method: the base knows only what a method declares (its closed-form response,
`MethodSpec.response`) and says "no model" for the rest; a subclass holds what was derived for
one method, and THEORIES names the subclass of each method that has one.

Symbols: disc rate w, radius r, gravity g (on body Z: the discs about X and Y carry it in their
plane), noise sigma per sample, floor F (the method's measured error at the benign value). The
error is judged on the RMS over the three axes; it doubles when the added error reaches sqrt(3) F.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from estimator import Timing
from rigcore.constants import STANDARD_GRAVITY_M_S2
from rigcore.riginfo import RigInfo

from .conditions import BASE_NOISE_VAR, DISC_RATE_RAD_S, FULL_SCALE_M_S2, RADIUS_M
from .configs import Config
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


def sweep_timing(method: str) -> Timing:
    """The timing of the data `method` sees in the sweep (its sampling at the base disc rate)."""
    quarter_turn = SWEEP_METHODS[method][1] == "quarter-turn"
    return Timing(TURN_S, TURN_S / 4.0 if quarter_turn else 1.0 / ODR_HZ)


NO_MODEL = "no first-order model of this method in bench/physics.py"
LINEAR_NOISE = Expectation(None, "linear in the readings with gains that do not depend on the data: error / "
                                 "sqrt(CRB) stays constant over the sweep (for kalman too: its gains are fixed by "
                                 "its tuning, not by the noise it sees); only noise peaks reaching the saturation "
                                 "margin would end it (SATURATED)")
CENTRIPETAL_RIPPLE = ("the centripetal term r w^2 (1 + eps sin theta)^2 gains 2 eps r w^2 sin theta, at the disc "
                      "frequency like an acceleration: eps r w^2 per axis after the two-disc average")


class Theory:
    """Expectations from what the method declares alone."""

    def __init__(self, cfg: Config, timing: Timing):
        self.cfg = cfg
        self.params = cfg.typed_params()
        self.timing = timing

    def bandwidth_boundary(self, floor: float) -> float | None:
        """Where the declared response's error on a 1 m/s^2 sinusoid reaches the excess."""
        respond = self.cfg.spec.response

        def excess(f):
            return ACCEL_AMP_M_S2 * abs(1.0 - respond(self.params, f, self.timing)) / math.sqrt(2.0) - _excess(floor)

        grid = np.geomspace(1e-3, 1e3, 241)
        above = [i for i, f in enumerate(grid) if excess(f) > 0]
        return brentq(excess, grid[above[0] - 1], grid[above[0]]) if above and above[0] > 0 else None

    def accel_freq(self, floor: float, delay_s: float) -> Expectation:
        if self.cfg.spec.response is None:
            return Expectation(None, "bandwidth: the method declares no closed-form response, hence no prediction")
        return Expectation(self.bandwidth_boundary(floor), "bandwidth: the response the method declares "
                                                           "(MethodSpec.response)")

    def ripple(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def jitter(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def encoder_cpr(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def body_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def drift(self, floor: float, delay_s: float, duration_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def noise(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def saturation(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)

    def drops(self, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
        return Expectation(None, NO_MODEL)

    def disc_z_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, NO_MODEL)


def _span_drops(span_samples: float, hidden: bool, hidden_what: str) -> Expectation:
    """Lost samples for a method whose estimate is invalid with any sample of its span lost."""
    if hidden:
        return Expectation(None, f"seq numbers are contiguous, so only the time steps show the loss: {hidden_what}; "
                                 "the error of what stays valid does not change")
    p50 = 1.0 - 0.5 ** (1.0 / span_samples)
    return Expectation(None, f"any lost sample in the span invalidates the estimate (GAP): valid fraction "
                             f"(1 - p)^N with N = {span_samples:.0f} samples, half at p = {p50:.2g}; the fit "
                             "itself needs no uniform sampling, so this is conservative")


GAP_STEPS = "only two or more consecutive losses exceed max_gap_s = 2.5 periods (probability p^2 per row)"


class _OnDiscs(Theory):
    """What holds for every method here that reads the discs at their encoder angles."""

    def jitter(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(
            3.0 * SIGMA / (W * G),
            "the reading is taken at t + delta but fitted at the angle of t: an angle error w delta, so gravity "
            "leaks as w delta g cos theta, an extra noise that adds (w g sigma_j)^2 / 3 to sigma^2 over the axes: "
            "doubles the error at sigma_j = 3 sigma / (w g) whatever the averaging; not flagged (it is noise)")

    def encoder_cpr(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(
            None,
            "counts name the centre of their interval (rounded to the nearest count), so the angle error is "
            "uniform within +-pi/cpr with zero mean: gravity in the disc plane leaks as extra noise of variance "
            "g^2 pi^2 / (6 cpr^2) per sample, which doubles the error when it reaches 3 sigma^2, at "
            "cpr = g pi / (3 sqrt(2) sigma) (73 counts for sigma = 0.1 m/s^2: below the sweep); not flagged "
            "(it is noise, not a bias)")

    def noise(self, floor: float, delay_s: float) -> Expectation:
        return LINEAR_NOISE

    def saturation_onset(self) -> str:
        onset = 0.98 - G / FULL_SCALE_M_S2
        return (f"the discs about X and Y read -r w^2 +- g: from r w^2 / FS = {onset:.3f} (0.98 FS with gravity) "
                "part of each turn lies in the saturation margin (SATURATED), before the readings clip at FS")

    def disc_z_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "below min_rate_rad_s (10) the disc about Z is DISC_STOPPED: X and Y are then seen "
                                 "by one disc each (variance doubled, RMS over axes x sqrt(5/3)), every axis stays "
                                 "valid; the windows of a slow disc are longer (K turns of that disc)")


class _Windowed(_OnDiscs):
    """A method whose estimate comes from a window (turn) of samples, each disc used or not."""

    def saturation(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, self.saturation_onset() + (
            "; a window (turn) holding one is unusable for that disc, so Z (seen only by those two discs) "
            "is NaN and the estimate invalid; X and Y come from the disc about Z until r w^2 reaches 0.98 FS"))

    def drops(self, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
        return _span_drops(span_samples, hidden, GAP_STEPS)


class Demod(_Windowed):
    def accel_freq(self, floor: float, delay_s: float) -> Expectation:
        k = self.params.window_turns
        return Expectation(self.bandwidth_boundary(floor), f"bandwidth: the fit averages A over its window of {k} "
                           f"turns, response sinc(f K T); above w/2 ({W / 4 / math.pi:.1f} Hz) content folds into "
                           f"the estimate, at w ({W / 2 / math.pi:.1f} Hz) it moves into the DC level (the rate "
                           "channel), at 2w it aliases to a steady false acceleration")

    def ripple(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(_excess(floor) / (RADIUS_M * W * W),
                           CENTRIPETAL_RIPPLE + "; the readings alone cannot tell it from acceleration and the "
                           "window's rate checks see whole turns (not flagged; subtracting r w_measured^2 per "
                           "sample, as kalman does, removes it)")

    def body_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "cross-axis rates add DC and 2 theta terms (r O_p O_q sin 2 theta = r Omega^2 / 3 "
                                 "here): the 2 theta terms are orthogonal to cos, sin and 1 over whole turns, the DC "
                                 "is fitted")

    def drift(self, floor: float, delay_s: float, duration_s: float) -> Expectation:
        if bool(getattr(self.cfg.make(RigInfo()), "trend", False)):  # the sweep's demod fits tau cos, tau sin, tau
            return Expectation(None, "the fit's trend terms include a DC ramp (tau), which takes a linear drift "
                                     "whole; without them a ramp d t would project onto the sine term, -2 d / w on "
                                     "one disc, d / w per axis")
        return Expectation(_excess(floor) * W, "a ramp d t projects onto the sine term over whole turns: "
                           "-2 d / w on one disc, d / w per axis after the average; not flagged")


class QuarterTurn(_Windowed):
    def accel_freq(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(self.bandwidth_boundary(floor), "bandwidth and aliasing: each axis is the mean of two "
                           "half-differences taken half a turn apart (response cos(pi f T/2) cos(pi f T/4)); one "
                           "estimate per turn, so content above w/2 aliases")

    def ripple(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(_excess(floor) / (RADIUS_M * W * W),
                           CENTRIPETAL_RIPPLE + "; flagged NOT_AT_SPEED once r |w_a^2 - w_b^2| between the turn's "
                           "halves exceeds max_dc_change_m_s2 (0.05 m/s^2), i.e. from eps of a few 1e-4, "
                           "before the error grows")

    def encoder_cpr(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "samples are triggered on the reference disc's count edges (exact quarter "
                                 "angles) and only the readings enter the half-differences; the other discs' "
                                 "counts only name the quarter")

    def body_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "the 2 theta terms vanish at the quarter angles (sin 2 theta = 0) or cancel in the "
                                 "half-differences (cos 2 theta equal at theta and theta + pi)")

    def drift(self, floor: float, delay_s: float, duration_s: float) -> Expectation:
        return Expectation(_excess(floor) * 2.0 * W / math.pi, "opposite samples are half a turn apart: the "
                           "half-differences keep d pi / (2 w) of the drift on every axis; not flagged")

    def drops(self, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
        return _span_drops(span_samples, hidden, "turns missing a quarter sample are BAD_ORDER")


class Kalman(_OnDiscs):
    def accel_freq(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "bandwidth: the acceleration states are random walks of intensity "
                                 "accel_process_noise, so the estimate follows the motion with a lag (its group "
                                 f"delay here {delay_s * 1e3:.0f} ms, output hold included); no closed form for "
                                 "this six-state filter's response, hence no prediction")

    def ripple(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "subtracts r w_measured^2 from every reading, so the ripple's centripetal "
                                 "term cancels (given an instantaneous rate measurement); a ripple beyond "
                                 "rate_tolerance of the slow rate reference skips the samples (NOT_AT_SPEED)")

    def body_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "its measurement model has no 2 theta terms: r Omega^2 / 3 at twice the disc "
                                 "frequency passes the acceleration states' band edge and shows as error; not flagged")

    def drift(self, floor: float, delay_s: float, duration_s: float) -> Expectation:
        return Expectation(None, "the DC levels are random walks of intensity bias_process_noise: a steeper ramp "
                                 "leaves a lag in the DC state whose innovations the fast acceleration states "
                                 "absorb at the disc frequency; not flagged")

    def saturation(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, self.saturation_onset() + (
            "; kalman skips only those samples and keeps the rest of each turn, so it stays valid and "
            "accurate until r w^2 itself reaches the margin (every sample of the disc about Z saturated)"))

    def drops(self, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
        return Expectation(None, "the filter predicts across lost samples (GAP is noted, the estimate stays "
                                 "valid); only an output instant more than max_gap_s after the last sample is "
                                 "invalid")


class Strapdown(Theory):
    def accel_freq(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(self.bandwidth_boundary(floor), "averaging: the 1/rate_hz bins (sinc(f / rate_hz)); the "
                           "fixed sensors themselves have no band limit")

    def ripple(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "fixed sensors: no disc")

    def jitter(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "a static scene: reading a little early or late changes nothing")

    def encoder_cpr(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "no encoder")

    def body_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "fixed sensors at the body origin: no centripetal term")

    def drift(self, floor: float, delay_s: float, duration_s: float) -> Expectation:
        t_rms = math.sqrt((duration_s ** 3 - 1.0) / (3.0 * (duration_s - 1.0)))
        return Expectation(_excess(floor) / t_rms, "no modulation: the bias grows as d t and is read as "
                           "acceleration (the paper's point)")

    def noise(self, floor: float, delay_s: float) -> Expectation:
        return LINEAR_NOISE

    def saturation(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "fixed sensors see only |A| = g, far inside the range")

    def drops(self, floor: float, delay_s: float, span_samples: float, hidden: bool) -> Expectation:
        return _span_drops(span_samples, hidden, GAP_STEPS)

    def disc_z_rate(self, floor: float, delay_s: float) -> Expectation:
        return Expectation(None, "no disc")


THEORIES: dict[str, type[Theory]] = {"demod": Demod, "quarter-turn": QuarterTurn, "kalman": Kalman,
                                     "strapdown": Strapdown}
"""The methods with a derived theory; any other registered method gets the base `Theory`."""


def theory(method: str) -> Theory:
    """The theory of `method` as the sweep runs it."""
    return THEORIES.get(method, Theory)(SWEEP_METHODS[method][0], sweep_timing(method))


def expectation(condition: str, method: str, floor: float, delay_s: float, duration_s: float,
                span_samples: float) -> Expectation:
    th = theory(method)
    if condition == "drift":
        return th.drift(floor, delay_s, duration_s)
    if condition in ("drops", "hidden_drops"):
        return th.drops(floor, delay_s, span_samples, condition == "hidden_drops")
    simple = {"accel_freq": th.accel_freq, "ripple": th.ripple, "jitter": th.jitter, "encoder_cpr": th.encoder_cpr,
              "body_rate": th.body_rate, "noise": th.noise, "saturation": th.saturation,
              "disc_z_rate": th.disc_z_rate}
    return simple[condition](floor, delay_s)
