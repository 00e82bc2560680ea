"""Why an input path cannot be read as a file, in the words a user needs: missing, a folder, a
dangling symlink or a loop of them, a FIFO or device (reading one could block for ever)."""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from rigcore.errors import UserError


def check_input_file(path: str | os.PathLike, error: type[UserError] = UserError) -> None:
    """Raise `error` naming `path` unless it is a regular file (after symlinks) that exists."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        if path.is_symlink():
            raise error(f"{path}: a symlink to {os.readlink(path)}, which does not exist") from None
        raise error(f"{path}: no such file") from None
    except OSError as exc:  # ELOOP, ENAMETOOLONG, EACCES on a folder on the way
        if exc.errno == errno.ELOOP:
            raise error(f"{path}: a loop of symlinks (it names no file)") from None
        raise error(f"{path}: cannot open ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise error(f"{path}: is a directory, not a file")
    if not stat.S_ISREG(mode):
        raise error(f"{path}: not a regular file (a FIFO, socket or device)")
