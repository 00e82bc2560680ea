"""`rig view` in a real browser (Debian Chromium under Playwright): the page renders a log for two
browsers at once; it follows `rig acquire --view` while the log grows; closing the browser leaves
the recording untouched. Also the display decimation and the page's data without a browser."""
from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import warnings

import numpy as np
import psutil
import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from acquire_support import STATUS_RE, AcquireProcess, assert_rows_match_simulator, kinds, rig_mock
from browser_support import chromium_browser, colours, drawn_fraction, image
from daq.cli import main
from daq.layout import LogReader, LogWriter
from daq.view.envelope import Envelope
from daq.view.feed import LogFeed
from daq.view.process import MAX_RESTARTS
from mock_support import REPO, scene_table, write_scene

BROWSER_TEST_TIMEOUT_S = 1200
"""pytest-timeout for a browser test: the first may install Chromium with apt-get."""
PAGE_TIMEOUT_MS = 180_000
"""Guard against a hang only: every wait below ends on an event (text on the page, a status line)."""
SAMPLES_RE = re.compile(r"(\d+) samples")
ROOMY_WATCHDOG = ("--watchdog-ms", "5000")
"""A browser and a session in real time on a busy machine: the rig's 500 ms watchdog is not what
these tests are about (tests/test_fault_stall.py is)."""


class ViewProcess:
    """`rig view` as a subprocess; `url` is its first stdout line."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "view", *args], cwd=REPO,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.url = self.proc.stdout.readline().strip()
        if not self.url:
            raise AssertionError(f"rig view printed no URL: {self.proc.communicate()[1]}")

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=30)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class StatusLines:
    """Reads `rig acquire --progress` status lines on a thread of its own, so that its stderr never
    fills while the test drives the browser (a full pipe would stall the session's status line)."""

    def __init__(self, acq: AcquireProcess) -> None:
        self.acq = acq
        self.samples = 0
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.acq.proc.stderr:
            m = STATUS_RE.match(line)
            with self._cond:
                self.acq.lines.append(line)
                if m:
                    self.samples = int(m["samples"])
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_samples(self, more_than: int) -> int:
        """Wait for a status line with more than `more_than` samples; returns its count."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self.samples > more_than or not self._thread.is_alive(),
                                     timeout=PAGE_TIMEOUT_MS / 1000)
            assert ok and self.samples > more_than, f"rig acquire: {''.join(self.acq.lines[-5:])}"
            return self.samples

    def finish(self) -> tuple[int, str]:
        """After the session was told to stop: its exit status and every stderr line."""
        self._thread.join(60)
        return self.acq.proc.wait(60), "".join(self.acq.lines)


def page_samples(page) -> int:
    """The sample count the page's status line shows, once it shows one."""
    status = page.get_by_text(SAMPLES_RE).first
    status.wait_for(timeout=PAGE_TIMEOUT_MS)
    return int(SAMPLES_RE.search(status.inner_text())[1])


def wait_page_samples(page, more_than: int, acq: AcquireProcess) -> int:
    """Wait until the page shows more than `more_than` samples (while the session runs); returns
    what it shows."""
    deadline = time.monotonic() + PAGE_TIMEOUT_MS / 1000
    while True:
        try:
            page.wait_for_function(
                """n => { const find = (root) => { for (const el of root.querySelectorAll('*')) {
                              const m = el.shadowRoot ? find(el.shadowRoot) : null; if (m !== null) return m;
                              const t = /(\\d+) samples/.exec(el.textContent || '');
                              if (t && !el.children.length) return +t[1]; }
                            return null; };
                          const k = find(document); return k !== null && k > n; }""",
                arg=more_than, timeout=5000, polling=250)
            return page_samples(page)
        except PlaywrightTimeout:
            assert acq.proc.poll() is None, f"rig acquire ended while the page was awaited: {acq.lines[-3:]}"
            assert time.monotonic() < deadline, f"the page never showed more than {more_than} samples"


def canvas_shot(page) -> bytes:
    """A screenshot of the first figure's canvas (the raw channels). Taken as a part of the page:
    an element screenshot would wait for the canvas to stand still, which a live one never does."""
    canvas = page.locator("canvas").first
    canvas.wait_for(timeout=PAGE_TIMEOUT_MS)
    return page.screenshot(clip=canvas.bounding_box(), timeout=PAGE_TIMEOUT_MS)


def recording_with_page(acq: AcquireProcess) -> tuple[str, psutil.Process]:
    """Once `rig acquire --view` records: its page's URL (checked) and its page process."""
    url = acq.proc.stdout.readline().strip()
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/", url), url
    acq.wait_for(lambda phase, n: phase == "recording")
    return url, page_process(acq)


def opened_or_say_why(acq: AcquireProcess, page, url: str) -> None:
    """page.goto(url), again while the page is refused (a page that ended is started again on its
    address); if it cannot be reached, the session is stopped and the failure carries what it said."""
    deadline = time.monotonic() + PAGE_TIMEOUT_MS / 1000
    while True:
        try:
            page.goto(url, timeout=PAGE_TIMEOUT_MS)
            return
        except Exception as exc:
            if "ERR_CONNECTION_REFUSED" in str(exc) and time.monotonic() < deadline:
                continue  # a page that ended is started again on the same address
            alive = [c.is_running() for c in psutil.Process(acq.proc.pid).children() if "view" in c.cmdline()]
            acq.proc.send_signal(signal.SIGINT)
            _, err = acq.proc.communicate(timeout=60)
            raise AssertionError(f"page not reached ({exc}); page process running: {alive}; "
                                 f"rig acquire said: {''.join(acq.lines[-3:])}{err[-2000:]}") from exc


def page_process(acq: AcquireProcess) -> psutil.Process:
    """The session's page process: its only `rig view` child."""
    (viewer,) = [c for c in psutil.Process(acq.proc.pid).children() if "view" in c.cmdline()]
    return viewer


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    scene = write_scene(d / "scene.toml", scene_table(odr_hz=1000.0, duration_s=4.0))
    log = d / "sim.h5"
    assert main(["sim", str(scene), "-o", str(log), "--quiet"]) == 0
    return log


@pytest.mark.timeout(BROWSER_TEST_TIMEOUT_S)
def test_page_renders_a_log_for_two_browsers_at_once(sim_log, tmp_path):
    view = ViewProcess(str(sim_log), "--port", "0")
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/", view.url)
        with chromium_browser(tmp_path) as browser:
            pages = [browser.new_page(), browser.new_page()]
            for p in pages:
                p.goto(view.url, timeout=PAGE_TIMEOUT_MS)
            with LogReader(sim_log) as log:
                n = log.n_samples
            for p in pages:
                assert page_samples(p) == n
                canvas_shot(p)
                assert p.locator("canvas").count() >= 3  # channels, disc rates, body rate (truth)
            shot = image(pages[1].screenshot(full_page=True))
            canvas = image(canvas_shot(pages[1]))
        assert drawn_fraction(shot) > 0.03 and colours(shot) > 30
        red = np.abs(canvas - np.array([0xD6, 0x27, 0x28]) / 255).max(axis=2) < 0.15  # disc X's colour
        assert red.mean() > 0.002, "the raw-channel figure shows no disc X data"
    finally:
        rc = view.stop() if view.proc.poll() is None else view.proc.returncode
    assert rc == 0


@pytest.mark.timeout(BROWSER_TEST_TIMEOUT_S)
def test_page_follows_rig_acquire_and_a_closed_browser_leaves_the_session_untouched(tmp_path):
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0))
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", *ROOMY_WATCHDOG, fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "--method", "demod",
                              "-o", str(out), "--view", "--view-port", "0"])
        try:
            url, _ = recording_with_page(acq)
            status = StatusLines(acq)
            with chromium_browser(tmp_path) as browser:
                watcher, page = browser.new_page(), browser.new_page()
                opened_or_say_why(acq, watcher, url)
                opened_or_say_why(acq, page, url)
                first = page_samples(page)
                before = canvas_shot(page)
                written = status.wait_samples(first + 2000)  # two more seconds written
                shown = wait_page_samples(page, written - 1, acq)
                after = canvas_shot(page)
                assert page_samples(watcher) > first  # the other browser follows too
                full = image(page.screenshot(full_page=True, timeout=PAGE_TIMEOUT_MS))
            closed_at = status.samples
            status.wait_samples(closed_at + 2000)  # recording goes on after the browsers left
            assert page_process(acq).is_running(), "the session's page process is gone"
            with urllib.request.urlopen(url, timeout=60) as reply:  # and the page is still served
                assert reply.status == 200
            acq.proc.send_signal(signal.SIGINT)
            rc, err = status.finish()
        finally:
            acq.kill()
        mock.stop()
    assert rc == 130, err  # interrupted, as asked
    a, b = image(before), image(after)
    assert a.shape == b.shape and np.mean(np.abs(a - b).max(axis=2) > 0.1) > 0.005, "the figure did not change"
    assert drawn_fraction(full) > 0.03 and colours(full) > 30 and shown > first
    with LogReader(out) as log:
        assert log.complete and log.n_samples > closed_at + 2000
        assert "gap" not in kinds(log) and "error" not in kinds(log)
        assert_rows_match_simulator(log, scene, (100.0, 100.0, 100.0), counts=1)
    status = [line for line in acq.lines if line.startswith("rig acquire: recording")]
    assert status and all(" gaps 0 (0 lost)" in s for s in status)
    with pytest.raises(OSError):  # the session's page ended with it
        urllib.request.urlopen(url, timeout=10)
    if ended := [line for line in acq.lines if "the live page ended" in line]:
        warnings.warn(f"the page process ended during the follow test and was started again: {ended}")


def test_the_sessions_page_ends_with_the_session_however_it_ends(tmp_path):
    """`rig acquire --view` killed outright (SIGKILL: no clean-up of its own runs) takes its page
    process with it: a page never outlives its session."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0))
    with rig_mock(scene, tmp_path, "pty", *ROOMY_WATCHDOG) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "-o", str(tmp_path / "r.h5"),
                              "--view", "--view-port", "0"])
        try:
            _, viewer = recording_with_page(acq)
            acq.proc.kill()
            acq.proc.wait()
            viewer.wait(timeout=60)  # psutil.TimeoutExpired if it lived on
        finally:
            acq.kill()


def test_a_page_that_dies_is_started_again_and_the_session_records_on(tmp_path):
    """The page process killed mid-session: the session says how it ended and starts it again at
    the same URL, MAX_RESTARTS times; after that it records on without a page. The recording is
    untouched throughout."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0))
    out = tmp_path / "r.h5"
    ended = re.escape(f"the live page ended during the session (killed by signal {int(signal.SIGKILL)}: no message)")
    with rig_mock(scene, tmp_path, "pty", *ROOMY_WATCHDOG, fast=False) as mock:
        acq = AcquireProcess(["--port", mock.url, "--speed", "100", "--duration", "600", "--method", "none",
                              "-o", str(out), "--view", "--view-port", "0"])
        try:
            url, viewer = recording_with_page(acq)
            pids = {viewer.pid}
            for _ in range(MAX_RESTARTS):
                viewer.kill()
                viewer.wait(timeout=60)
                again = acq.wait_for_line(ended + r"; started again at (\S+)")
                assert again[1] == url
                with urllib.request.urlopen(url, timeout=60) as reply:  # served again, where it was
                    assert reply.status == 200
                viewer = page_process(acq)
                assert viewer.pid not in pids
                pids.add(viewer.pid)
            viewer.kill()
            acq.wait_for_line(ended + "; not started again")
            acq.wait_for(lambda phase, n: phase == "recording")  # still recording
            assert not [c for c in psutil.Process(acq.proc.pid).children() if "view" in c.cmdline()]
            acq.proc.send_signal(signal.SIGINT)
            rc, _, err = acq.finish(timeout_s=120)
        finally:
            acq.kill()
    assert rc == 130, err
    with LogReader(out) as log:
        assert log.complete and log.n_samples >= 1000 and "gap" not in kinds(log)


def test_view_mistakes_are_one_line_and_exit_2(sim_log, tmp_path, capsys):
    assert main(["view", str(tmp_path / "none.h5"), "--port", "0"]) == 2
    assert main(["view", str(tmp_path / "none.h5"), "--port", "70000"]) == 2
    (tmp_path / "bad.h5").write_bytes(b"not hdf5")
    assert main(["view", str(tmp_path / "bad.h5"), "--port", "0"]) == 2
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        assert main(["view", str(sim_log), "--port", str(busy.getsockname()[1])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and "none.h5" in err[0] and "--port 70000" in err[1] and "bad.h5" in err[2]
    assert "cannot listen" in err[3]


def test_envelope_keeps_every_bins_extremes_while_it_doubles():
    rng = np.random.default_rng(5)
    t = np.arange(20000) / 1000.0
    v = rng.normal(size=(20000, 3))
    v[12345, 1] = 50.0  # one spike: it must survive any binning
    env = Envelope(3, max_bins=500, first_bin_rows=4)
    for a in range(0, len(t), 997):
        env.add(t[a:a + 997], v[a:a + 997])
    env.add(t[:0], v[:0], final=True)
    s = env.series()
    assert env.rows == len(t)
    assert len(s["t"]) <= 500 and env.version > 0 and env.k > 4
    assert s["hi"][:, 1].max() == 50.0
    np.testing.assert_array_equal(s["lo"].min(axis=0), v.min(axis=0))
    edges = np.searchsorted(t, s["t"])  # bins are in time order and cover every row
    assert np.all(np.diff(edges) > 0) and np.all(s["lo"] <= s["mean"]) and np.all(s["mean"] <= s["hi"])


def test_feed_follows_a_log_from_before_it_exists_until_its_writer_closes_it(sim_log, tmp_path):
    """Rows appear as the writer flushes them; a log that does not exist yet is waited for; once
    the writer closed it the feed says so, bins its last rows and reads no more."""
    with LogReader(sim_log) as src:
        rig = src.rig_info
        batches = list(src.iter_batches(1000))
    path = tmp_path / "live.h5"
    feed = LogFeed(path, follow=True, complete_check_s=0.0)
    assert not feed.poll() and "waiting for" in feed.problem
    with LogWriter(path, source="acquire", attrs={"rig": rig.to_dict()}) as w:
        seen = []
        for b in batches:
            w.append(b)
            w.flush()
            assert feed.poll() and not feed.finished
            seen.append(feed.n_samples)
    assert seen == [1000 * (i + 1) for i in range(len(batches))]
    assert feed.poll() and feed.finished and feed.complete  # the writer closed it
    assert not feed.poll()
    s = feed.accel.series()
    acc = np.concatenate([b.accel_m_s2 for b in batches])
    np.testing.assert_array_equal(s["lo"].min(axis=0), acc.min(axis=0))
    assert feed.accel.rows == len(acc)  # the last, partly filled bin too
    feed.close()


def test_feed_of_a_log_with_live_estimates(tmp_path):
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0, duration_s=3.0))
    out = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty", *ROOMY_WATCHDOG) as mock:
        assert main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "1.5", "--method", "demod",
                     "-o", str(out), "--quiet"]) == 0
        mock.stop()
    feed = LogFeed(out, follow=False)
    feed.poll()
    with LogReader(out) as log:
        est = log.estimates("demod")
        n = log.n_samples
        accel = log.column("samples/accel", 0, n)
    assert feed.finished and feed.n_samples == n and feed.health().gaps == 0
    s = feed.accel.series()
    np.testing.assert_array_equal(s["hi"].max(axis=0), accel.max(axis=0))
    spans = feed.invalid_spans("demod", 0.0)
    invalid = est["valid"] == 0
    assert invalid.any() and spans["x0"][0] == est["t"][np.argmax(invalid)]  # the spin-up's invalid estimates
    assert sum(spans["rows"]) == invalid.sum() and all(spans["reasons"])
    assert "TOO_FEW_SAMPLES" in spans["reasons"][0] or "NOT_AT_SPEED" in spans["reasons"][0]
    arrival = feed.arrival_rate()
    assert arrival["rows_per_s"].sum() == n
    feed.close()


def test_a_page_that_cannot_start_ends_the_session_before_the_rig_is_opened(tmp_path):
    """`rig acquire --view` on a port another program holds: one line saying why, exit 2, and no
    log (the rig was never opened)."""
    out = tmp_path / "r.h5"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        acq = subprocess.run([sys.executable, "-m", "daq.cli", "acquire", "--port", str(tmp_path / "no-rig"),
                              "--speed", "100", "--duration", "1", "-o", str(out), "--view", "--view-port", str(port)],
                             cwd=REPO, capture_output=True, text=True, timeout=120)
    lines = acq.stderr.strip().splitlines()
    assert acq.returncode == 2 and len(lines) == 1, acq.stderr
    assert "--view: the live page did not start" in lines[0] and "cannot listen" in lines[0] and str(port) in lines[0]
    assert not out.exists()
