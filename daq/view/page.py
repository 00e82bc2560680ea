"""The live page of a log, one Bokeh document per browser: status and link health, the raw
channels (min/max envelopes and bin means), disc rates, each method's estimates with its invalid
spans shaded (reasons on hover), body rate where known, arrival rate, events. Data moves by
ColumnDataSource streams: only new bins travel, everything again only after bins were merged."""
from __future__ import annotations

import html
import math
import time
from datetime import datetime

import numpy as np
from bokeh.core.validation import silence
from bokeh.core.validation.warnings import MISSING_RENDERERS
from bokeh.document import Document
from bokeh.layouts import column
from bokeh.models import (
    ColumnDataSource,
    DataTable,
    Div,
    HoverTool,
    Legend,
    LegendItem,
    NumberFormatter,
    Range1d,
    TableColumn,
)
from bokeh.plotting import figure

from rigcore.constants import AXES

from .envelope import Envelope
from .feed import LogFeed

SYNC_MS = 1000
"""A following page reads the feed's news (polling the log first) once a second: a browser
redraws every figure whose data moved, so more often costs it without showing more."""
COLOURS = ("#d62728", "#2ca02c", "#1f77b4")
"""Disc (or body axis) X, Y, Z: the colours of `rig plot`."""
METHOD_DASH = ("solid", "dashed", "dotdash", "dotted")
EVENT_COLOURS = {"gap": "#ff7f0e", "reboot": "#9467bd", "link_lost": "#000000", "reconnect": "#7f7f7f",
                 "at_speed": "#bcbd22", "decoder_error": "#e377c2", "fault": "#8c564b", "watchdog": "#8c564b",
                 "error": "#8c564b", "speed_command": "#17becf", "stop": "#444444"}
TOOLS = "xpan,xwheel_zoom,box_zoom,reset,save"
silence(MISSING_RENDERERS)  # the body-rate figure waits, empty and hidden, for a method that knows the rate


def _figure(title: str, y_label: str, x_range, height: int = 230):
    f = figure(title=title, height=height, sizing_mode="stretch_width", tools=TOOLS, active_scroll="xwheel_zoom",
               x_axis_label="device time (s)", y_axis_label=y_label, x_range=x_range)
    f.toolbar.logo = None
    f.title.text_font_size = "11pt"
    return f


def _legend(f, items: list[tuple[str, list]]) -> Legend:
    """A legend above the plot, never over the data; a click hides a series."""
    legend = Legend(items=[LegendItem(label=label, renderers=r) for label, r in items], orientation="horizontal",
                    click_policy="hide", label_text_font_size="9pt", spacing=12, margin=2, padding=2)
    f.add_layout(legend, "above")
    return legend


class EnvelopeSource:
    """A ColumnDataSource mirroring an Envelope: t, lo0..2, hi0..2, mean0..2."""

    def __init__(self, env: Envelope | None) -> None:
        self.env = env
        self.cds = ColumnDataSource(self._data(0))
        self._version = env.version if env is not None else 0
        self._len = len(env) if env is not None else 0

    def _data(self, start: int) -> dict[str, np.ndarray]:
        if self.env is None:
            return {"t": np.empty(0), **{f"{k}{i}": np.empty(0) for k in ("lo", "hi", "mean") for i in range(3)}}
        s = self.env.series(start)
        return {"t": s["t"], **{f"{k}{i}": s[k][:, i] for k in ("lo", "hi", "mean") for i in range(3)}}

    def sync(self) -> None:
        env = self.env
        if env is None:
            return
        if env.version != self._version:
            self.cds.data = self._data(0)
        elif len(env) > self._len:
            self.cds.stream(self._data(self._len))
        self._version, self._len = env.version, len(env)


class LivePage:
    """One browser's document of the feed."""

    def __init__(self, feed: LogFeed) -> None:
        self.feed = feed
        self._seen_version = -1
        self._methods: list[str] = []
        self.status = Div(css_classes=["rig-status"], sizing_mode="stretch_width")
        self.health = Div(css_classes=["rig-health"], sizing_mode="stretch_width")
        self.sources: list[EnvelopeSource] = []
        self.events = ColumnDataSource({"t": [], "host": [], "kind": [], "detail": [], "colour": []})
        self.arrival = ColumnDataSource({"t": [], "rows_per_s": []})
        self.root = column(self.status, self.health, sizing_mode="stretch_width")
        self._built = False
        self.update()

    # -- building ----------------------------------------------------------------------------
    def _build(self) -> None:
        feed = self.feed
        accel = EnvelopeSource(feed.accel)
        rate = EnvelopeSource(feed.disc_rate)
        self.sources += [accel, rate]
        # One time axis for every figure, set from here: a range the browser computed from the data
        # would move with every stream and redraw every figure each time.
        x = self.x_range = Range1d(0.0, 1.0)
        self._x_set = (0.0, 1.0)
        f_accel = _figure("accelerometers: bin min/max (band) and mean (line)", "m/s^2", x)
        items = []
        for i, a in enumerate(AXES):
            band = f_accel.varea("t", f"lo{i}", f"hi{i}", source=accel.cds, fill_color=COLOURS[i], fill_alpha=0.25)
            line = f_accel.line("t", f"mean{i}", source=accel.cds, line_color=COLOURS[i], line_width=1)
            items.append((f"disc {a.upper()}", [band, line]))
        marks = f_accel.vspan("t", source=self.events, line_color="colour", line_dash="dotted", line_width=1.5)
        f_accel.add_tools(HoverTool(renderers=[marks], tooltips=[("event", "@kind"), ("at", "@t{0.000} s"),
                                                                 ("detail", "@detail")]))
        items.append(("events", [marks]))
        _legend(f_accel, items)
        f_rate = _figure("disc rates", "rad/s", x)
        _legend(f_rate, [(f"disc {a.upper()}", [f_rate.line("t", f"mean{i}", source=rate.cds, line_color=COLOURS[i],
                                                             line_width=1.5)]) for i, a in enumerate(AXES)])
        figures = [f_accel, f_rate]
        truth_a = EnvelopeSource(feed.truth_accel) if feed.truth_accel is not None else None
        truth_w = EnvelopeSource(feed.truth_omega) if feed.truth_omega is not None else None
        self.sources += [s for s in (truth_a, truth_w) if s is not None]
        self._spans: dict[str, ColumnDataSource] = {}
        self._omega_sources: dict[str, EnvelopeSource] = {}
        for m, mfeed in feed.methods.items():
            figures.append(self._method_figure(m, mfeed, x, truth_a))
        self._methods = list(feed.methods)
        self.f_body = _figure("body rate: estimates where known" + (", truth broad and pale" if truth_w else ""),
                              "rad/s", x)
        items = []
        if truth_w is not None:
            for i, a in enumerate(AXES):
                items.append((f"truth {a.upper()}", [self.f_body.line("t", f"mean{i}", source=truth_w.cds,
                                                                     line_color=COLOURS[i], line_width=5,
                                                                     line_alpha=0.3)]))
        self.body_legend = _legend(self.f_body, items)
        self._body_methods: set[str] = set()
        self.f_body.visible = truth_w is not None
        self.body_note = Div(text="<p><b>body rate</b>: not known yet (no live estimate of it in the log; the rate "
                                  "from the DC level needs a calibration or spin reversals)</p>",
                             visible=not self.f_body.visible, sizing_mode="stretch_width")
        figures += [self.body_note, self.f_body]
        f_link = _figure("link: rows received per second of host time; events", "rows/s", x, height=200)
        bars = f_link.step("t", "rows_per_s", source=self.arrival, mode="after", line_color="#444444", line_width=1.5)
        dots = f_link.scatter("t", 0, source=self.events, color="colour", size=7, marker="diamond")
        f_link.add_tools(HoverTool(renderers=[dots], tooltips=[("event", "@kind"), ("at", "@t{0.000} s"),
                                                               ("detail", "@detail")]))
        _legend(f_link, [("rows/s", [bars]), ("events", [dots])])
        self.f_link = f_link
        f_link.visible = False  # until batches with arrival times come (a simulated log has none)
        figures.append(f_link)
        table = DataTable(source=self.events, height=220, sizing_mode="stretch_width", index_position=None,
                          columns=[TableColumn(field="t", title="device time (s)", width=90,
                                               formatter=NumberFormatter(format="0.000")),
                                   TableColumn(field="host", title="host time", width=160),
                                   TableColumn(field="kind", title="event", width=110),
                                   TableColumn(field="detail", title="detail", width=700)])
        self.root.children = [self.status, self.health, *figures, Div(text="<b>events</b>"), table]
        self._built = True

    def _method_figure(self, method: str, mfeed, x, truth: EnvelopeSource | None):
        est = EnvelopeSource(mfeed.accel)
        om = EnvelopeSource(mfeed.omega)
        self.sources += [est, om]
        self._omega_sources[method] = om
        spans = self._spans[method] = ColumnDataSource({"x0": [], "x1": [], "reasons": [], "rows": []})
        f = _figure(f"{method}: body specific force; invalid spans shaded (hover for the reasons)"
                    + ("; truth broad and pale" if truth else ""), "m/s^2", x)
        strips = f.vstrip("x0", "x1", source=spans, fill_color="#999999", fill_alpha=0.25, line_alpha=0)
        f.add_tools(HoverTool(renderers=[strips], tooltips=[("invalid", "@x0{0.000} to @x1{0.000} s"),
                                                            ("estimates", "@rows"), ("why", "@reasons")]))
        items = [("invalid", [strips])]
        for i, a in enumerate(AXES):
            r = [f.line("t", f"mean{i}", source=est.cds, line_color=COLOURS[i], line_width=1.2)]
            if truth is not None:
                r.append(f.line("t", f"mean{i}", source=truth.cds, line_color=COLOURS[i], line_width=5, line_alpha=0.3))
            items.append((f"{a.upper()}" + (" (truth)" if truth is not None else ""), r))
        _legend(f, items)
        return f

    def _add_body_rate(self, method: str, dash: str) -> None:
        """Draw a method's body rate once it knows one: the legend lists only what is drawn."""
        om = self._omega_sources[method]
        items = []
        for i, a in enumerate(AXES):
            r = self.f_body.line("t", f"mean{i}", source=om.cds, line_color=COLOURS[i], line_dash=dash, line_width=1.2)
            items.append(LegendItem(label=f"{method} {a.upper()}", renderers=[r]))
        self.body_legend.items = [*self.body_legend.items, *items]
        self.f_body.visible = True
        self.body_note.visible = False

    # -- updating ----------------------------------------------------------------------------
    def update(self) -> None:
        """Take what the feed has that this page has not (called on the page's own loop). Only
        what changed is sent: the browser redraws a figure for every change of its data."""
        feed = self.feed
        if feed.follow:
            feed.poll_if_due()
        self._set(self.status, "text", self._status_html())
        if feed.accel is None:
            return
        if not self._built or list(feed.methods) != self._methods:
            self.sources = []
            self._built = False
            self._seen_version = -1
            self._build()
        if feed.version == self._seen_version:
            return
        self._seen_version = feed.version
        for s in self.sources:
            s.sync()
        self._follow_time()
        span_width = (feed.t_last - feed.t_first) / 1500 if feed.n_samples > 1 else 0.0
        for m, cds in self._spans.items():
            self._set(cds, "data", feed.invalid_spans(m, span_width))
        for j, (m, mfeed) in enumerate(feed.methods.items()):
            if mfeed.rate_known and m not in self._body_methods:
                self._body_methods.add(m)
                self._add_body_rate(m, METHOD_DASH[j % len(METHOD_DASH)])
        if len(feed.events) != len(self.events.data["t"]):
            ev = feed.events
            self.events.data = {
                "t": [e["t_s"] for e in ev],
                "host": [datetime.fromtimestamp(e["host_time_s"]).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] for e in ev],
                "kind": [e["kind"] for e in ev], "detail": [e["detail"] for e in ev],
                "colour": [EVENT_COLOURS.get(e["kind"], "#aaaaaa") for e in ev]}
        arrival = feed.arrival_rate()
        if len(arrival["t"]) != len(self.arrival.data["t"]) or not np.array_equal(
                arrival["rows_per_s"][-1:], np.asarray(self.arrival.data["rows_per_s"])[-1:]):
            self.arrival.data = arrival
        self.f_link.visible = len(arrival["t"]) > 0
        self._set(self.health, "text", self._health_html())

    def _follow_time(self) -> None:
        """Show the whole session on the time axis, unless the reader zoomed or panned it (then
        it stays where they put it; the reset tool brings the whole session back)."""
        feed = self.feed
        if not feed.n_samples:
            return
        starts = [feed.t_first] + [float(np.concatenate(m.t)[0]) for m in feed.methods.values() if m.t]
        span = (min(starts), max(feed.t_last, feed.t_first + 1e-3))
        pad = 0.01 * (span[1] - span[0])
        new = (span[0] - pad, span[1] + pad)
        if (self.x_range.start, self.x_range.end) == self._x_set and new != self._x_set:
            self.x_range.update(start=new[0], end=new[1], reset_start=new[0], reset_end=new[1])
            self._x_set = new

    def _set(self, model, attr: str, value) -> None:
        """Assign only a new value (an equal one would still travel and redraw)."""
        old = getattr(model, attr)
        same = (old == value) if isinstance(value, str) else (
            set(old) == set(value) and all(np.array_equal(np.asarray(old[k]), np.asarray(value[k])) for k in value))
        if not same:
            setattr(model, attr, value)

    def _status_html(self) -> str:
        feed = self.feed
        name = html.escape(feed.path.name)
        if feed.accel is None:
            return f"<h3 style='margin:4px 0'>{name}</h3><p>{html.escape(feed.problem)}</p>"
        if feed.finished:
            state = "complete" if feed.complete else "incomplete (its writer did not close it)"
        else:
            state = f"following: last new rows {time.monotonic() - feed.last_change_s:.0f} s ago"
        span = feed.t_last - feed.t_first if feed.n_samples else 0.0
        parts = [feed.source, feed.rig, state, f"<span class='samples'>{feed.n_samples} samples</span>",
                 f"{span:.2f} s of device time" if math.isfinite(span) else ""]
        return f"<h3 style='margin:4px 0'>{name}</h3><p>{' &middot; '.join(p for p in parts if p)}</p>"

    def _health_html(self) -> str:
        h = self.feed.health()
        rate = f"{h.rows_per_s:.0f}" if math.isfinite(h.rows_per_s) else "-"
        cells = [("rows/s", rate), ("gaps", f"{h.gaps} ({h.lost_rows} rows lost)"), ("CRC errors", h.crc_errors),
                 ("frames dropped", h.decoder_errors), ("reconnections", h.reconnections), ("reboots", h.reboots),
                 ("links lost", h.links_lost), ("events", len(self.feed.events))]
        return "<p><b>link</b> " + " &middot; ".join(f"{k} <b>{html.escape(str(v))}</b>" for k, v in cells) + "</p>"


def make_document(feed: LogFeed, doc: Document) -> None:
    """Fill a new browser's document; a following feed's news reaches it every SYNC_MS."""
    page = LivePage(feed)
    doc.title = f"rig view: {feed.path.name}"
    doc.add_root(page.root)
    if feed.follow:
        doc.add_periodic_callback(page.update, SYNC_MS)
