"""A real Dask cluster for the tests: a `dask scheduler` and `dask worker` processes on
127.0.0.1, each started here and waited for by what it prints (never by a time), stopped at
the end; one thread per worker (the machine has 2 cores shared with other work)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GUARD_S = 240.0
"""Guard against a hang only: a start is awaited by the line its process prints."""
ENV = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


class DaskProcess:
    """`python -m dask ARGS` whose stderr is read as it comes (so it never blocks on a full
    pipe); `wait_for(pattern)` returns the first match of a line, or fails with all it said."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=REPO, env=ENV,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self.lines.append("<exited>")
            self._changed.notify_all()

    def wait_for(self, pattern: str) -> re.Match:
        rx = re.compile(pattern)
        seen = 0

        def found():
            nonlocal seen
            for line in self.lines[seen:]:
                m = rx.search(line)
                if m or line == "<exited>":
                    return m or line
            seen = len(self.lines)
            return None
        with self._changed:
            hit = self._changed.wait_for(found, timeout=GUARD_S)
        assert isinstance(hit, re.Match), f"no line matching {pattern!r}:\n" + "\n".join(self.lines)
        return hit

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=GUARD_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=GUARD_S)
        self._reader.join(timeout=GUARD_S)


class LocalDaskCluster:
    """A scheduler (its address and its scheduler file) and `n_workers` one-thread workers."""

    def __init__(self, tmp: Path, n_workers: int = 2):
        self.scheduler_file = tmp / "scheduler.json"
        self.procs: list[DaskProcess] = []
        try:
            sched = self._start("scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
                                "127.0.0.1:0", "--scheduler-file", str(self.scheduler_file))
            self.address = sched.wait_for(r"Scheduler at:\s+(tcp://\S+)").group(1)
            workers = [self._start("worker", self.address, "--nthreads", "1", "--nworkers", "1", "--host",
                                   "127.0.0.1", "--dashboard-address", "127.0.0.1:0", "--name", f"w{k}")
                       for k in range(n_workers)]
            for w in workers:
                w.wait_for(r"Registered to:")
        except BaseException:
            self.stop()
            raise

    def _start(self, *args: str) -> DaskProcess:
        p = DaskProcess(*args)
        self.procs.append(p)
        return p

    def worker_lines(self) -> list[str]:
        return [line for p in self.procs[1:] for line in p.lines]

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()
