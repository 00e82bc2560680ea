"""The files around a log: its writer's lock, its unfinished replacements, and what a writer may
write over (docs/hdf5-layout.md, "Writers, the lock and replacements").

A writer holds an exclusive `flock` on `.NAME.lock` beside the log `NAME` for as long as it has
the log (whether it writes `NAME` itself or, with --overwrite, `.NAME.partial-PID` renamed over
it at the close). A second writer sees the lock and is refused; a reader sees it too
(`holder`), so `rig inspect --follow` follows for as long as a writer is there. The kernel
drops the lock when its holder dies, however it dies."""
from __future__ import annotations

import fcntl
import json
import os
import re
import socket
import stat
import time
from dataclasses import dataclass
from pathlib import Path

from rigcore.errors import UserError

LOCK_RETRY_S = 0.5
"""A reader's look at the lock holds it (shared) for a moment: a writer tries for this long
before taking it as held by another writer."""
LOCK_RETRY_STEP_S = 0.01

_PARTIAL = re.compile(r"^\.(?P<log>.+)\.partial-(?P<pid>\d+)$")

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"))


class LogBusy(UserError):
    """Another writer holds the log's lock."""


@dataclass(frozen=True)
class Holder:
    """The writer that holds a log's lock, as it described itself (None where it had not yet)."""

    pid: int | None
    host: str | None
    write_path: Path | None
    """The file it writes: the log itself, or its replacement `.NAME.partial-PID`."""
    started_unix_s: float | None

    def describe(self) -> str:
        who = f"process {self.pid}" if self.pid is not None else "another process"
        if self.host and self.host != socket.gethostname():
            who += f" on {self.host}"
        return who


def lock_path(log: Path) -> Path:
    return log.with_name(f".{log.name}.lock")


def partial_path(log: Path, pid: int | None = None) -> Path:
    """Where a replacement of `log` is written until its close."""
    return log.with_name(f".{log.name}.partial-{os.getpid() if pid is None else pid}")


def log_of(path: Path) -> Path:
    """The log a file belongs to: `NAME` for `.NAME.partial-PID`, else the file itself."""
    m = _PARTIAL.match(path.name)
    return path.with_name(m["log"]) if m else path


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def holder(log: Path) -> Holder | None:
    """The writer holding `log`'s lock, or None if no writer has the log."""
    try:
        fd = os.open(lock_path(log), os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None  # no lock file (or none we may read): no writer that we can see
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_holder(fd)
        except OSError:
            return None  # a file system without locks: no writer can hold one there
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def writer_of(path: Path) -> Holder | None:
    """The live writer of this very file (a log, or a replacement being written), or None."""
    h = holder(log_of(path))
    if h is None:
        return None
    if h.write_path is None:  # not described yet: take it as writing the log itself
        return h if log_of(path) == path else None
    return h if _same_file(h.write_path, path) else None


def _read_holder(fd: int) -> Holder:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        path = info.get("write_path")
        return Holder(info.get("pid"), info.get("host"), Path(path) if path else None, info.get("started_unix_s"))
    except (OSError, ValueError, AttributeError):
        return Holder(None, None, None, None)  # being written this very moment, or not ours


class WriterLock:
    """The lock of `log`, taken for a writer; LogBusy if another writer has it. `announce()`
    says which file the writer writes; `release()` removes the lock file and lets go."""

    def __init__(self, log: Path):
        self.log = log
        self._path = lock_path(log)
        self._fd = self._take()

    def _take(self) -> int:
        deadline = time.monotonic() + LOCK_RETRY_S
        while True:
            try:
                fd = os.open(self._path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise UserError(f"{self.log}: cannot create the output file's lock {self._path.name} "
                                f"({exc.strerror or exc})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                other = _read_holder(fd)
                os.close(fd)
                if time.monotonic() < deadline:  # perhaps only a reader looking
                    time.sleep(LOCK_RETRY_STEP_S)
                    continue
                raise LogBusy(f"{self.log}: being written by {other.describe()}: a second writer is refused, "
                              "even with --overwrite") from None
            except OSError as exc:
                os.close(fd)
                raise UserError(f"{self.log}: cannot lock {self._path.name} ({exc.strerror or exc}): a log is "
                                "written only where its writer can hold a lock") from None
            # the lock file may have been removed (by a writer that just let go) before we locked it
            try:
                current = os.stat(self._path, follow_symlinks=False)
            except FileNotFoundError:
                current = None
            mine = os.fstat(fd)
            if current is None or (current.st_dev, current.st_ino) != (mine.st_dev, mine.st_ino):
                os.close(fd)
                continue
            return fd

    def announce(self, write_path: Path) -> None:
        """Tell readers who writes the log, and which file (the log, or its replacement)."""
        info = {"pid": os.getpid(), "host": socket.gethostname(), "write_path": str(Path(write_path).absolute()),
                "started_unix_s": time.time()}
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, json.dumps(info).encode(), 0)

    def release(self) -> None:
        """Remove the lock file (while still holding it: see `_take`) and let go."""
        if self._fd < 0:
            return
        try:
            self._path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = -1


def check_output(path: Path, overwrite: bool, locked: bool = False) -> None:
    """UserError naming `path` unless a writer may write a new file there: LogBusy if a writer
    holds it (unless `locked`: the caller does); an error if something stands there and either
    --overwrite was not given or it is not a regular file (a device node, a FIFO, a directory, a
    symbolic link is never written over)."""
    h = None if locked else holder(path)
    if h is not None:
        raise LogBusy(f"{path}: being written by {h.describe()}: a second writer is refused, even with --overwrite")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UserError(f"{path}: cannot look at it ({exc.strerror or exc})") from None
    if stat.S_ISREG(st.st_mode):
        if not overwrite:
            raise UserError(f"{path}: file exists (use --overwrite to replace it)")
        return
    kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
    if kind == "a directory":
        raise UserError(f"{path}: is a directory")
    raise UserError(f"{path}: is {kind}, not a regular file: it is never written over, even with --overwrite")


@dataclass(frozen=True)
class Partial:
    """An unfinished replacement `.NAME.partial-PID` of a log (rig ... --overwrite)."""

    path: Path
    pid: int
    mtime_unix_s: float
    live: bool
    """Its writer is still writing it (it holds the log's lock)."""


def partials(log: Path) -> list[Partial]:
    """The unfinished replacements beside `log`, newest first."""
    h = holder(log)
    out = []
    folder = log.parent if str(log.parent) else Path(".")
    try:
        names = [p for p in folder.iterdir() if _PARTIAL.match(p.name) and _PARTIAL.match(p.name)["log"] == log.name]
    except OSError:
        return []
    for p in names:
        try:
            st = os.lstat(p)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        live = h is not None and h.write_path is not None and _same_file(h.write_path, p)
        out.append(Partial(p, int(_PARTIAL.match(p.name)["pid"]), st.st_mtime, live))
    return sorted(out, key=lambda q: q.mtime_unix_s, reverse=True)
