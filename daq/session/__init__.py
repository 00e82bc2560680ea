"""Acquisition sessions (`rig acquire`): settings from the command line and session files, the
session itself (rig -> log, live estimators, reversals, reconnection), its live status."""
from .options import SessionError, SessionSettings, load_settings
from .runner import Outcome, Session, SpinUpTimeout
from .signals import StopRequest

__all__ = ["Outcome", "Session", "SessionError", "SessionSettings", "SpinUpTimeout", "StopRequest",
           "load_settings"]
