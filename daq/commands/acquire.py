"""`rig acquire`: record a session from a rig into an HDF5 log (docs/acquisition.md)."""
from __future__ import annotations

import argparse
import sys
import threading

from daq.session import Outcome, Session, StopRequest, load_settings
from daq.session.display import StatusDisplay
from daq.session.options import SessionError, add_session_arguments
from daq.view.process import LivePage

HELP = "record from a rig (serial or CAN) into an HDF5 log, with live status and estimates"

PLOT_POLL_S = 0.05
"""With --plot, the window handles its events in slices this long between redraws."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_session_arguments(p)
    view = p.add_argument_group("live page (rig view)")  # page settings, not session settings: kept out of the log
    view.add_argument("--view", dest="_view", action="store_true",
                      help="serve the session's live page in the browser (its URL is the first stdout line)")
    view.add_argument("--view-port", dest="_view_port", type=int, default=5006, metavar="N",
                      help="with --view: TCP port (default 5006; 0: any free one)")
    view.add_argument("--view-host", dest="_view_host", default="127.0.0.1", metavar="ADDR",
                      help="with --view: address to listen on (default 127.0.0.1)")


def _check_methods(methods: tuple[str, ...], params: dict) -> None:
    if not methods:
        if params:
            raise SessionError("--param: estimator parameters need a --method")
        return
    from estimator import Inputs, method_names, method_params, method_spec

    for m in methods:
        if m not in method_names():
            raise SessionError(f"--method {m!r}: unknown estimator (known: {', '.join(method_names())})")
        spec = method_spec(m)
        if spec.inputs is not Inputs.DISCS:
            raise SessionError(f"--method {m}: needs {spec.inputs.value}, which a rig does not have")
        if not spec.causal:
            raise SessionError(f"--method {m}: needs the whole record, so it cannot run live (use rig reprocess)")
    known = {p.name for m in methods for p in method_params(m)}
    for name in params:
        if name not in known:
            raise SessionError(f"--param {name}: no parameter of {', '.join(methods)} "
                               f"(known: {', '.join(sorted(known))})")


def run(args: argparse.Namespace) -> int:
    given = {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "command"}
    settings = load_settings(given)
    _check_methods(settings.methods, settings.estimator_params)
    display = StatusDisplay(settings.duration_s, StatusDisplay.mode_for(sys.stderr, settings.progress,
                                                                        settings.quiet))
    with LivePage.started(args, settings) as _page, StopRequest() as stop:
        if settings.plot:
            from daq import plotting

            plot = plotting.LivePlot(settings.methods, interactive=True)
            if plot.headless:
                print(f"rig acquire: --plot: no window can be shown (matplotlib backend {plot.backend}: no display?); "
                      f"recording anyway, draw it afterwards with rig plot {settings.output}", file=sys.stderr)
            outcome = _run_with_plot(Session(settings, display=display, stop=stop, observers=(plot,)), plot)
        else:
            outcome = Session(settings, display=display, stop=stop).run()
    if not settings.quiet:
        for notice in outcome.notices:
            print(f"rig acquire: {notice}", file=sys.stderr)
    print(outcome.summary())
    if (loss := outcome.loss_line()) is not None:
        print(loss)
    return outcome.exit_code


def _run_with_plot(session: Session, plot) -> Outcome:
    """The session on a thread of its own, the window on this one: drawing never delays the
    recording (signals still reach the session: the handlers only set its stop request)."""
    result: dict = {}

    def work() -> None:
        try:
            result["outcome"] = session.run()
        except BaseException as exc:  # re-raised here, where the command's error handling is
            result["error"] = exc

    worker = threading.Thread(target=work, name="acquire-session")
    worker.start()
    try:
        while worker.is_alive():
            plot.refresh()
            plot.pause(PLOT_POLL_S)
    finally:
        worker.join()
        plot.close()
    if "error" in result:
        raise result["error"]
    return result["outcome"]
