"""`rig view`: a live page of a log in the browser (Bokeh server); `--follow` watches a log
while `rig acquire` writes it. The first stdout line is the page's URL."""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from rigcore.errors import UserError

HELP = "serve a live page of a log in the browser (--follow: while rig acquire writes it)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, metavar="LOG.h5", help="HDF5 log (rig sim or rig acquire)")
    p.add_argument("--follow", action="store_true",
                   help="keep reading the log while it is written (it may not exist yet)")
    p.add_argument("--port", type=int, default=5006, metavar="N", help="TCP port (default 5006; 0: any free one)")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default 127.0.0.1; 0.0.0.0 for every interface)")


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: not a TCP port (0 to 65535)")
    from daq.view.feed import LogFeed
    from daq.view.server import ViewServer

    feed = LogFeed(args.log, follow=args.follow)
    feed.poll()  # a complete log is read whole here; a followed one from where it is
    try:
        server = ViewServer(feed, args.host, args.port)
    except OSError as exc:
        raise UserError(f"--host {args.host} --port {args.port}: cannot listen ({exc.strerror or exc})") from None
    print(server.url, flush=True)
    print(f"rig view: serving {args.log} at {server.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    finally:
        feed.close()
    return 0
