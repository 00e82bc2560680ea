"""What a method declares about itself, so that the command line, the sessions, `rig reprocess`,
the benchmark and the tests ask the method instead of branching on its name.

A method module ends with one `SPEC = MethodSpec(...)`; `estimator/registry.py` lists the
modules (docs/architecture.md, "Adding an estimator method").
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .base import Estimator


class Inputs(enum.Enum):
    """Which accelerometers a method reads, as the accel columns of its batches."""

    DISCS = "the disc accelerometers"
    """The three spinning-disc accelerometers with their encoder angles: what a rig streams."""
    FIXED = "fixed accelerometers"
    """Three accelerometers fixed along body X, Y, Z (the paper's strapdown baseline): only a
    simulation has them (a log's reference), a rig does not."""


@dataclass(frozen=True)
class ChartStyle:
    """How charts draw a method (matplotlib marker and colour); unique per method."""

    marker: str
    colour: str


@dataclass(frozen=True)
class Timing:
    """The timing of the data a span or a response is computed for."""

    turn_s: float
    """One turn of the slowest spinning disc."""
    sample_period_s: float
    """Mean time between samples (for quarter-turn sampling, a quarter turn)."""


def no_window(params: Any, timing: Timing) -> None:
    """The span of a method without a finite window (a recursive filter)."""
    return None


@dataclass(frozen=True)
class MethodSpec:
    """One estimator method and its capabilities."""

    name: str
    """What `make_estimator`, `--method` and a log's /estimates/<name> call it."""
    estimator: Callable[..., Estimator]
    """Built as `estimator(rig_info, params)`."""
    params: type
    """The frozen parameter dataclass, its fields made with `estimator.params.param`."""
    summary: str
    """One line: what the method does."""
    style: ChartStyle
    inputs: Inputs = Inputs.DISCS
    causal: bool = True
    """Every estimate comes out of `update` once the samples shortly after its instant are in, so
    it can run live (`rig acquire --method`); False: it needs the whole record (offline only)."""
    span_s: Callable[[Any, Timing], float | None] = no_window
    """`span_s(params, timing)`: the time span of data behind one estimate (its window), or None
    for no finite window; the benchmark's Cramer-Rao bound counts the samples in it."""
    response: Callable[[Any, float, Timing], complex] | None = None
    """`response(params, f_hz, timing)`: the closed-form response of the estimate to a body
    acceleration at f_hz, at the instant the estimate refers to (1 at DC); None: no closed form."""
    restarts: Callable[[Any, np.ndarray], np.ndarray] | None = None
    """`restarts(params, t_s)`: for consecutive sample times, True at each row (never the first)
    where an estimator started afresh gives from there on exactly, bit for bit, the estimates of
    one fed since the start, so a long log can be processed in spans that start there; None: the
    method's state spans the record (a rate calibration, a recursive filter, a smoother)."""
