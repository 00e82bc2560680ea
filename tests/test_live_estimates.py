"""The live estimators' thread: it runs at a lower CPU priority than the session's threads (so
that reading the link and the heartbeat come first on a busy machine), and its estimates reach
the callback."""
from __future__ import annotations

import os
import sys
import threading

import numpy as np
import pytest

from daq.session.live_estimates import ESTIMATOR_NICENESS, LiveEstimators
from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="threads have their own nice value on Linux only")
def test_the_estimators_thread_yields_to_the_session():
    rig = RigInfo(odr_hz=2000.0)
    seen: list[int] = []

    def emit(method, estimates):
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    live = LiveEstimators(("quarter-turn",), rig, {}, emit)
    n = 4000
    t = np.arange(n) / rig.odr_hz
    angle = np.mod(100.0 * t[:, None] + np.array([0.0, 1.0, 2.0]), 2 * np.pi)
    live.put(SampleBatch(t, 9.8 * np.cos(angle), angle, np.full((n, 3), 100.0), np.arange(n)))
    live.close()
    assert live.error is None and seen
    session = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert set(seen) == {min(session + ESTIMATOR_NICENESS, 19)}
