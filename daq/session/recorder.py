"""Everything a session writes into its log, one writer at a time (a lock): rows, events, live
estimates (from their own thread). A ticker thread flushes every `FLUSH_INTERVAL_S` even while
no rows come, so that a killed session leaves every row it took from the driver up to that long
before the kill."""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from daq.layout import LogContents, LogWriter
from rigcore.batch import SampleBatch
from rigcore.errors import StorageFull
from rigcore.riginfo import RigInfo

from .live_estimates import LiveEstimators

if TYPE_CHECKING:
    from estimator.calibration import Calibration

FLUSH_INTERVAL_S = 0.5
"""Rows taken from the driver are durable (and visible to SWMR readers) within this (plus one
flush): well inside the 1 s a killed session may lose."""
CHUNK_ROWS = 2048
"""HDF5 chunk length of /samples: a flush rewrites (and recompresses) the partly filled chunk
of each column, so short chunks keep frequent flushes cheap (and the file compact)."""


class Recorder:
    """The session's log file and live estimators. `close()` finishes the estimators and marks
    the file complete; `discard()` removes it (nothing worth keeping was recorded). Each
    estimator gets the parameters it knows of `estimator_params`."""

    def __init__(self, path: Path, *, rig: RigInfo, attrs: dict[str, Any], methods: tuple[str, ...],
                 estimator_params: dict[str, str], overwrite: bool, calibration: Calibration | None = None) -> None:
        self._lock = threading.Lock()
        self.notices: list[str] = []
        """The live estimators' messages about the run, known once closed (also logged as events)."""
        self._apply = None
        est_rig = rig
        if calibration is not None:  # the estimator package (numba) is imported only when needed
            from estimator.calibration import apply_calibration, calibrated_rig_info

            est_rig = calibrated_rig_info(rig, calibration)
            self._apply = lambda batch: apply_calibration(batch, calibration)
        self._estimators = (LiveEstimators(methods, est_rig, estimator_params, self._append_estimates)
                            if methods else None)
        try:
            self._writer = LogWriter(path, source="acquire", attrs=attrs, overwrite=overwrite,
                                     contents=LogContents(estimate_methods=methods), chunk_rows=CHUNK_ROWS,
                                     flush_interval_s=float("inf"))
        except BaseException:
            if self._estimators is not None:
                self._estimators.close()
            raise
        self._discarded = False
        self.failure: StorageFull | None = None
        """Set when the output ran out of room: no more rows are written (the session stops)."""
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick, name="log-flush", daemon=True)
        self._ticker.start()

    @property
    def latest_estimates(self) -> dict[str, Any]:
        """Method -> the last Estimates with rows it gave."""
        return self._estimators.latest if self._estimators is not None else {}

    @property
    def n_samples(self) -> int:
        return self._writer.n_samples

    @property
    def rows_not_written(self) -> int:
        """Rows taken from the driver that found no room in the log (see `failure`)."""
        return self._writer.rows_dropped

    def _tick(self) -> None:
        while not self._stop.wait(FLUSH_INTERVAL_S):
            with self._lock:
                if not self._writer.closed:
                    try:
                        self._writer.flush()
                    except StorageFull as exc:
                        self.failure = exc

    def append(self, batch: SampleBatch) -> None:
        """Rows; the live estimators get them too."""
        with self._lock:
            self._writer.append(batch)
        if self._estimators is not None:
            self._estimators.put(batch if self._apply is None else self._apply(batch))

    def _append_estimates(self, method: str, e) -> None:
        with self._lock:
            self._writer.append_estimates(method, e)

    def event(self, kind: str, t_s: float = float("nan"), host_time_s: float | None = None, **detail: Any) -> None:
        with self._lock:
            self._writer.add_event(kind, t_s, time.time() if host_time_s is None else host_time_s, **detail)

    def new_segment(self) -> None:
        """Rows from now on belong to the next segment; the estimators start afresh (the device
        clock may have restarted)."""
        if self._estimators is not None:
            self._estimators.new_segment()
        with self._lock:
            self._writer.new_segment()

    def _end_threads(self) -> None:
        try:
            self.finish_estimators()
        finally:
            self._stop.set()
            self._ticker.join()

    def finish_estimators(self) -> None:
        """Finish the live estimators (once): their last estimates, then their error and their
        notices as events."""
        est, self._estimators = self._estimators, None
        if est is None:
            return
        est.close()
        if est.error is not None:
            exc = est.error
            self.event("error", message=f"live estimators stopped: {type(exc).__name__}: {exc}")
        for notice in est.notices:
            self.event("estimator", message=notice)
            self.notices.append(notice)

    def close(self) -> None:
        """Finish the estimators (if the session has not) and close the file complete."""
        try:
            self._end_threads()
        finally:
            with self._lock:
                self._writer.close()

    @property
    def discarded(self) -> bool:
        return self._discarded

    def discard(self) -> None:
        self._end_threads()
        with self._lock:
            self._writer.discard()
        self._discarded = True
