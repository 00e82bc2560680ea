"""The raw CAN frames of a session in a standard CAN log file, written by python-can's own
writers (`can.Logger` picks .blf, .asc, .log, ... by the file's suffix)."""
from __future__ import annotations

from pathlib import Path

import can

from rigcore.errors import UserError


class CanFrameLog:
    """A listener for `CanRig(frame_listener=...)`; `stop()` completes the file. A write failure
    (disk full) stops the logging, never the acquisition; `failure` then says why."""

    def __init__(self, path: Path, overwrite: bool = False) -> None:
        self.path = path
        if path.exists() and not overwrite:
            raise UserError(f"--can-log: {path}: file exists (use --overwrite to replace it)")
        try:
            self._writer = can.Logger(path)
        except ValueError as exc:
            raise UserError(f"--can-log: {path}: {exc}") from None
        except OSError as exc:
            raise UserError(f"--can-log: {path}: cannot create ({exc.strerror or exc})") from None
        self.frames = 0
        self.failure: str | None = None

    def __call__(self, frame: can.Message) -> None:
        if self.failure is not None:
            return
        try:
            self._writer.on_message_received(frame)
            self.frames += 1
        except (OSError, ValueError) as exc:
            self.failure = str(exc)

    def stop(self) -> None:
        try:
            self._writer.stop()
        except (OSError, ValueError) as exc:
            self.failure = self.failure or str(exc)

    def discard(self) -> None:
        """Stop and remove the file (the session recorded nothing worth keeping)."""
        self.stop()
        self.path.unlink(missing_ok=True)
