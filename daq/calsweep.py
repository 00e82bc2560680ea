"""Recording a calibration sweep: every disc through a list of rates, each held until the measured
rates have settled and then for `dwell_s` of device time. Works on a `drivers.Rig`, or on the
in-process `SimulatorRig` (the Simulator behind the same four calls) for tests and scripts."""
from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from mock_hw.model import Simulator
from rigcore.batch import SampleBatch
from rigcore.errors import LinkError, RigRefused
from rigcore.riginfo import RigInfo

SETTLE_TOLERANCE = 0.02
SETTLE_MIN_RAD_S = 0.5
"""A disc has settled when |measured - target| <= max(2 % of |target|, 0.5 rad/s)."""
SETTLE_TIMEOUT_S = 30.0
"""Device time a disc may take to reach a commanded rate."""


def record_sweep(rig, disc_rates_rad_s: list[float], dwell_s: float, *,
                 on_batch: Callable[[SampleBatch], None] = lambda b: None,
                 on_command: Callable[[float, tuple[float, float, float]], None] = lambda t, r: None,
                 on_step: Callable[[int, int, float], None] = lambda i, n, rate: None,
                 settle_timeout_s: float = SETTLE_TIMEOUT_S) -> SampleBatch:
    """Run the sweep (all three discs at each rate in turn) and return every row streamed from the
    first command on. `on_batch` sees each batch as it arrives; `on_command(t_s, rates)` each
    speed command (device time of the last row seen before it, NaN before any); `on_step(i, n,
    rate)` the start of each of the n steps (progress)."""
    kept: list[SampleBatch] = []
    last_t = float("nan")
    first = (disc_rates_rad_s[0],) * 3
    rig.set_disc_rates(first)
    on_command(last_t, first)
    rig.start_stream()
    stream = rig.batches()
    try:
        for i, rate in enumerate(disc_rates_rad_s):
            on_step(i, len(disc_rates_rad_s), rate)
            target = (rate,) * 3
            if i:
                rig.set_disc_rates(target)
                on_command(last_t, target)
            last_t = _hold(stream, np.array(target), dwell_s, settle_timeout_s, kept, on_batch)
    finally:
        rig.set_disc_rates((0.0, 0.0, 0.0))
        on_command(last_t, (0.0, 0.0, 0.0))
        rig.stop_stream()
    return SampleBatch.concat(kept)


def _hold(stream: Iterator[SampleBatch], target: np.ndarray, dwell_s: float, timeout_s: float,
          kept: list[SampleBatch], on_batch) -> float:
    """Consume batches until the rates have settled at `target` and dwell_s more has passed."""
    t_start = t_settled = None
    tol = np.maximum(SETTLE_TOLERANCE * np.abs(target), SETTLE_MIN_RAD_S)
    for batch in stream:
        if not len(batch):
            continue
        kept.append(batch)
        on_batch(batch)
        t_last = float(batch.t_s[-1])
        if t_start is None:
            t_start = float(batch.t_s[0])
        if t_settled is None:
            if np.all(np.abs(batch.disc_rate_rad_s[-1] - target) <= tol):
                t_settled = t_last
            elif t_last - t_start > timeout_s:
                raise RigRefused(f"the discs did not reach {target[0]:g} rad/s within {timeout_s:g} s "
                                 f"(measured {', '.join(f'{w:.3g}' for w in batch.disc_rate_rad_s[-1])})")
        elif t_last >= t_settled + dwell_s:
            return t_last
    raise LinkError("the rig's sample stream ended during the calibration sweep")


class SimulatorRig:
    """The Simulator behind the calls `record_sweep` makes of a rig (no link, no pacing)."""

    def __init__(self, sim: Simulator, rows_per_batch: int = 1000):
        self.sim = sim
        self.rows_per_batch = rows_per_batch

    def identify(self) -> RigInfo:
        return self.sim.rig_info()

    def set_disc_rates(self, disc_rates_rad_s) -> None:
        self.sim.set_target_rates(disc_rates_rad_s)

    def start_stream(self) -> None:
        """Nothing to start: rows are made as they are asked for."""

    def stop_stream(self) -> None:
        """Nothing to stop."""

    def batches(self) -> Iterator[SampleBatch]:
        """Batches until the scene ends (forever for an unbounded Simulator)."""
        while len(batch := self.sim.next_block(self.rows_per_batch).samples):
            yield batch
