"""`rig acquire --view`: the session's live page, served by a `rig view --follow` process of its
own, so that serving browsers never takes time from the recording (nor can a viewer's failure
end it). The page follows the file the session writes; it stops when the session ends."""
from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import daq.logfiles
from rigcore.errors import UserError

STOP_TIMEOUT_S = 10.0
PR_SET_PDEATHSIG = 1
VIEWER_NICENESS = 10


def _end_with_parent() -> None:
    """In the child, before exec: a lower CPU priority than the session's (serving browsers yields
    to recording), and on Linux a SIGTERM when the session's process dies, however it dies (a
    SIGKILL included), so a page never outlives its session."""
    os.nice(VIEWER_NICENESS)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the page ends with the session's normal exits only


class LivePage:
    """A `rig view --follow` subprocess on `path`; `url` is where it serves."""

    def __init__(self, path: Path, host: str, port: int) -> None:
        self._err = tempfile.TemporaryFile(mode="w+")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                                             os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daq.cli", "view", str(path), "--follow", "--port", str(port), "--host", host],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._err, text=True, env=env,
            preexec_fn=_end_with_parent)
        self.url = self.proc.stdout.readline().strip()
        if not self.url:
            self.proc.wait()
            last = self._last_error_line()
            self._err.close()
            raise UserError(f"--view: the live page did not start ({last})")

    def _last_error_line(self) -> str:
        """The page's last stderr line after its own 'serving' line (a traceback's last line is its error)."""
        self._err.seek(0)
        lines = [line for line in self._err.read().strip().splitlines() if not line.startswith("rig view: serving ")]
        return lines[-1] if lines else "no message"

    def stop(self) -> str | None:
        """End the page; if it had ended by itself during the session, a line saying how."""
        ended = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        else:
            rc = self.proc.returncode
            how = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
            ended = f"the live page ended during the session ({how}: {self._last_error_line()})"
        self.proc.stdout.close()
        self._err.close()
        return ended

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
            ended = page.stop()
            if ended:
                print(f"rig acquire: {ended}", file=sys.stderr, flush=True)
