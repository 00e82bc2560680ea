"""The live estimators of a session on a thread of their own, so that their start-up (numba
compilation) and their cost never delay recording or the session's control of the rig. Rows go
in through a queue; estimates go out through a callback."""
from __future__ import annotations

import os
import queue
import threading
from typing import Callable

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo

ESTIMATOR_NICENESS = 5
"""How much lower the estimators' thread's CPU priority is than the session's (Linux: a thread's
own nice value): on a busy machine reading the link and the heartbeat come first, and the
estimators, which may fall behind (MAX_BACKLOG), take what is left."""
MAX_BACKLOG = 500
"""Batches waiting for the estimators beyond which new ones skip them (a few seconds of rows)."""
_NEW_SEGMENT = object()
_END = object()


class LiveEstimators:
    """`methods` run over every batch `put` here, in order; `new_segment()` finishes them and
    starts afresh (the device clock may have restarted); `close()` finishes and waits. Every
    estimate with rows is handed to `emit(method, estimates)` on the estimators' thread. Each
    method gets the parameters it knows of `params`."""

    def __init__(self, methods: tuple[str, ...], rig: RigInfo, params: dict[str, str],
                 emit: Callable[[str, object], None]) -> None:
        from estimator import make_estimator, method_params  # numba start-up only when estimating

        self._make = lambda: {
            m: make_estimator(m, rig, **{k: v for k, v in params.items() if k in {p.name for p in method_params(m)}})
            for m in methods}
        self._estimators = self._make()  # bad parameters fail here, before anything runs
        self._emit = emit
        self._queue: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self.skipped_rows = 0
        """Rows the estimators never saw because they fell behind the link (the log has them)."""
        self.notices: list[str] = []
        """One-line messages of the estimators about the run ("method: text"), once each."""
        self.latest: dict[str, object] = {}
        """Method -> the last Estimates with rows."""
        self._thread = threading.Thread(target=self._run, name="live-estimators", daemon=True)
        self._thread.start()

    def put(self, batch: SampleBatch) -> None:
        if self.error is not None:  # after a failure the rows are only recorded
            return
        if self._queue.qsize() >= MAX_BACKLOG:  # behind the link: the log keeps every row, the estimates skip
            self.skipped_rows += len(batch)
            return
        self._queue.put(batch)

    def new_segment(self) -> None:
        self._queue.put(_NEW_SEGMENT)

    @property
    def backlog(self) -> int:
        """Items waiting (a growing backlog: the estimators are slower than the rig)."""
        return self._queue.qsize()

    def _out(self, method: str, e) -> None:
        if len(e):
            self.latest[method] = e
            self._emit(method, e)

    def _run(self) -> None:
        _yield_to_recording()
        try:
            while True:
                item = self._queue.get()
                if item is _END or item is _NEW_SEGMENT:
                    for m, est in self._estimators.items():
                        self._out(m, est.finish())
                        self.notices += [f"{m}: {n}" for n in est.notices if f"{m}: {n}" not in self.notices]
                    if item is _END:
                        return
                    self._estimators = self._make()
                    continue
                for m, est in self._estimators.items():
                    self._out(m, est.update(item))
        except BaseException as exc:  # reported by close(); the recording goes on without estimates
            self.error = exc

    def close(self) -> None:
        self._queue.put(_END)
        self._thread.join()
        if self.skipped_rows:
            self.notices.append(f"{', '.join(self._estimators)}: fell behind the link and skipped {self.skipped_rows} "
                                "rows (the log has every row; rig reprocess gives the estimates of all of them)")


def _yield_to_recording() -> None:
    """Lower this thread's priority by ESTIMATOR_NICENESS (where threads have their own)."""
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + ESTIMATOR_NICENESS)
    except (AttributeError, OSError):
        pass  # no per-thread priority here: the estimators share the session's


WARM_UP_ROWS = 2000


def warm_up(methods: tuple[str, ...], params: dict[str, str]) -> None:
    """Run each method once over a second of synthetic rows, so that numba compiles (or loads
    its cache) now, before a rig is opened: compiling holds the interpreter for seconds, which
    would starve the driver's heartbeat and trip the rig's watchdog."""
    from estimator import make_estimator, method_params

    rig = RigInfo(odr_hz=2000.0)
    t = np.arange(WARM_UP_ROWS) / rig.odr_hz
    angle = np.mod(100.0 * t[:, None] + np.array([0.0, 1.0, 2.0]), 2 * np.pi)
    accel = 9.8 * np.cos(angle) - rig.radius_m[0] * 100.0**2
    batch = SampleBatch(t, accel, angle, np.full((WARM_UP_ROWS, 3), 100.0), np.arange(WARM_UP_ROWS))
    for m in methods:
        est = make_estimator(m, rig, **{k: v for k, v in params.items() if k in {p.name for p in method_params(m)}})
        est.update(batch)
        est.finish()
