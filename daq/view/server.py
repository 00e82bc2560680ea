"""The live page's web server: a Bokeh server (tornado) with one document per browser, all fed by
one `LogFeed` (which the pages poll when following: no browser, no reading). Binds 127.0.0.1
unless told otherwise; a browser that comes and goes changes nothing but its own document."""
from __future__ import annotations

import logging
from typing import Callable

from bokeh.application import Application
from bokeh.application.handlers.function import FunctionHandler
from bokeh.server.server import BaseServer
from bokeh.server.tornado import BokehTornado
from bokeh.server.util import bind_sockets
from tornado.httpserver import HTTPServer
from tornado.ioloop import IOLoop

from .feed import LogFeed
from .page import make_document

LOOPBACK = ("127.0.0.1", "localhost", "::1")
logging.getLogger("bokeh.server.views.ws").setLevel(logging.ERROR)
"""A closed browser's session lives on a few seconds (Bokeh's unused-session check): its
updates find no connection, which is expected, not worth a warning each."""


class ViewServer:
    """Serves `feed` on host:port (0: any free port); `url` is known once constructed."""

    def __init__(self, feed: LogFeed, host: str = "127.0.0.1", port: int = 0) -> None:
        self.feed = feed
        sockets, self.port = bind_sockets(host, port)
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{self.port}/"
        # The page's websocket must come from the address the browser used: on loopback that is
        # this host and port (or localhost through an SSH tunnel); bound wider, any name of the machine.
        origins = ([f"{h}:{self.port}" for h in ("127.0.0.1", "localhost", shown)] if host in LOOPBACK else ["*"])
        app = Application(FunctionHandler(lambda doc: make_document(feed, doc)))
        self.tornado = BokehTornado({"/": app}, extra_websocket_origins=origins)
        self.http = HTTPServer(self.tornado, xheaders=False)
        self.http.add_sockets(sockets)
        self.loop = IOLoop.current()
        self.server = BaseServer(self.loop, self.tornado, self.http)

    def run(self, on_start: Callable[[], None] | None = None) -> None:
        """Serve until stopped (`stop`, or KeyboardInterrupt)."""
        self.server.start()
        if on_start is not None:
            self.loop.add_callback(on_start)
        try:
            self.loop.start()
        finally:
            self.server.stop()
            self.http.stop()

    def stop(self) -> None:
        self.loop.add_callback(self.loop.stop)
