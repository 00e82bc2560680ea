"""`rig acquire --view`: the session's live page, served by a `rig view --follow` process of its
own, so that serving browsers never takes time from the recording (nor can a viewer's failure
end it). A page process that ends during the session is started again on the same address (a
few times at most), and the session says how it ended; the page stops when the session ends."""
from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Callable, Iterator
from urllib.parse import urlsplit

import daq.logfiles
from rigcore.errors import UserError

STOP_TIMEOUT_S = 10.0
PR_SET_PDEATHSIG = 1
VIEWER_NICENESS = 10
MAX_RESTARTS = 3
"""Page processes started again after one ended during the session; then the session records on
without a page."""
RESTART_DELAY_S = 1.0
"""Wait before starting a page again, so that a page that cannot run does not spin."""


def _find_prctl() -> Callable[[int, int], int] | None:
    """libc's prctl, looked up here in the parent: a child between fork and exec must not search
    for libraries (that may run other programs) while the session's threads hold locks."""
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None  # not Linux: the page ends with the session's normal exits only


_PRCTL = _find_prctl()


def _end_with(parent_pid: int) -> Callable[[], None]:
    """preexec_fn: in the child, before exec, a lower CPU priority than the session's (serving
    browsers yields to recording), and on Linux a SIGTERM when the thread that started it ends,
    however the session ends (a SIGKILL included), so a page never outlives its session."""
    def apply() -> None:
        os.nice(VIEWER_NICENESS)
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM)
            if os.getppid() != parent_pid:  # the session died before the signal was set up
                os._exit(0)
    return apply


def _ended_how(rc: int) -> str:
    return f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"


class _PageProcess:
    """One `rig view --follow` process; `read_url()` is its first stdout line ("" if none)."""

    def __init__(self, path: Path, host: str, port: int) -> None:
        self.err: IO[str] = tempfile.TemporaryFile(mode="w+")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                                             os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daq.cli", "view", str(path), "--follow", "--port", str(port), "--host", host],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self.err, text=True, env=env,
            preexec_fn=_end_with(os.getpid()))
        self.url = ""

    def read_url(self) -> str:
        assert self.proc.stdout is not None
        self.url = self.proc.stdout.readline().strip()
        return self.url

    def last_error_line(self) -> str:
        """The page's last stderr line after its own 'serving' line (a traceback's last line is its error)."""
        self.err.seek(0)
        lines = [line for line in self.err.read().strip().splitlines() if not line.startswith("rig view: serving ")]
        return lines[-1] if lines else "no message"

    def release(self) -> None:
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.err.close()


class LivePage:
    """The session's page on `path`; `url` is where it serves, through restarts too. One thread
    (the supervisor) starts, waits for, reports and releases every page process; `stop()` only
    signals the current one and waits for that thread."""

    def __init__(self, path: Path, host: str, port: int, *, say: Callable[[str], None] | None = None) -> None:
        self._path, self._host = path, host
        self._say = say or (lambda line: print(f"rig acquire: {line}", file=sys.stderr, flush=True))
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._current: _PageProcess | None = None
        """The running page process, for stop() to signal; set and cleared under the lock."""
        self.ended: list[str] = []
        """How each page process that ended during the session ended, in order."""
        self._first: tuple[str, str] | None = None
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._supervise, args=(port,), name="live-page", daemon=True)
        self._thread.start()  # pages are started on that thread: their end-with-parent signal follows it
        self._started.wait()
        assert self._first is not None
        url, why = self._first
        if not url:
            self._thread.join()
            raise UserError(f"--view: the live page did not start ({why})")
        self.url: str = url

    def _launch(self, port: int) -> _PageProcess | None:
        """Start a page and wait for its URL (None if stopping, or if it printed none: its reason is
        then the last of `ended`)."""
        with self._lock:
            if self._stopping.is_set():
                return None
            page = self._current = _PageProcess(self._path, self._host, port)
        if page.read_url():
            return page
        page.proc.wait()
        with self._lock:
            self._current = None
        self.ended.append(page.last_error_line())
        page.release()
        return None

    def _supervise(self, port: int) -> None:
        page = None
        try:
            page = self._launch(port)
            self._first = (page.url if page else "", self.ended[-1] if self.ended else "no message")
        except BaseException as exc:
            self._first = ("", str(exc))
            raise
        finally:
            self._started.set()
        if page is None:
            return
        try:
            self._watch(page, urlsplit(page.url).port or port)
        except Exception as exc:  # never leave a page running unwatched
            self._say(f"the live page's supervision failed ({exc}); recording goes on without it")
            self._end_current()

    def _watch(self, page: _PageProcess, port: int) -> None:
        """Wait for each page to end; report how, and start the next (MAX_RESTARTS at most)."""
        restarts = 0
        while True:
            rc = page.proc.wait()
            with self._lock:
                self._current = None
                stopped = self._stopping.is_set()
            how = f"{_ended_how(rc)}: {page.last_error_line()}"
            page.release()
            if stopped and rc in (0, -signal.SIGTERM, -signal.SIGKILL):
                return  # ended by stop() (a page exits 0 on SIGTERM)
            self.ended.append(how)
            if stopped:
                self._say(f"the live page ended during the session ({how})")
                return
            if restarts == MAX_RESTARTS:
                self._say(f"the live page ended during the session ({how}); not started again "
                          f"({MAX_RESTARTS} restarts already): recording goes on without it")
                return
            if self._stopping.wait(RESTART_DELAY_S):
                self._say(f"the live page ended during the session ({how})")
                return
            restarts += 1
            nxt = self._launch(port)
            if nxt is None:
                if not self._stopping.is_set():
                    self._say(f"the live page ended during the session ({how}) and could not be started "
                              f"again ({self.ended[-1]}): recording goes on without it")
                return
            page = nxt
            self._say(f"the live page ended during the session ({how}); started again at {page.url}")

    def _end_current(self) -> None:
        """Terminate the current page process (kill it if it lingers); its supervisor reaps it."""
        with self._lock:
            page = self._current
        if page is None or page.proc.poll() is not None:
            return
        page.proc.terminate()
        try:
            page.proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            page.proc.kill()

    def stop(self) -> None:
        """End the page and its supervision."""
        self._stopping.set()
        self._end_current()
        self._thread.join(STOP_TIMEOUT_S + RESTART_DELAY_S + 5.0)

    @classmethod
    @contextmanager
    def started(cls, args: argparse.Namespace, settings) -> Iterator["LivePage | None"]:
        """With `--view`: the page of the session's output, its URL the first stdout line."""
        if not getattr(args, "_view", False):
            yield None
            return
        if not 0 <= args._view_port <= 65535:
            raise UserError(f"--view-port {args._view_port}: not a TCP port (0 to 65535)")
        out = settings.output
        page = cls(daq.logfiles.partial_path(out) if settings.overwrite and os.path.lexists(out) else out,
                   args._view_host, args._view_port)
        print(page.url, flush=True)
        print(f"rig acquire: live page at {page.url}", file=sys.stderr, flush=True)
        try:
            yield page
        finally:
            page.stop()
