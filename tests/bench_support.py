"""Helpers for the benchmark tests: a real-motion benchmark cut down to seconds of work."""
from __future__ import annotations

from bench import realmotion
from bench.configs import config


def shorten_motion(monkeypatch, *, step_at_s: float = 1.0) -> None:
    """The real-motion benchmark on the PX4 record and one flight of 6 s, its step tests at
    step_at_s, its disc-rate trade at two rates with two methods."""
    monkeypatch.setattr(realmotion, "MOTION_SCENES", (realmotion.MotionScene("real-flight"),
                                                      realmotion.MotionScene("flight", 101)))
    monkeypatch.setattr(realmotion, "QUICK_DURATION_S", 6.0)
    monkeypatch.setattr(realmotion, "DISC_RATES_RAD_S", (100.0, 200.0))
    monkeypatch.setattr(realmotion, "TRADE_DURATION_S", {True: 6.0, False: 6.0})
    monkeypatch.setattr(realmotion, "disc_configs", lambda: [config("quarter-turn"), config("demod", window_turns=1)])
    monkeypatch.setattr(realmotion, "STEP_TEST_AT_S", step_at_s)
