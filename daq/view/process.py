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
from typing import IO, Iterator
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


def _end_with_parent() -> None:
    """In the child, before exec: a lower CPU priority than the session's (serving browsers yields
    to recording), and on Linux a SIGTERM when the thread that started it ends, however the
    session ends (a SIGKILL included), so a page never outlives its session."""
    os.nice(VIEWER_NICENESS)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the page ends with the session's normal exits only


def _ended_how(rc: int) -> str:
    return f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"


class _PageProcess:
    """One `rig view --follow` process; `url` is its first stdout line ("" if it printed none)."""

    def __init__(self, path: Path, host: str, port: int) -> None:
        self.err: IO[str] = tempfile.TemporaryFile(mode="w+")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                                             os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daq.cli", "view", str(path), "--follow", "--port", str(port), "--host", host],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self.err, text=True, env=env,
            preexec_fn=_end_with_parent)
        assert self.proc.stdout is not None
        self.url = self.proc.stdout.readline().strip()

    def last_error_line(self) -> str:
        """The page's last stderr line after its own 'serving' line (a traceback's last line is its error)."""
        self.err.seek(0)
        lines = [line for line in self.err.read().strip().splitlines() if not line.startswith("rig view: serving ")]
        return lines[-1] if lines else "no message"

    def end(self) -> None:
        """Terminate (kill if it lingers), wait, and release the pipes."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.release()

    def release(self) -> None:
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.err.close()


class LivePage:
    """The session's page on `path`; `url` is where it serves, through restarts too."""

    def __init__(self, path: Path, host: str, port: int, *, say=None) -> None:
        self._path, self._host = path, host
        self._say = say or (lambda line: print(f"rig acquire: {line}", file=sys.stderr, flush=True))
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self.ended: list[str] = []
        """How each page process that ended during the session ended, in order."""
        self._current: _PageProcess | None = None
        self._thread = threading.Thread(target=self._supervise, args=(port,), name="live-page", daemon=True)
        self._started = threading.Event()
        self._thread.start()  # the page is started on that thread: its end-with-parent signal follows it
        self._started.wait()
        first = self._current
        if first is None:
            why = self.ended[-1] if self.ended else "no message"
            self._thread.join()
            raise UserError(f"--view: the live page did not start ({why})")
        self.url: str = first.url

    def _start(self, port: int) -> _PageProcess | None:
        page = _PageProcess(self._path, self._host, port)
        if page.url:
            return page
        page.proc.wait()
        self.ended.append(page.last_error_line())
        page.release()
        return None

    def _supervise(self, port: int) -> None:
        """Start the page, and start it again (same address) each time it ends before the session."""
        try:
            self._current = self._start(port)
        finally:
            self._started.set()
        if self._current is None:
            return
        port = urlsplit(self._current.url).port or port
        restarts = 0
        while True:
            page = self._current
            rc = page.proc.wait()
            if self._stopping.is_set():
                return
            how = f"{_ended_how(rc)}: {page.last_error_line()}"
            page.release()
            self.ended.append(how)
            if restarts == MAX_RESTARTS or self._stopping.wait(RESTART_DELAY_S):
                with self._lock:
                    self._current = None
                if restarts == MAX_RESTARTS:
                    self._say(f"the live page ended during the session ({how}); not started again "
                              f"({MAX_RESTARTS} restarts already): recording goes on without it")
                return
            restarts += 1
            with self._lock:
                if self._stopping.is_set():
                    self._current = None
                    return
                self._current = self._start(port)
            if self._current is None:
                self._say(f"the live page ended during the session ({how}) and could not be started again "
                          f"({self.ended[-1]}): recording goes on without it")
                return
            self._say(f"the live page ended during the session ({how}); started again at {self._current.url}")

    def stop(self) -> None:
        """End the page (and its supervision)."""
        self._stopping.set()
        with self._lock:
            page = self._current
            self._current = None
        if page is not None:
            page.end()
        self._thread.join()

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
