"""The live page's web server: a Bokeh server (tornado) with one document per browser, all fed by
one `LogFeed` that polls the log twice a second when following. Binds 127.0.0.1 unless told
otherwise; a browser that comes and goes changes nothing but its own document."""
from __future__ import annotations

from typing import Callable

from bokeh.application import Application
from bokeh.application.handlers.function import FunctionHandler
from bokeh.server.server import BaseServer
from bokeh.server.tornado import BokehTornado
from bokeh.server.util import bind_sockets
from tornado.httpserver import HTTPServer
from tornado.ioloop import IOLoop, PeriodicCallback

from .feed import LogFeed
from .page import make_document

POLL_MS = 400
"""A following feed reads the log this often: with each page's SYNC_MS, news reaches the
browsers within a second of the writer's flush."""
LOOPBACK = ("127.0.0.1", "localhost", "::1")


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
        self._poller = PeriodicCallback(self._poll, POLL_MS) if feed.follow else None

    def _poll(self) -> None:
        self.feed.poll()
        if self.feed.finished and self._poller is not None:
            self._poller.stop()

    def run(self, on_start: Callable[[], None] | None = None) -> None:
        """Serve until stopped (`stop`, or KeyboardInterrupt)."""
        self.server.start()
        if self._poller is not None:
            self._poller.start()
        if on_start is not None:
            self.loop.add_callback(on_start)
        try:
            self.loop.start()
        finally:
            self.server.stop()
            self.http.stop()

    def stop(self) -> None:
        self.loop.add_callback(self.loop.stop)
