"""What the live page shows, read from a log (complete, or still being written: SWMR) and kept
decimated in memory: channel and disc-rate envelopes, estimates and their invalid spans, body
rate, link health and events. One feed serves every browser; it only ever reads the file."""
from __future__ import annotations

import json
import math
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from daq.export.tables import device_times
from daq.layout import LogReader
from rigcore.errors import LogFormatError

from .envelope import Envelope, first_bin_rows

MAX_BINS = 800
"""Bins a series keeps (about one per 1.5 pixel columns of a wide figure): a browser's cost of
each update grows with the points it redraws and re-indexes, in every figure."""
READ_ROWS = 262144
"""Rows read per slice: memory stays bounded however far behind the feed is."""
POLL_INTERVAL_S = 0.5
"""Pages share the feed: it reads the log at most this often, however many pages ask."""
COMPLETE_CHECK_S = 2.0
"""Following: after this long without new rows, look whether the writer closed the log."""
COUNTER_RE = re.compile(r"(\w+) \+(\d+)")
"""A driver's decoder_error message: 'crc_errors +2, cobs_errors +1'."""


@dataclass
class MethodFeed:
    """One estimator's rows: binned accel and omega for drawing, validity kept whole (small)."""

    accel: Envelope
    omega: Envelope
    t: list[np.ndarray] = field(default_factory=list)
    valid: list[np.ndarray] = field(default_factory=list)
    reason: list[np.ndarray] = field(default_factory=list)
    rows: int = 0
    rate_known: bool = False
    """Some estimate of the body rate is finite (the method gives it, and it is known)."""


@dataclass(frozen=True)
class LinkHealth:
    """Counts over the whole log."""

    samples: int
    duration_s: float
    rows_per_s: float
    gaps: int
    lost_rows: int
    crc_errors: int
    decoder_errors: int
    reconnections: int
    reboots: int
    links_lost: int


class LogFeed:
    """Reads `path` (again at each `poll` when following) into display series."""

    def __init__(self, path: Path, *, follow: bool, max_bins: int = MAX_BINS,
                 complete_check_s: float = COMPLETE_CHECK_S) -> None:
        self.path = Path(path)
        self.complete_check_s = complete_check_s
        self.follow = follow
        self.max_bins = max_bins
        self.log: LogReader | None = None
        self.problem = ""
        """Why nothing is shown yet (following a file that does not exist yet, say)."""
        self.accel: Envelope | None = None
        self.disc_rate: Envelope | None = None
        self.truth_accel: Envelope | None = None
        self.truth_omega: Envelope | None = None
        self.methods: dict[str, MethodFeed] = {}
        self.n_samples = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.events: list[dict] = []
        self._batch_host: list[np.ndarray] = []
        self._batch_first: list[np.ndarray] = []
        self._batch_rows: list[np.ndarray] = []
        self._n_batches = 0
        self._batch_t: list[np.ndarray] = []
        self.version = 0
        """Counts every change: a page redraws only when it moved."""
        self.last_change_s = time.monotonic()
        self.source = ""
        self.rig = ""
        self.complete = False
        self.finished = False
        """The log is complete and wholly read: nothing more will come."""
        self._last_check_s = -math.inf
        self._last_poll_s = -math.inf

    # -- reading ---------------------------------------------------------------------------
    def poll_if_due(self) -> bool:
        """`poll`, unless another page polled less than POLL_INTERVAL_S ago."""
        now = time.monotonic()
        if now - self._last_poll_s < POLL_INTERVAL_S:
            return False
        self._last_poll_s = now
        return self.poll()

    def poll(self) -> bool:
        """Read what the writer added since the last poll; True if anything changed."""
        if self.finished:
            return False
        if self.log is None and not self._open():
            return False
        log = self.log
        if self.follow:
            log.refresh()
        changed = self._read(log)
        if self.follow and not changed and self._writer_closed():
            log.refresh()  # what the writer flushed just before closing
            self._read(log)
            changed = True
            self._finish()
        elif not self.follow:
            self._finish()
        if changed:
            self.version += 1
            self.last_change_s = time.monotonic()
        return changed

    def _read(self, log: LogReader) -> bool:
        return self._read_samples(log) | self._read_estimates(log) | self._read_batches(log) | self._read_events(log)

    def _open(self) -> bool:
        try:
            self.log = LogReader(self.path)
        except LogFormatError as exc:
            if not self.follow:
                raise
            self.problem = (f"waiting for {self.path}: {exc}" if self.path.exists()
                            else f"waiting for {self.path} to appear")
            return False
        self.problem = ""
        log = self.log
        self.source = str(log.attr("source", ""))
        self.complete = log.complete
        rig = log.rig_info
        self.rig = f"rig {rig.serial_number}, {rig.odr_hz:g} samples/s" if rig else ""
        k = first_bin_rows(rig.odr_hz if rig else math.nan)
        self.accel = Envelope(3, self.max_bins, k)
        self.disc_rate = Envelope(3, self.max_bins, k)
        if log.has_truth:
            self.truth_accel = Envelope(3, self.max_bins, k)
            self.truth_omega = Envelope(3, self.max_bins, k)
        return True

    def _read_samples(self, log: LogReader) -> bool:
        n = log.n_samples
        if n <= self.n_samples:
            return False
        for a in range(self.n_samples, n, READ_ROWS):
            b = min(a + READ_ROWS, n)
            t = log.column("samples/t", a, b)
            self.accel.add(t, log.column("samples/accel", a, b))
            self.disc_rate.add(t, log.column("samples/disc_rate", a, b))
            if self.truth_accel is not None:
                _, ta, tw = log.truth(a, b)
                self.truth_accel.add(t[: len(ta)], ta)
                self.truth_omega.add(t[: len(tw)], tw)
            if a == 0:
                self.t_first = float(t[0])
            self.t_last = float(t[-1])
        self.n_samples = n
        return True

    @staticmethod
    def _new_rows(log: LogReader, group: str, columns: tuple[str, ...], start: int) -> dict[str, np.ndarray]:
        """Rows from `start` on of a group's columns, whole rows only (a writer flushes them apart)."""
        parts = {c: log.column(f"{group}/{c}", start) for c in columns}
        n = min(len(v) for v in parts.values())
        return {c: v[:n] for c, v in parts.items()}

    def _read_estimates(self, log: LogReader) -> bool:
        changed = False
        for m in log.estimate_methods():
            feed = self.methods.get(m)
            if feed is None:
                feed = self.methods[m] = MethodFeed(Envelope(3, self.max_bins), Envelope(3, self.max_bins))
            e = self._new_rows(log, f"estimates/{m}", ("t", "accel", "omega", "valid", "reason"), feed.rows)
            if not len(e["t"]):
                continue
            feed.accel.add(e["t"], e["accel"])
            feed.omega.add(e["t"], e["omega"])
            feed.t.append(e["t"])
            feed.valid.append(e["valid"].astype(bool))
            feed.reason.append(e["reason"])
            feed.rate_known |= bool(np.isfinite(e["omega"]).any())
            feed.rows += len(e["t"])
            changed = True
        return changed

    def _read_batches(self, log: LogReader) -> bool:
        try:
            b = self._new_rows(log, "batches", ("host_time", "first_row", "n_rows"), self._n_batches)
        except LogFormatError:
            return False
        keep = np.flatnonzero(b["first_row"] < self.n_samples)  # later rows come with a later poll
        if not len(keep):
            return False
        n = int(keep[-1]) + 1
        first = b["first_row"][:n]
        self._batch_host.append(b["host_time"][:n])
        self._batch_first.append(first)
        self._batch_rows.append(b["n_rows"][:n])
        self._batch_t.append(log.column("samples/t", int(first[0]), int(first[-1]) + 1)[first - first[0]])
        self._n_batches += n
        return True

    def _read_events(self, log: LogReader) -> bool:
        events = log.events()
        if len(events) <= len(self.events):
            return False
        new = events[len(self.events):]
        batch_host, batch_t = self._batches()[0], self._batches()[3]
        t = device_times(np.array([e["t_s"] for e in new]), np.array([e["host_time_s"] for e in new]), batch_host,
                         batch_t)
        for e, te in zip(new, t):
            detail = {k: v for k, v in e.items() if k not in ("t_s", "host_time_s", "kind")}
            self.events.append({"t_s": float(te), "t_known": math.isfinite(e["t_s"]), "host_time_s": e["host_time_s"],
                                "kind": e["kind"], "detail": json.dumps(detail, sort_keys=True), "raw": detail})
        return True

    def _writer_closed(self) -> bool:
        """After `complete_check_s` without new rows: is the log now complete? (A SWMR reader keeps
        the attributes it first saw, so a fresh reader looks.)"""
        now = time.monotonic()
        if now - self.last_change_s < self.complete_check_s or now - self._last_check_s < self.complete_check_s:
            return False
        self._last_check_s = now
        try:
            with LogReader(self.path) as fresh:
                self.complete = fresh.complete
        except LogFormatError:
            return False  # moved away or replaced: go on following what is open
        return self.complete

    def _finish(self) -> None:
        """The whole (complete or abandoned) log is read: close the bins' last rows."""
        for env in (self.accel, self.disc_rate, self.truth_accel, self.truth_omega):
            if env is not None:
                env.add(np.empty(0), np.empty((0, 3)), final=True)
        for feed in self.methods.values():
            feed.accel.add(np.empty(0), np.empty((0, 3)), final=True)
            feed.omega.add(np.empty(0), np.empty((0, 3)), final=True)
        self.finished = True

    def close(self) -> None:
        if self.log is not None:
            self.log.close()

    # -- what the page draws ----------------------------------------------------------------
    def _batches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        def cat(parts, dtype):
            return np.concatenate(parts) if parts else np.empty(0, dtype=dtype)

        return (cat(self._batch_host, np.float64), cat(self._batch_first, np.int64),
                cat(self._batch_rows, np.int64), cat(self._batch_t, np.float64))

    def arrival_rate(self) -> dict[str, np.ndarray]:
        """Rows received in each second of host time, placed at the device time of the first
        row that arrived in it: stalls and bursts of the link show, not only lost rows."""
        host, _, rows, t = self._batches()
        ok = np.isfinite(host) & np.isfinite(t)
        host, rows, t = host[ok], rows[ok], t[ok]
        if not len(host):
            return {"t": np.empty(0), "rows_per_s": np.empty(0)}
        sec = np.floor(host - host.min()).astype(np.int64)
        per_s = np.bincount(sec, weights=rows).astype(np.float64)
        first = np.full(len(per_s), np.nan)
        order = np.argsort(sec, kind="stable")[::-1]
        first[sec[order]] = t[order]  # the earliest batch of each second wins (written last)
        seen = np.isfinite(first)
        return {"t": first[seen], "rows_per_s": per_s[seen]}

    def invalid_spans(self, method: str, min_width_s: float) -> dict[str, list]:
        """Runs of invalid estimates of `method` as [x0, x1] spans with the reasons' names;
        spans closer than `min_width_s` are merged (their reasons OR-ed) so the page stays light."""
        from estimator.flags import describe

        feed = self.methods[method]
        if not feed.t:
            return {"x0": [], "x1": [], "reasons": [], "rows": []}
        t, valid, reason = (np.concatenate(x) for x in (feed.t, feed.valid, feed.reason))
        bad = ~valid
        edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(np.int8), 0]))
        starts, stops = edges[::2], edges[1::2]  # runs [start, stop)
        out: dict[str, list] = {"x0": [], "x1": [], "reasons": [], "rows": []}
        step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        for a, b in zip(starts, stops):
            x0, x1 = float(t[a]), float(t[b]) if b < len(t) else float(t[b - 1]) + step
            bits = int(np.bitwise_or.reduce(reason[a:b]))
            if out["x0"] and x0 - out["x1"][-1] < min_width_s:
                out["x1"][-1] = x1
                out["rows"][-1] += int(b - a)
                out["reasons"][-1] |= bits
            else:
                out["x0"].append(x0)
                out["x1"].append(x1)
                out["rows"].append(int(b - a))
                out["reasons"].append(bits)
        out["reasons"] = [describe(r) or "none given" for r in out["reasons"]]
        return out

    def health(self) -> LinkHealth:
        kinds = Counter(e["kind"] for e in self.events)
        counters: Counter = Counter()
        for e in self.events:
            if e["kind"] == "decoder_error":
                for name, value in COUNTER_RE.findall(str(e["raw"].get("message", ""))):
                    counters[name] += int(value)
        duration = self.t_last - self.t_first if self.n_samples > 1 else math.nan
        return LinkHealth(
            samples=self.n_samples, duration_s=duration,
            rows_per_s=(self.n_samples - 1) / duration if duration and duration > 0 else math.nan,
            gaps=kinds["gap"],
            lost_rows=sum(int(e["raw"].get("missing", 0)) for e in self.events if e["kind"] == "gap"),
            crc_errors=counters["crc_errors"], decoder_errors=sum(counters.values()),
            reconnections=kinds["reconnect"], reboots=kinds["reboot"], links_lost=kinds["link_lost"])
