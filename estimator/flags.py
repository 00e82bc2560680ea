"""Why an estimate is invalid: bit flags OR-ed into `Estimates.reason` (uint32)."""
from __future__ import annotations

import enum

import numpy as np


class Invalid(enum.IntFlag):
    """Reasons an estimate (or part of it) is missing. 0 means nothing went wrong."""

    GAP = 1
    """Lost samples (sequence-number jump) or a time jump inside the span the estimate uses."""
    SATURATED = 2
    """A reading within the saturation margin of the accelerometer's full scale."""
    TOO_FEW_SAMPLES = 4
    """Not enough samples yet (start of stream, window not full, ill-conditioned fit)."""
    NOT_AT_SPEED = 8
    """A disc's speed is not steady over the span (spin-up, speed change)."""
    DISC_STOPPED = 16
    """A disc turns slower than the method's minimum rate (no whole turns within the window limit)."""
    REVERSING = 32
    """A disc changes direction inside the span (spin-reversal transient)."""
    UNCALIBRATED = 64
    """Rate from the DC level was asked for but no bias is known yet (no calibration, no reversal)."""
    CALIBRATING = 128
    """Inside the at-rest calibration period: the rate is not output yet."""
    NOT_CONVERGED = 256
    """A filter's posterior standard deviation is above its validity threshold."""
    BAD_ORDER = 512
    """Encoder angles do not pass the quarter angles in turn order (missed or repeated quarter)."""
    NO_TURN = 1024
    """quarter-turn: a disc that is turning (slower than the others) completed no turn near this
    estimate's time; its axes come from the other discs."""
    INCONSISTENT = 2048
    """State-space methods: the readings near this estimate do not fit the model (their normalised
    innovations are far above the record's typical level): a step faster than the motion model,
    an encoder slip, a reading the physics cannot explain."""


DISC_FLAGS = (Invalid.GAP | Invalid.SATURATED | Invalid.TOO_FEW_SAMPLES | Invalid.NOT_AT_SPEED
              | Invalid.DISC_STOPPED | Invalid.REVERSING | Invalid.BAD_ORDER | Invalid.NO_TURN)
"""Flags that make one disc's contribution unusable."""


def describe(reason: int) -> str:
    """Readable names of the bits set in `reason`, e.g. 'GAP|SATURATED' ('' for 0)."""
    return "|".join(f.name for f in Invalid if f & int(reason))


def bit(flag: Invalid):
    """The flag as a numpy uint32 (for in-place OR into uint32 arrays)."""
    return np.uint32(flag)


GAP_BIT = bit(Invalid.GAP)
SATURATED_BIT = bit(Invalid.SATURATED)
TOO_FEW_SAMPLES_BIT = bit(Invalid.TOO_FEW_SAMPLES)
NOT_AT_SPEED_BIT = bit(Invalid.NOT_AT_SPEED)
DISC_STOPPED_BIT = bit(Invalid.DISC_STOPPED)
REVERSING_BIT = bit(Invalid.REVERSING)
UNCALIBRATED_BIT = bit(Invalid.UNCALIBRATED)
CALIBRATING_BIT = bit(Invalid.CALIBRATING)
BAD_ORDER_BIT = bit(Invalid.BAD_ORDER)
NO_TURN_BIT = bit(Invalid.NO_TURN)
"""The flags as uint32 constants, declared once for every numba kernel (numba takes module
constants, not enum members)."""
