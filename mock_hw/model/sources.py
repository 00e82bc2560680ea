"""The motion source a scene's [motion] table describes."""
from __future__ import annotations

from .flight import FlightMotionSource
from .motion import ConstantMotionSource, Motion, QuadcopterMotionSource, SinesMotionSource, static_motion
from .rate_table import RateTableMotionSource
from .replay import ReplayMotionSource
from .scene import (
    ConstantMotion,
    FlightMotion,
    MotionConfig,
    QuadcopterMotion,
    RateTableMotion,
    ReplayMotion,
    SinesMotion,
    StaticMotion,
)


def make_motion(cfg: MotionConfig, seed: int) -> Motion:
    """Build the source; seeded sources (quadcopter, flight) draw their shape from the scene's seed."""
    if isinstance(cfg, StaticMotion):
        return static_motion(cfg)
    if isinstance(cfg, ConstantMotion):
        return ConstantMotionSource(cfg.accel_m_s2, cfg.omega_rad_s)
    if isinstance(cfg, SinesMotion):
        return SinesMotionSource(cfg)
    if isinstance(cfg, QuadcopterMotion):
        return QuadcopterMotionSource(cfg, seed)
    if isinstance(cfg, FlightMotion):
        return FlightMotionSource(cfg, seed)
    if isinstance(cfg, RateTableMotion):
        return RateTableMotionSource(cfg)
    if isinstance(cfg, ReplayMotion):
        return ReplayMotionSource(cfg)
    raise TypeError(f"unknown motion config {cfg!r}")
