"""`rig acquire`: record a session from a rig into an HDF5 log (docs/acquisition.md)."""
from __future__ import annotations

import argparse
import sys

from daq.session import Session, StopRequest, load_settings
from daq.session.display import StatusDisplay
from daq.session.options import SessionError, add_session_arguments

HELP = "record from a rig (serial or CAN) into an HDF5 log, with live status and estimates"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_session_arguments(p)


def _check_methods(methods: tuple[str, ...], params: dict) -> None:
    if not methods:
        if params:
            raise SessionError("--param: estimator parameters need a --method")
        return
    from estimator import method_names, method_params

    for m in methods:
        if m not in method_names():
            raise SessionError(f"--method {m!r}: unknown estimator (known: {', '.join(method_names())})")
        if m == "strapdown":
            raise SessionError("--method strapdown: needs fixed accelerometers, which a rig does not have")
    known = {p.name for m in methods for p in method_params(m)}
    for name in params:
        if name not in known:
            raise SessionError(f"--param {name}: no parameter of {', '.join(methods)} (known: {', '.join(sorted(known))})")


def run(args: argparse.Namespace) -> int:
    given = {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "command"}
    settings = load_settings(given)
    _check_methods(settings.methods, settings.estimator_params)
    display = StatusDisplay(settings.duration_s, StatusDisplay.mode_for(sys.stderr, settings.progress,
                                                                        settings.quiet))
    observers = ()
    if settings.plot:
        from daq.plotting import LivePlot

        observers = (LivePlot(settings.methods, interactive=True),)
    with StopRequest() as stop:
        outcome = Session(settings, display=display, stop=stop, observers=observers).run()
    print(outcome.summary())
    return outcome.exit_code
