"""Applying a calibration: the one place where readings, angles and the rig description are
corrected, used alike by live acquisition and by reprocessing.

    f = (y - bias) / (1 + scale_error),   theta = phi + phase_offset,   radius = fitted radius
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo

from .model import Calibration

TWO_PI = 2.0 * math.pi


class CalibrationMismatch(UserError):
    """A calibration made for another rig (serial number)."""


def check_rig(cal: Calibration, rig: RigInfo, where: str) -> None:
    """Refuse a calibration of another rig; `where` names the calibration file in the message."""
    if cal.serial_number != rig.serial_number:
        raise CalibrationMismatch(f"{where}: calibration is for rig {cal.serial_number!r}, "
                                  f"this rig is {rig.serial_number!r}")


def calibrated_rig_info(rig: RigInfo, cal: Calibration) -> RigInfo:
    """The rig description an estimator should use on calibrated samples: the fitted radii, and
    the full scale of the corrected readings (the smallest over the discs, so that a reading the
    sensor clipped still counts as saturated)."""
    full_scale = min((rig.accel_full_scale_m_s2 - abs(c.bias_m_s2)) / c.gain for c in cal.discs)
    extra = {**rig.extra, "calibration": {"serial_number": cal.serial_number, "created_utc": cal.created_utc}}
    return dataclasses.replace(rig, radius_m=tuple(c.radius_m for c in cal.discs),
                               accel_full_scale_m_s2=full_scale, extra=extra)


def apply_calibration(batch: SampleBatch, cal: Calibration) -> SampleBatch:
    """The batch with bias and scale removed from the readings and the phase offset added to the
    angles (wrapped to [0, 2 pi)); times, rates and sequence numbers unchanged."""
    bias = np.array([c.bias_m_s2 for c in cal.discs])
    gain = np.array([c.gain for c in cal.discs])
    offset = np.array([c.phase_offset_rad for c in cal.discs])
    angle = np.mod(batch.angle_rad + offset, TWO_PI)
    angle[angle >= TWO_PI] = 0.0
    return SampleBatch(batch.t_s, (batch.accel_m_s2 - bias) / gain, angle, batch.disc_rate_rad_s, batch.seq,
                       batch.host_time_s)
