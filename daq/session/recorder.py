"""Everything a session writes into its log, from one thread at a time: rows, events, live
estimates. A ticker thread flushes every `FLUSH_INTERVAL_S` even while no rows come, so that a
killed session leaves every row it took from the driver up to that long before the kill."""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from daq.layout import LogContents, LogWriter
from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

FLUSH_INTERVAL_S = 0.25


class Recorder:
    """The session's log file and live estimators. `close()` finishes the estimators and marks
    the file complete; `discard()` removes it (nothing worth keeping was recorded). Each
    estimator gets the parameters it knows of `estimator_params`."""

    def __init__(self, path: Path, *, rig: RigInfo, attrs: dict[str, Any], methods: tuple[str, ...],
                 estimator_params: dict[str, str], overwrite: bool) -> None:
        self._methods = methods
        self._params = estimator_params
        self._rig = rig
        self._estimators = self._make_estimators()
        self._lock = threading.Lock()
        self._writer = LogWriter(path, source="acquire", attrs=attrs, overwrite=overwrite,
                                 contents=LogContents(estimate_methods=methods), flush_interval_s=float("inf"))
        self.latest_estimates: dict[str, Any] = {}
        """Method -> the last Estimates with rows it gave."""
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick, name="log-flush", daemon=True)
        self._ticker.start()

    def _make_estimators(self) -> dict:
        if not self._methods:
            return {}
        from estimator import make_estimator, method_params  # numba start-up only when estimating

        out = {}
        for m in self._methods:
            known = {p.name for p in method_params(m)}
            out[m] = make_estimator(m, self._rig, **{k: v for k, v in self._params.items() if k in known})
        return out

    @property
    def n_samples(self) -> int:
        return self._writer.n_samples

    def _tick(self) -> None:
        while not self._stop.wait(FLUSH_INTERVAL_S):
            with self._lock:
                if not self._writer.closed:
                    self._writer.flush()

    def append(self, batch: SampleBatch) -> None:
        """Rows, then what the live estimators make of them."""
        with self._lock:
            self._writer.append(batch)
            for method, est in self._estimators.items():
                self._add_estimates(method, est.update(batch))

    def _add_estimates(self, method: str, e) -> None:
        if len(e):
            self._writer.append_estimates(method, e)
            self.latest_estimates[method] = e

    def event(self, kind: str, t_s: float = float("nan"), host_time_s: float | None = None, **detail: Any) -> None:
        with self._lock:
            self._writer.add_event(kind, t_s, time.time() if host_time_s is None else host_time_s, **detail)

    def new_segment(self) -> None:
        """Rows from now on belong to the next segment; the estimators start afresh (the device
        clock may have restarted)."""
        with self._lock:
            self._finish_estimators()
            self._estimators = self._make_estimators()
            self._writer.new_segment()

    def _finish_estimators(self) -> None:
        for method, est in self._estimators.items():
            self._add_estimates(method, est.finish())

    def _end_ticker(self) -> None:
        self._stop.set()
        self._ticker.join()

    def close(self) -> None:
        self._end_ticker()
        with self._lock:
            try:
                self._finish_estimators()
            finally:
                self._writer.close()

    def discard(self) -> None:
        self._end_ticker()
        with self._lock:
            self._writer.discard()
